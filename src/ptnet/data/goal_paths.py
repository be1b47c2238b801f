"""Goal-path generation (GoalNet's path generation, as used by PTNet).

For an actor, the map-based goal paths are the lane sequences reachable from the lanes whose
area (:mod:`ptnet.data.lane_areas`: between the lane's boundaries, or its centreline +/- half
its width) holds the actor or lies within ``search_radius`` of it and whose direction at the
actor's projection agrees with its heading (a driver straddling two lanes gets both), rolled
out along successors (depth-first, branching at junctions) as far as the actor can get over
the horizon, then continued along the straightest successor up to a fixed length.

Beyond the paper, two kinds of goal paths cover what drivers do besides following their lane:

* lane-change paths: for every start lane with a same-direction neighbour, the neighbour's lane
  sequences, reached from the start lane's own path by a smooth (quintic) lateral transition over
  ``lane_change_duration`` seconds of travel, so that Pure Pursuit changes lanes the way drivers
  do instead of swerving onto a centreline 3.5 m away; where the own lane splits within the
  transition, from the own path that runs beside the target (:func:`beside`);
* junction-exit lane changes (``exit_lane_changes``, off by default): a lane path that crosses
  a junction within reach also continues, by the same transition from where it leaves the
  junction, into each same-direction neighbour of the lane it exits into
  (:func:`exit_lane_changes`), for drivers who turn into the far lane of a multi-lane road or
  swing wide into it. On the default town they add a fifth to the paths and cost 1-6 % of the
  goal nets' brier-minFDE for the 0.4 % of the futures they fit (docs/samples.md);
* entry paths: an actor without a start lane (leaving a driveway or a parking area, cutting
  across a ring, between lanes) gets paths into the lanes its line ahead reaches within
  ``entry_reach``, their direction within ``entry_max_heading`` of its heading, turning onto
  each on a tangent arc (:func:`entry_path`), then rolled out like a lane path;
* the map-free path turns: it starts along the direction of travel on the arc of the actor's
  current path curvature (yaw rate / speed, capped at ``map_free_max_curvature``) and runs
  straight once it has turned ``map_free_max_turn``.

Every path starts ``behind`` metres behind the actor, so that a pure-pursuit lookahead circle
around the actor always intersects it, and is resampled at a fixed ``spacing``: all paths have
the same number of points.
"""

from __future__ import annotations

import numpy as np

from ptnet.data.geometry import (
    arc_length,
    project_onto_polylines,
    resample_polyline,
    tangent_turn,
    wrap_angle,
)
from ptnet.data.lane_areas import DEFAULT_LANE_WIDTH, Areas, lane_polygon
from ptnet.data.path_config import GoalPath, PathConfig, PathCounts
from ptnet.data.scenario import Scenario

MAX_LANES_PER_SEQUENCE = 64
MAX_SEQUENCES_PER_START = 32
DUPLICATE_DISTANCE = 0.5
"""Two paths whose points all lie within this distance (metres) of each other are one path."""


def _arc_lengths(polylines: list[np.ndarray]) -> list[np.ndarray]:
    """:func:`~ptnet.data.geometry.arc_length` of each of ``polylines`` ``[P, 2]``, those of
    the same shape and dtype at once (the same sums, to the bit)."""
    groups: dict[tuple, list[int]] = {}
    for k, line in enumerate(polylines):
        line = np.asarray(line)
        groups.setdefault((line.shape, line.dtype.str), []).append(k)
    out: list[np.ndarray] = [np.empty(0)] * len(polylines)
    for members in groups.values():
        lines = np.stack([np.asarray(polylines[k]) for k in members])
        steps = np.linalg.norm(np.diff(lines, axis=1), axis=-1)
        lengths = np.concatenate([np.zeros((len(lines), 1)), np.cumsum(steps, axis=1)], axis=1)
        for row, k in enumerate(members):
            out[k] = lengths[row]
    return out


class LaneIndex:
    """Per-scenario lane geometry, prepared once for all actors of the scenario: centreline
    segments, the lane areas (:func:`~ptnet.data.lane_areas.lane_polygon`, ``default_width``
    metres for a lane of unknown width without boundaries) and the map's areas (lane areas and
    drivable areas)."""

    def __init__(self, scenario: Scenario, default_width: float = DEFAULT_LANE_WIDTH) -> None:
        self.scenario = scenario
        self.lane_ids = list(scenario.lanes)
        lanes = scenario.lanes.values()
        lengths = _arc_lengths([lane.centerline for lane in lanes])
        self.lengths = dict(zip(self.lane_ids, lengths, strict=True))
        centerlines = [np.asarray(lane.centerline, dtype=np.float64) for lane in lanes]
        sizes = np.array([len(c) for c in centerlines], dtype=int)
        points = np.concatenate(centerlines) if centerlines else np.zeros((0, 2))
        first = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        inner = np.ones(len(points), bool)
        inner[first + sizes - 1] = False  # a lane's last point starts no segment
        self.seg_start = points[inner]
        self.seg_end = points[np.flatnonzero(inner) + 1]
        self.seg_lane = np.repeat(np.arange(len(sizes)), sizes - 1)
        self.seg_offset = np.searchsorted(self.seg_lane, np.arange(len(self.lane_ids) + 1))
        polygons = [lane_polygon(lane, default_width) for lane in scenario.lanes.values()]
        self.lane_areas = Areas(polygons)
        drivable = [np.asarray(area, dtype=np.float64) for area in scenario.drivable_areas]
        self.map_areas = Areas(polygons + drivable)

    def nearby_lanes(
        self, position: np.ndarray, heading: float, config: PathConfig
    ) -> list[tuple[str, float, float]]:
        """The start lanes of an actor at ``position`` ``[2]``: those whose area holds it or
        lies within ``config.search_radius`` of it and whose direction at its projection onto
        the centreline agrees with ``heading`` within ``config.max_heading_difference``.

        Returns ``(lane id, distance from the centreline, arc length of the projection on the
        lane)`` sorted by distance.
        """
        candidates = self.lane_areas.near_boxes(position, position, config.search_radius)
        if not len(candidates):
            return []
        gap = self.lane_areas.distances(position[None], candidates)[0]
        found = []
        for k in candidates[gap <= config.search_radius]:
            distance, along, direction = self._projection(k, position)
            if abs(wrap_angle(direction - heading)) <= config.max_heading_difference:
                found.append((self.lane_ids[k], distance, along))
        return sorted(found, key=lambda x: x[1])

    def entry_lanes(
        self, ray: np.ndarray, heading: float, config: PathConfig
    ) -> list[tuple[str, float, float, float]]:
        """The lanes the actor's line ahead reaches: ``ray`` ``[K, 2]`` its points at stations
        ``0, spacing, ...`` (metres). A lane whose area holds a point (or lies within
        ``search_radius`` of it) and whose direction at the first such point agrees with
        ``heading`` within ``config.entry_max_heading`` is reached there.

        Returns ``(lane id, station of that point, arc length of its projection on the lane,
        the lane's direction there)`` sorted by station.
        """
        radius = config.search_radius
        candidates = self.lane_areas.near_boxes(ray.min(0), ray.max(0), radius)
        if not len(candidates):
            return []
        reached = self.lane_areas.distances(ray, candidates) <= radius  # [K, M]
        found = []
        for column in np.flatnonzero(reached.any(0)):
            first = int(np.argmax(reached[:, column]))
            _, along, direction = self._projection(candidates[column], ray[first])
            if abs(wrap_angle(direction - heading)) <= config.entry_max_heading:
                lane_id = self.lane_ids[candidates[column]]
                found.append((lane_id, first * config.spacing, along, direction))
        return sorted(found, key=lambda x: x[1])

    def _projection(self, lane: int, position: np.ndarray) -> tuple[float, float, float]:
        """Distance (metres) of ``position`` ``[2]`` from the centreline of the ``lane``-th
        lane, arc length of its projection on it and the centreline's direction there
        (radians), from the nearest of its segments."""
        rows = slice(self.seg_offset[lane], self.seg_offset[lane + 1])
        start, delta = self.seg_start[rows], self.seg_end[rows] - self.seg_start[rows]
        length2 = np.einsum("sk,sk->s", delta, delta)
        t = np.clip(
            np.einsum("sk,sk->s", position - start, delta) / np.maximum(length2, 1e-12), 0, 1
        )
        dist = np.linalg.norm(start + t[:, None] * delta - position, axis=1)
        best = int(np.argmin(np.where(length2 > 1e-10, dist, np.inf)))
        along = self.lengths[self.lane_ids[lane]][best] + t[best] * np.sqrt(length2[best])
        direction = np.arctan2(delta[best, 1], delta[best, 0])
        return float(dist[best]), float(along), float(direction)

    def project(self, lane_id: str, position: np.ndarray) -> float:
        """Arc length (metres) of the projection of ``position`` ``[2]`` onto a lane's
        centerline (the end segments extend as rays)."""
        along, _, _ = project_onto_polylines(
            position[None], self.scenario.lanes[lane_id].centerline
        )
        return float(along[0])

    def _end_heading(self, lane_id: str) -> float:
        c = self.scenario.lanes[lane_id].centerline
        return float(np.arctan2(c[-1, 1] - c[-2, 1], c[-1, 0] - c[-2, 0]))

    def _start_heading(self, lane_id: str) -> float:
        c = self.scenario.lanes[lane_id].centerline
        return float(np.arctan2(c[1, 1] - c[0, 1], c[1, 0] - c[0, 0]))

    def lane_sequences(self, start: str, start_along: float, reach: float, length: float):
        """Depth-first rollouts from ``start``: branch while within ``reach`` metres ahead of
        the actor, then follow the straightest successor up to ``length``."""
        lanes = self.scenario.lanes
        first_ahead = self.lengths[start][-1] - start_along
        stack = [((start,), first_ahead)]
        sequences: list[tuple[str, ...]] = []
        while stack and len(sequences) < MAX_SEQUENCES_PER_START:
            sequence, ahead = stack.pop()
            successors = lanes[sequence[-1]].successors
            if ahead >= length or not successors or len(sequence) >= MAX_LANES_PER_SEQUENCE:
                sequences.append(sequence)
                continue
            if ahead >= reach:
                end = self._end_heading(sequence[-1])
                turn = [abs(wrap_angle(self._start_heading(s) - end)) for s in successors]
                successors = (successors[int(np.argmin(turn))],)
            for successor in reversed(successors):
                stack.append(((*sequence, successor), ahead + self.lengths[successor][-1]))
        return sequences

    def ends_within(self, sequence: tuple[str, ...], start_along: float, distance: float) -> bool:
        """Whether the lane graph ends, i.e. the last lane of ``sequence`` has no successor,
        less than ``distance`` metres ahead of arc length ``start_along`` on its first lane."""
        if self.scenario.lanes[sequence[-1]].successors:
            return False
        ahead = self.lengths[sequence[0]][-1] - start_along
        ahead += sum(self.lengths[lane_id][-1] for lane_id in sequence[1:])
        return bool(ahead < distance)

    def mean_width(
        self, sequence: tuple[str, ...], start_along: float, distance: float, default: float
    ) -> tuple[float, bool]:
        """The mean width (metres) of the lanes of ``sequence`` over the ``distance`` metres
        ahead of arc length ``start_along`` on its first lane, each lane weighted by its length
        within that stretch (the first lane alone where the stretch covers none, the last where
        it starts past the sequence's end); ``default`` stands in for a lane without a width.
        Also whether every lane of the stretch has a width."""
        lengths = np.array([self.lengths[lane_id][-1] for lane_id in sequence])
        starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        cover = np.minimum(starts + lengths, start_along + distance)
        cover = np.maximum(cover - np.maximum(starts, start_along), 0.0)
        if not cover.sum() > 0:
            cover = np.zeros(len(sequence))
            cover[-1 if start_along >= starts[-1] else 0] = 1.0
        widths = [self.scenario.lanes[lane_id].width for lane_id in sequence]
        values = np.array([default if width is None else width for width in widths])
        covered = cover > 0
        known = all(width is not None for width, c in zip(widths, covered, strict=True) if c)
        mean = cover @ values / cover.sum()  # clipped: exact where the covered lanes agree
        return float(np.clip(mean, values[covered].min(), values[covered].max())), known

    def sequence_polyline(self, sequence: tuple[str, ...]) -> np.ndarray:
        """The concatenated centerlines ``[Q, 2]`` of a lane sequence."""
        parts = [self.scenario.lanes[sequence[0]].centerline]
        for lane_id in sequence[1:]:
            c = self.scenario.lanes[lane_id].centerline
            joined = np.linalg.norm(c[0] - parts[-1][-1]) < 1e-6
            parts.append(c[1:] if joined else c)
        return np.concatenate(parts, axis=0)


def actor_reach(speed: float, horizon: float, config: PathConfig) -> float:
    """Distance (metres) ahead within which paths branch at every junction."""
    reach = speed * horizon + 0.5 * config.reach_accel * horizon**2 + config.reach_margin
    return float(np.clip(reach, config.min_reach, config.length))


def map_free_path(
    position: np.ndarray, direction: float, config: PathConfig, curvature: float = 0.0
) -> GoalPath:
    """The map-free path through ``position`` ``[2]`` along ``direction`` (radians): straight
    behind the actor, ahead an arc of ``curvature`` (1/m, positive to the left, capped at
    ``config.map_free_max_curvature``) until it has turned ``config.map_free_max_turn``, then
    straight on."""
    limit = config.map_free_max_curvature
    curvature = float(np.clip(curvature, -limit, limit))
    s = config.stations
    local = np.stack([s, np.zeros_like(s)], axis=-1)  # straight, in the direction's frame
    if abs(curvature) > 1e-9:
        arc_end = config.map_free_max_turn / abs(curvature)
        on_arc = np.clip(s, 0.0, arc_end)
        angle = curvature * on_arc
        local = np.stack([np.sin(angle) / curvature, (1.0 - np.cos(angle)) / curvature], axis=-1)
        past = np.maximum(s - arc_end, 0.0)[:, None]
        local = local + past * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        behind = s < 0
        local[behind] = np.stack([s[behind], np.zeros(behind.sum())], axis=-1)
    c, si = np.cos(direction), np.sin(direction)
    world = np.stack([c * local[:, 0] - si * local[:, 1], si * local[:, 0] + c * local[:, 1]], -1)
    return GoalPath(position + world, (), True)


def lane_change_length(speed: float, config: PathConfig) -> float:
    """Length (metres) of the lateral transition of a lane-change path at ``speed`` (m/s)."""
    return float(np.clip(speed * config.lane_change_duration, *config.lane_change_length))


def blend_into(
    own: np.ndarray, target: np.ndarray, stations: np.ndarray, length: float, start: float = 0.0
) -> np.ndarray:
    """``[P, 2]``: ``own`` until station ``start`` (metres; 0: the actor), then a quintic
    lateral transition over ``length`` metres into ``target`` (both ``[P, 2]`` at the same
    ``stations`` ``[P]``), which it follows from there on. Zero slope and curvature change at
    both ends."""
    u = np.clip((stations - start) / length, 0.0, 1.0)[:, None]
    weight = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
    return (1.0 - weight) * own + weight * target


def beside(
    owns: list[np.ndarray],
    target: np.ndarray,
    stations: np.ndarray,
    length: float,
    start: float = 0.0,
) -> np.ndarray:
    """The own-lane path of ``owns`` (each ``[P, 2]`` at ``stations``) a lane change into
    ``target`` (``[P, 2]``) blends from (:func:`blend_into`): the one nearest the target over
    the transition (stations ``start`` to ``start + length`` metres, mean distance), the first
    of equals. Own paths part where the own lane splits; blended from one that turns away from
    the target lane (a turn within the transition), the change would swing out with it."""
    window = (stations >= start) & (stations <= start + length)
    distances = [np.linalg.norm(own[window] - target[window], axis=1).mean() for own in owns]
    return owns[int(np.argmin(distances))]


def junction_exit(
    index: LaneIndex, sequence: tuple[str, ...], along: float, reach: float
) -> tuple[int, float] | None:
    """Where lane ``sequence`` (its actor at arc length ``along`` on the first lane) first
    leaves a junction, an intersection lane followed by one outside: the exit lane's position
    in the sequence and its start's distance ahead of the actor (metres); None where that lies
    beyond ``reach`` or the sequence leaves no junction."""
    lanes = index.scenario.lanes
    station = index.lengths[sequence[0]][-1] - along  # the start of lane k, ahead
    for k in range(1, len(sequence)):
        if station > reach:
            return None
        if lanes[sequence[k - 1]].in_intersection and not lanes[sequence[k]].in_intersection:
            return k, station
        station += index.lengths[sequence[k]][-1]
    return None


def exit_lane_changes(
    index: LaneIndex,
    sequence: tuple[str, ...],
    exit: tuple[int, float],
    owns: list[np.ndarray],
    reach: float,
    length: float,
    config: PathConfig,
) -> list[tuple[np.ndarray, tuple[str, ...]]]:
    """The junction-exit lane changes ``(points [P, 2], lane sequence)`` of the lane paths
    ``owns`` (each ``[P, 2]`` at ``config.stations``) of the lane sequences that leave a
    junction at ``exit`` (:func:`junction_exit`) of ``sequence``, the first of them: one path
    into each lane sequence from each same-direction neighbour of the exit lane, the own path
    up to the exit and a quintic transition of ``length`` metres into the neighbour from there
    (:func:`blend_into`; from the own path beside the neighbour, :func:`beside`). Their
    sequence is ``sequence`` up to the exit, then the neighbour's lanes; none where the exit
    lane has no neighbour."""
    lanes = index.scenario.lanes
    k, exit_station = exit
    exit_lane = lanes[sequence[k]]
    changes = []
    for neighbour in exit_lane.left_neighbours + exit_lane.right_neighbours:
        if neighbour not in lanes:
            continue
        neighbour_along = index.project(neighbour, exit_lane.centerline[0])
        rest = max(config.length - exit_station, config.spacing)
        for target_sequence in index.lane_sequences(
            neighbour, neighbour_along, max(reach - exit_station, 0.0), rest
        ):
            target = resample_polyline(
                index.sequence_polyline(target_sequence),
                neighbour_along + config.stations - exit_station,
            )
            own = beside(owns, target, config.stations, length, exit_station)
            points = blend_into(own, target, config.stations, length, exit_station)
            changes.append((points, sequence[:k] + target_sequence))
    return changes


def entry_path(
    index: LaneIndex,
    position: np.ndarray,
    heading: float,
    sequence: tuple[str, ...],
    entry: tuple[float, float, float],
    speed: float,
    config: PathConfig,
) -> tuple[np.ndarray, float]:
    """An entry path ``[P, 2]`` of an actor at ``position`` ``[2]`` heading ``heading`` into the
    lane ``sequence``, and the arc length on its first lane level with the actor (metres).

    ``entry`` is ``(station, along, direction)`` where the actor's line ahead reaches the first
    lane (:meth:`LaneIndex.entry_lanes`). The path runs straight, then turns on the arc tangent
    to the actor's line and to the lane's tangent there (:func:`tangent_turn`) onto the lane,
    which it follows from there on; where the two lines are near parallel (an actor between
    lanes), a lane change's quintic transition (:func:`blend_into`) from the line ahead takes
    it onto the lane. Respaced along its arc so that its points lie ``config.spacing`` apart.
    """
    station, along, direction = entry
    stations, spacing = config.stations, config.spacing
    lanes = index.sequence_polyline(sequence)
    u = np.array([np.cos(heading), np.sin(heading)])
    own = position + stations[:, None] * u
    point = resample_polyline(lanes, np.array([along]))[0]
    turn = tangent_turn(position, heading, point, direction, spacing)
    if turn is None:
        level = along - station * np.cos(direction - heading)
        target = resample_polyline(lanes, level + stations)
        path = blend_into(own, target, stations, lane_change_length(speed, config))
    else:
        points, exit_along = turn
        exit_along += along
        lane_part = resample_polyline(lanes, exit_along + np.arange(1, stations[-1] + 2) * spacing)
        path = np.concatenate([own[stations < 0], points, lane_part])
        level = exit_along - arc_length(points)[-1]
    respaced = resample_polyline(
        path, arc_length(path)[int(np.argmin(np.abs(stations)))] + stations
    )
    return respaced, float(level)


def _entries(
    index: LaneIndex, position: np.ndarray, heading: float, speed: float, reach: float, config
) -> list[tuple[np.ndarray, tuple[str, ...], float]]:
    """The entry paths ``(points [P, 2], lane sequence, start along)`` of an actor at
    ``position`` ``[2]`` into the lanes its line ahead along ``heading`` reaches within
    ``config.entry_reach`` (:meth:`LaneIndex.entry_lanes`), nearest first."""
    ahead = np.arange(0.0, config.entry_reach + 1e-9, config.spacing)
    ray = position + ahead[:, None] * np.array([np.cos(heading), np.sin(heading)])
    paths = []
    for lane_id, station, along, direction in index.entry_lanes(ray, heading, config):
        for sequence in index.lane_sequences(lane_id, along, reach, config.length):
            entry = (station, along, direction)
            points, level = entry_path(index, position, heading, sequence, entry, speed, config)
            paths.append((points, sequence, level))
    return paths


def generate_goal_paths(
    index: LaneIndex,
    position: np.ndarray,
    heading: float,
    travel_direction: float,
    speed: float,
    horizon: float,
    config: PathConfig,
    curvature: float = 0.0,
) -> tuple[list[GoalPath], PathCounts]:
    """Goal paths of one actor: the paths of its own lanes first, then the lane-change paths,
    then (for an actor without a start lane) the entry paths, the map-free path last (the cap
    ``max_paths`` drops entry and lane-change paths before lane paths).

    Args:
        index: the scenario's lane index.
        position: ``[2]`` actor position (world, metres).
        heading: box heading (radians), used to select lanes that agree with the actor.
        travel_direction: direction of the map-free path (radians).
        speed: current speed (m/s), sets how far ahead paths branch and how long a lane
            change takes.
        horizon: prediction horizon (seconds).
        curvature: the actor's current path curvature (1/m), the map-free arc's.
    """
    counts = PathCounts()
    reach = actor_reach(speed, horizon, config)
    edge_reach = speed * horizon + 0.5 * config.decoder_max_accel * horizon**2
    at_edge: set[tuple[str, ...]] = set()  # sequences whose lane graph ends within edge_reach
    kept_by_kind: dict[str, list[GoalPath]] = {"lane": [], "change": [], "entry": []}

    def add(points: np.ndarray, sequence: tuple[str, ...], kind: str, along: float) -> None:
        steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        if not np.all(np.isfinite(points)) or np.any(steps < 0.5 * config.spacing):
            counts.degenerate_paths += 1
            return
        kept = [p for paths in kept_by_kind.values() for p in paths]
        if any(
            np.max(np.linalg.norm(p.points - points, axis=1)) < DUPLICATE_DISTANCE for p in kept
        ):
            return
        if index.ends_within(sequence, along, edge_reach):
            at_edge.add(sequence)
        lane_change = kind in ("change", "exit")
        path = GoalPath(
            points, sequence, False, lane_change, along, kind == "entry", kind == "exit"
        )
        kept_by_kind["change" if kind == "exit" else kind].append(path)

    map_free = map_free_path(position, travel_direction, config, curvature)
    starts = index.nearby_lanes(position, heading, config)
    start_ids = {lane_id for lane_id, _, _ in starts}
    change_length = lane_change_length(speed, config)
    for lane_id, _, along in starts:
        owns = []
        through_exit: dict[tuple[str, ...], tuple] = {}  # sequences through one exit share it
        for sequence in index.lane_sequences(lane_id, along, reach, config.length):
            points = resample_polyline(index.sequence_polyline(sequence), along + config.stations)
            owns.append(points)
            add(points, sequence, "lane", along)
            exit = (
                junction_exit(index, sequence, along, reach) if config.exit_lane_changes else None
            )
            if exit is not None:
                prefix = sequence[: exit[0] + 1]
                through_exit.setdefault(prefix, (sequence, exit, []))[2].append(points)
        for sequence, exit, shared in through_exit.values():
            changes = exit_lane_changes(index, sequence, exit, shared, reach, change_length, config)
            for points, change_sequence in changes:
                add(points, change_sequence, "exit", along)
        if not config.lane_changes or not owns:
            continue
        lane = index.scenario.lanes[lane_id]
        for neighbour in lane.left_neighbours + lane.right_neighbours:
            if neighbour in start_ids:  # close enough to be a start lane itself
                continue
            neighbour_along = index.project(neighbour, position)
            for sequence in index.lane_sequences(neighbour, neighbour_along, reach, config.length):
                target = resample_polyline(
                    index.sequence_polyline(sequence), neighbour_along + config.stations
                )
                own = beside(owns, target, config.stations, change_length)
                points = blend_into(own, target, config.stations, change_length)
                add(points, sequence, "change", neighbour_along)
    if not starts and config.entry_reach > 0:
        for points, sequence, along in _entries(index, position, heading, speed, reach, config):
            add(points, sequence, "entry", along)
    room = config.max_paths - 1
    kept: list[GoalPath] = []
    for paths in kept_by_kind.values():
        kept += paths[: room - len(kept)]
    counts.capped_paths = sum(map(len, kept_by_kind.values())) - len(kept)
    counts.map_paths = len(kept)
    counts.map_edge_paths = sum(p.lane_ids in at_edge for p in kept)
    counts.lane_change_paths = sum(p.is_lane_change for p in kept)
    counts.entry_paths = sum(p.is_entry for p in kept)
    counts.exit_change_paths = sum(p.is_exit_change for p in kept)
    counts.actors_without_lane = int(not kept)
    kept.append(map_free)
    return kept, counts
