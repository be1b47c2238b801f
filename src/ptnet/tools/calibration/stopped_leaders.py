"""Stopped vehicles and their followers, measured on whole records of one map.

The measurements :mod:`ptnet.tools.calibration.calibrate` compares between real recordings and the
town:

* **stationary vehicles**: tracks (not the recording vehicle's) with at least
  :data:`MIN_OBSERVED` seconds of known speed, all of it below :data:`STOPPED_SPEED`; such a
  vehicle stands **in a lane** when its median position is within :data:`IN_LANE_DISTANCE` of a
  lane centreline (a parked one stands at the kerb);
* **followers of stopped leaders**: every step of a vehicle faster than :data:`MOVING_SPEED`
  matched to a lane (:class:`~ptnet.tools.calibration.driving_stats.LaneMatcher`) has as leader the
  nearest vehicle ahead on its lane path (:class:`LanePaths`): within :data:`PATH_HALF_WIDTH` of the
  path, at most :data:`LEADER_RANGE` ahead along it, its box heading within
  :data:`LEADER_HEADING` of the path's direction. The gap is the arc length between the two
  (position to position). An event is such a step whose leader is slower than
  :data:`STOPPED_SPEED`;
* **move-off**: whether an event's leader is faster than :data:`MOVING_SPEED` at some step
  within each of :data:`MOVE_OFF_WINDOWS` after the event's step; censored (NaN) where the
  record ends first without it moving. A leader that drops out of view counts as not moving.

Speeds come from :func:`~ptnet.tools.calibration.driving_stats.smooth_motion` on every valid run of
at least :data:`~ptnet.tools.calibration.driving_stats.SMOOTHING_WINDOW` steps and from the
recorded velocity on shorter runs (no acceleration or direction of motion there, so such steps
follow no one).

All lengths are metres, times seconds, speeds m/s, angles radians.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ptnet.data.geometry import arc_length, project_onto_polylines, wrap_angle
from ptnet.data.scenario import MIN_DISTINCT_POINT_SPACING, Lane, Track
from ptnet.tools.calibration.driving_stats import (
    MATCH_DISTANCE,
    MIN_SPEED,
    SMOOTHING_WINDOW,
    LaneMatcher,
    smooth_motion,
)

VEHICLE_TYPES = frozenset(
    {
        "vehicle",
        "bus",
        "large_vehicle",
        "box_truck",
        "truck",
        "truck_cab",
        "vehicular_trailer",
        "school_bus",
        "articulated_bus",
    }
)
"""Track types that count as vehicles: AV2 motion object types and sensor categories."""

STOPPED_SPEED = 0.5
"""A vehicle slower than this stands."""

MOVING_SPEED = MIN_SPEED
"""A vehicle faster than this moves."""

MIN_OBSERVED = 5.0
"""Seconds of known speed a track needs to count as a stationary candidate."""

IN_LANE_DISTANCE = 1.5
"""A stationary vehicle this close to a lane centreline stands in the lane."""

PATH_HALF_WIDTH = 1.5
"""A leader is within this distance of the follower's lane path ..."""

LEADER_RANGE = 60.0
"""... at most this far ahead along it ..."""

LEADER_HEADING = np.pi / 3
"""... with its box heading within this angle of the path's direction."""

MOVE_OFF_WINDOWS = (3.0, 6.0)
"""Seconds after an event within which its leader may move off."""

STANDSTILL_GAP = 7.0
"""Gap (centre to centre) at standstill of the required deceleration v^2 / (2 (gap - this))."""

MAX_PATH_BRANCHES = 32
MAX_PATH_LANES = 13
"""A lane path follows at most this many branches, each through at most this many lanes."""


@dataclass(frozen=True)
class VehicleTracks:
    """The N vehicles of one record on its grid of T steps.

    Attributes:
        position: ``[N, T, 2]`` box centre, metres. heading: ``[N, T]`` box heading, radians.
        velocity: ``[N, T, 2]`` recorded velocity, m/s (read on runs too short to smooth).
        valid: ``[N, T]`` bool. ego: ``[N]`` bool, the recording vehicle. dt: seconds per step.
    """

    position: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray
    ego: np.ndarray
    dt: float

    @staticmethod
    def from_tracks(tracks: list[Track], dt: float, ego_id: str | None = None) -> VehicleTracks:
        """The tracks of a :data:`VEHICLE_TYPES` type; the one with id ``ego_id`` is the ego."""
        vehicles = [track for track in tracks if track.type in VEHICLE_TYPES]
        if not vehicles:
            raise ValueError("no vehicle tracks")

        def stacked(name: str) -> np.ndarray:
            return np.stack([np.asarray(getattr(track, name)) for track in vehicles])

        return VehicleTracks(
            position=stacked("position").astype(np.float64),
            heading=stacked("heading").astype(np.float64),
            velocity=stacked("velocity").astype(np.float64),
            valid=stacked("valid").astype(bool),
            ego=np.array([track.id == ego_id for track in vehicles]),
            dt=dt,
        )


@dataclass(frozen=True)
class Kinematics:
    """Per-step motion of :class:`VehicleTracks`, each ``[N, T]``, NaN where unknown.

    Attributes:
        speed: m/s. accel: longitudinal, m/s^2. heading: direction of motion, radians.
    """

    speed: np.ndarray
    accel: np.ndarray
    heading: np.ndarray


def contiguous_runs(valid: np.ndarray) -> list[slice]:
    """Every contiguous run of True in ``valid`` ``[T]``."""
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [slice(a, b) for a, b in zip(starts, stops, strict=True)]


def vehicle_kinematics(vehicles: VehicleTracks) -> Kinematics:
    """Smoothed speed, acceleration and direction of motion of every valid run."""
    speed, accel, heading = (np.full(vehicles.valid.shape, np.nan) for _ in range(3))
    for n, valid in enumerate(vehicles.valid):
        for run in contiguous_runs(valid):
            if run.stop - run.start >= SMOOTHING_WINDOW:
                motion = smooth_motion(vehicles.position[n, run], vehicles.dt)
                speed[n, run], accel[n, run] = motion.speed, motion.accel
                heading[n, run] = motion.heading
            else:
                speed[n, run] = np.linalg.norm(vehicles.velocity[n, run], axis=-1)
    return Kinematics(speed, accel, heading)


def stationary_candidates(
    vehicles: VehicleTracks, kinematics: Kinematics, matcher: LaneMatcher
) -> tuple[np.ndarray, np.ndarray]:
    """Highest speed (m/s) and distance of the median position to the nearest lane centreline
    point (metres; points every :data:`~ptnet.tools.calibration.driving_stats.LANE_SPACING`), each
    ``[M]``, of the M non-ego vehicles with >= :data:`MIN_OBSERVED` s of known speed."""
    known = vehicles.valid & np.isfinite(kinematics.speed)
    candidates = np.flatnonzero(~vehicles.ego & (known.sum(1) * vehicles.dt >= MIN_OBSERVED))
    top_speed = np.array([kinematics.speed[n, known[n]].max() for n in candidates])
    median = np.array([np.median(vehicles.position[n, known[n]], axis=0) for n in candidates])
    lane_distance = matcher.tree.query(median.reshape(-1, 2))[0]
    return top_speed.reshape(-1), lane_distance


class LanePaths:
    """Each lane's centreline rolled forward along its successors, one polyline per branch,
    until :data:`LEADER_RANGE` beyond the lane's end or a lane without successors.

    Args:
        lanes: lane id -> :class:`Lane`, in the order of the :class:`LaneMatcher` indices.
    """

    def __init__(self, lanes: dict[str, Lane]) -> None:
        self.lanes = lanes
        self.lane_ids = list(lanes)
        self.length = {
            lane_id: arc_length(np.asarray(lane.centerline, np.float64))[-1]
            for lane_id, lane in lanes.items()
        }
        self._branches: dict[int, list[tuple[np.ndarray, float]]] = {}

    def _chains(self, lane_id: str, needed: float, depth: int = 0) -> list[list[str]]:
        """Lane id sequences from ``lane_id`` covering ``needed`` metres (or ending early)."""
        rest = needed - self.length[lane_id]
        successors = [s for s in self.lanes[lane_id].successors if s in self.lanes]
        if rest <= 0 or not successors or depth + 1 >= MAX_PATH_LANES:
            return [[lane_id]]
        chains: list[list[str]] = []
        for successor in successors:
            for chain in self._chains(successor, rest, depth + 1):
                chains.append([lane_id, *chain])
                if len(chains) >= MAX_PATH_BRANCHES:
                    return chains
        return chains

    def branches(self, lane: int) -> list[tuple[np.ndarray, float]]:
        """Polylines ``[P, 2]`` and their lengths (metres) of the paths starting on lane index
        ``lane``."""
        if lane not in self._branches:
            lane_id = self.lane_ids[lane]
            paths = []
            for chain in self._chains(lane_id, self.length[lane_id] + LEADER_RANGE):
                line = np.concatenate(
                    [np.asarray(self.lanes[c].centerline, np.float64) for c in chain]
                )
                step = np.linalg.norm(np.diff(line, axis=0), axis=1)
                line = line[np.concatenate([[True], step > MIN_DISTINCT_POINT_SPACING])]
                paths.append((line, float(arc_length(line)[-1])))
            self._branches[lane] = paths
        return self._branches[lane]


@dataclass(frozen=True)
class LeaderEvents:
    """Steps of moving followers behind a stopped leader in one record, each ``[E]``.

    Attributes:
        follower_steps: moving steps matched to a lane (scalar; the events are among them).
        step / follower / leader: step and vehicle indices.
        follower_speed: m/s. follower_accel: m/s^2 (NaN on short runs). gap: metres.
        moves_off: window (seconds) -> 1 where the leader moves within it, 0 where not,
            NaN where the record ends first.
    """

    follower_steps: int
    step: np.ndarray
    follower: np.ndarray
    leader: np.ndarray
    follower_speed: np.ndarray
    follower_accel: np.ndarray
    gap: np.ndarray
    moves_off: dict[float, np.ndarray]


def _path_gaps(
    follower_xy: np.ndarray,
    leader_xy: np.ndarray,
    leader_heading: np.ndarray,
    branches: list[tuple[np.ndarray, float]],
) -> np.ndarray:
    """Smallest arc length ahead (metres; inf: not on any branch) of leaders ``[Q, 2]`` with
    box headings ``[Q]`` from their followers ``[Q, 2]`` along the branches of one lane."""
    gap = np.full(len(follower_xy), np.inf)
    points, count = np.vstack([leader_xy, follower_xy]), len(leader_xy)
    for line, length in branches:
        along, cross, tangent = project_onto_polylines(points, line)
        along, follower_along = along[:count], along[count:]
        cross, tangent = cross[:count], tangent[:count]
        ahead = along - follower_along
        on_path = (
            (ahead > 0)
            & (ahead <= LEADER_RANGE)
            & (np.abs(cross) <= PATH_HALF_WIDTH)
            & (along <= length)
            & (np.abs(wrap_angle(leader_heading - tangent)) < LEADER_HEADING)
        )
        gap = np.minimum(gap, np.where(on_path, ahead, np.inf))
    return gap


def moves_off_within(
    speed: np.ndarray, vehicle: np.ndarray, step: np.ndarray, steps: int
) -> np.ndarray:
    """1 where ``vehicle`` ``[E]`` is faster than :data:`MOVING_SPEED` at some step in
    ``(step, step + steps]``, 0 where not, NaN where the record of speeds ``[N, T]`` ends
    first; ``[E]``."""
    num_steps = speed.shape[1]
    moving = np.nan_to_num(speed) > MOVING_SPEED
    first_from = np.where(moving, np.arange(num_steps), num_steps)
    first_from = np.minimum.accumulate(first_from[:, ::-1], axis=1)[:, ::-1]
    first_after = np.concatenate([first_from[:, 1:], np.full((len(speed), 1), num_steps)], 1)
    moves_at = first_after[vehicle, step]
    moved = (moves_at < num_steps) & (moves_at - step <= steps)
    censored = ~moved & (step + steps >= num_steps)
    return np.where(censored, np.nan, moved.astype(np.float64))


def stopped_leader_events(
    vehicles: VehicleTracks, kinematics: Kinematics, matcher: LaneMatcher, paths: LanePaths
) -> LeaderEvents:
    """The :class:`LeaderEvents` of one record on the map of ``matcher`` and ``paths``."""
    position, valid = vehicles.position, vehicles.valid
    follower, step = np.nonzero(valid & (np.nan_to_num(kinematics.speed) > MOVING_SPEED))
    lane = matcher.match(position[follower, step], kinematics.heading[follower, step])[0]
    follower, step, lane = follower[lane >= 0], step[lane >= 0], lane[lane >= 0]
    # Candidates near enough to be on the path: the follower is within MATCH_DISTANCE of it.
    distance = np.linalg.norm(position[:, step] - position[follower, step], axis=-1)  # [N, F]
    near = valid[:, step] & (distance <= LEADER_RANGE + PATH_HALF_WIDTH + MATCH_DISTANCE)
    near[follower, np.arange(len(follower))] = False
    candidate, pair_of = np.nonzero(near)  # pair p: vehicle candidate[p], follower step pair_of[p]
    gap = np.full(len(candidate), np.inf)
    for k in np.unique(lane[pair_of]):
        pairs = np.flatnonzero(lane[pair_of] == k)
        f, t, c = follower[pair_of[pairs]], step[pair_of[pairs]], candidate[pairs]
        gap[pairs] = _path_gaps(
            position[f, t], position[c, t], vehicles.heading[c, t], paths.branches(k)
        )
    order = np.lexsort((gap, pair_of))
    nearest = order[np.concatenate([[True], np.diff(pair_of[order]) != 0])] if len(order) else order
    nearest = nearest[np.isfinite(gap[nearest])]
    leader, event = candidate[nearest], pair_of[nearest]
    stopped = kinematics.speed[leader, step[event]] < STOPPED_SPEED
    leader, event = leader[stopped], event[stopped]
    f, t = follower[event], step[event]
    return LeaderEvents(
        follower_steps=len(follower),
        step=t,
        follower=f,
        leader=leader,
        follower_speed=kinematics.speed[f, t],
        follower_accel=kinematics.accel[f, t],
        gap=gap[nearest][stopped],
        moves_off={
            window: moves_off_within(kinematics.speed, leader, t, round(window / vehicles.dt))
            for window in MOVE_OFF_WINDOWS
        },
    )


@dataclass(frozen=True)
class RecordMeasures:
    """What one record contributes: :func:`stationary_candidates` and its events."""

    top_speed: np.ndarray
    lane_distance: np.ndarray
    events: LeaderEvents


def measure_record(
    vehicles: VehicleTracks, matcher: LaneMatcher, paths: LanePaths
) -> RecordMeasures:
    """Stationary candidates and stopped-leader events of one record."""
    kinematics = vehicle_kinematics(vehicles)
    top_speed, lane_distance = stationary_candidates(vehicles, kinematics, matcher)
    return RecordMeasures(
        top_speed, lane_distance, stopped_leader_events(vehicles, kinematics, matcher, paths)
    )


@dataclass(frozen=True)
class Rate:
    """``hits`` of ``total``; ``leaders``: distinct leaders among the total (-1: not about
    leaders); ``censored``: left out of the total as the record ended first."""

    hits: int
    total: int
    leaders: int = -1
    censored: int = 0

    @property
    def share(self) -> float:
        return self.hits / self.total if self.total else np.nan


@dataclass(frozen=True)
class Spread:
    """Median, 10th and 90th percentiles of ``count`` values (NaN when none)."""

    median: float
    p10: float
    p90: float
    count: int


def spread(values: np.ndarray) -> Spread:
    """:class:`Spread` of the finite ``values`` ``[N]``."""
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return Spread(np.nan, np.nan, np.nan, 0)
    p10, median, p90 = np.percentile(values, [10, 50, 90])
    return Spread(float(median), float(p10), float(p90), len(values))


def stopped_statistics(records: list[RecordMeasures]) -> dict[str, Rate | Spread]:
    """The stopped-vehicle table of :mod:`ptnet.tools.calibration.calibrate` over ``records``, by
    row name.

    Distinct leaders are counted per record (a leader is one vehicle of one record).
    """
    if not records:
        raise ValueError("no records to measure")
    top_speed = np.concatenate([r.top_speed for r in records])
    lane_distance = np.concatenate([r.lane_distance for r in records])
    stationary = top_speed < STOPPED_SPEED
    in_lane = stationary & (lane_distance <= IN_LANE_DISTANCE)

    def joined(name: str) -> np.ndarray:
        return np.concatenate([getattr(r.events, name) for r in records])

    def leaders(keep: list[np.ndarray]) -> int:
        return sum(len(np.unique(r.events.leader[k])) for r, k in zip(records, keep, strict=True))

    every = [np.ones(len(r.events.leader), bool) for r in records]
    speed, gap = joined("follower_speed"), joined("gap")
    braking = gap > STANDSTILL_GAP
    required = speed[braking] ** 2 / (2.0 * (gap[braking] - STANDSTILL_GAP))
    stats: dict[str, Rate | Spread] = {
        f"stationary (< {STOPPED_SPEED:g} m/s, >= {MIN_OBSERVED:g} s seen)": Rate(
            int(stationary.sum()), len(top_speed)
        ),
        f"of them in a lane (<= {IN_LANE_DISTANCE:g} m)": Rate(
            int(in_lane.sum()), int(stationary.sum())
        ),
        f"moving steps behind a stopped leader (<= {LEADER_RANGE:g} m)": Rate(
            len(speed), sum(r.events.follower_steps for r in records), leaders(every)
        ),
        "follower speed (m/s)": spread(speed),
        "gap (m)": spread(gap),
        "follower accel (m/s^2)": spread(joined("follower_accel")),
        f"required decel v^2/2(gap-{STANDSTILL_GAP:g}) (m/s^2)": spread(required),
    }
    for window in MOVE_OFF_WINDOWS:
        moves = [r.events.moves_off[window] for r in records]
        known = [np.isfinite(m) for m in moves]
        joined_moves = np.concatenate(moves)
        stats[f"leader moving again within {window:g} s"] = Rate(
            int(np.nansum(joined_moves)),
            int(np.isfinite(joined_moves).sum()),
            leaders(known),
            int(np.isnan(joined_moves).sum()),
        )
    return stats


def as_dict(stats: dict[str, Rate | Spread]) -> dict[str, dict[str, float]]:
    """``stats`` as plain dicts (for JSON), rates with their share."""
    return {
        name: asdict(row) | ({"share": row.share} if isinstance(row, Rate) else {})
        for name, row in stats.items()
    }
