"""Routes through the synthetic town's lane graph: one vehicle's reference polyline and what
lies along it (stop lines, intersection connectors).

:func:`build_route` drives the lane graph from a start point: at every junction it picks a
movement (left / straight / right) at random, changing into the neighbour lane first when the
movement leaves from there (a smooth quintic lateral transition over 30-50 m); some routes leave
the map, either pulling over ~3 m to the right of the kerb lane (:data:`PULL_OVER`) or turning
into a driveway (:data:`DRIVEWAY`, a right arc off the road), and end where the vehicle stops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.town import ROAD, STRAIGHT, Town, polyline_normals

PULL_OVER = "pull_over"
DRIVEWAY = "driveway"


@dataclass(frozen=True)
class Route:
    """One vehicle's reference polyline and what lies along it.

    Attributes:
        points: ``[P, 2]`` metres, consecutive points distinct.
        speed_limit: ``[P]`` m/s of the lane each point belongs to.
        stop_arcs: ``[S]`` arc lengths (metres from the start) of the stop lines on the route.
        connectors: ids of the intersection connectors on the route, in order.
        connector_spans: ``[C, 2]`` arc lengths (metres) where each connector starts and ends.
        off_map: :data:`PULL_OVER`, :data:`DRIVEWAY` or None (the route ends there).
        lane_changes: number of lane changes on the route.
        halt: ``(arc length of the rear axle, seconds)`` of the vehicle's halt in its lane, or
            None.
    """

    points: np.ndarray
    speed_limit: np.ndarray
    stop_arcs: np.ndarray
    connectors: tuple[str, ...]
    connector_spans: np.ndarray
    off_map: str | None
    lane_changes: int
    halt: tuple[float, float] | None = None

    @property
    def length(self) -> float:
        """Arc length, metres."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


class _RouteBuilder:
    """Concatenates lane pieces that share their end points."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self.limits: list[np.ndarray] = []
        self.length = 0.0

    def add(self, points: np.ndarray, limit: float) -> None:
        if self.points:
            points = points[1:]
            previous = self.points[-1][-1:]
        else:
            previous = points[:1]
        steps = np.diff(np.concatenate([previous, points]), axis=0)
        self.length += float(np.linalg.norm(steps, axis=1).sum())
        self.points.append(points)
        self.limits.append(np.full(len(points), limit))


def _smoothstep(u: np.ndarray) -> np.ndarray:
    """Quintic 0 -> 1 on [0, 1] with zero slope and curvature at both ends (clipped outside)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 + u * (-15.0 + 6.0 * u))


def _transition_weights(count: int, start: int, steps: int) -> np.ndarray:
    """``[count]`` weights: 0 before ``start``, smoothly 1 after ``start + steps``."""
    return _smoothstep((np.arange(count) - start) / steps)


def _lane_change(
    here: np.ndarray,
    there: np.ndarray,
    index: int,
    speed: float,
    rng: np.random.Generator,
    config: SyntheticTownConfig,
) -> np.ndarray | None:
    """Points from ``here[index]`` blending into the parallel lane ``there`` (``[P, 2]`` each,
    point-wise abreast), or None where the lane is too short for the transition."""
    spacing = float(np.linalg.norm(here[-1] - here[0])) / (len(here) - 1)
    low, high = config.lane_change_length
    distance = float(np.clip(rng.uniform(2.8, 3.6) * speed, low, high))
    steps = int(np.ceil(distance / spacing))
    last_start = len(here) - 1 - steps - int(np.ceil(10.0 / spacing))
    first_start = index + 2
    if last_start < first_start:
        return None
    start = int(rng.integers(first_start, last_start + 1))
    weight = _transition_weights(len(here), start, steps)[index:, None]
    return (1.0 - weight) * here[index:] + weight * there[index:]


def _off_map_tail(
    lane: np.ndarray, index: int, kind: str, rng: np.random.Generator, config: SyntheticTownConfig
) -> np.ndarray | None:
    """Points from ``lane[index]`` (``[P, 2]``) that leave the lane to the right and end where
    the vehicle stops, or None where the lane is too short."""
    spacing = float(np.linalg.norm(np.diff(lane, axis=0), axis=1).mean())
    tangent, right = polyline_normals(lane)
    if kind == PULL_OVER:
        steps = int(np.ceil(rng.uniform(20.0, 30.0) / spacing))
        hold = int(np.ceil(rng.uniform(8.0, 12.0) / spacing))
        last_start = len(lane) - 1 - steps - hold
        if last_start < index + 2:
            return None
        start = int(rng.integers(index + 2, last_start + 1))
        end = start + steps + hold + 1
        weight = _transition_weights(len(lane), start, steps)[index:end, None]
        offset = rng.uniform(*config.pull_over_offset)
        return lane[index:end] + offset * weight * right[index:end]
    margin = int(np.ceil(8.0 / spacing))
    last_start = len(lane) - 1 - margin
    if last_start < index + 2 + margin:
        return None
    start = int(rng.integers(index + 2 + margin, last_start + 1))
    radius = rng.uniform(*config.driveway_radius)
    centre = lane[start] + radius * right[start]
    angles = np.linspace(0.0, np.pi / 2, int(np.ceil(radius * np.pi / 2)) + 1)[1:, None]
    arc = centre - radius * np.cos(angles) * right[start] + radius * np.sin(angles) * tangent[start]
    straight = rng.uniform(8.0, 12.0)
    drive = (
        arc[-1] + np.linspace(0.0, straight, int(np.ceil(straight)) + 1)[1:, None] * right[start]
    )
    return np.concatenate([lane[index : start + 1], arc, drive])


def build_route(
    town: Town,
    rng: np.random.Generator,
    start_lane: str,
    start_index: int,
    length: float,
    desired_speed_factor: float,
    off_map: str | None,
    off_map_after: float,
    config: SyntheticTownConfig,
) -> Route:
    """Drive the lane graph from point ``start_index`` of road lane ``start_lane``.

    At each junction a movement (left / straight / right) available from the road is picked at
    random (straight ``config.straight_weight`` times as likely as each turn); when it leaves
    from the neighbour lane the route changes lanes first (if the lane is long enough). With
    ``off_map`` set, the first kerb lane reached after ``off_map_after`` metres (with room for
    it) is left that way and the route ends; otherwise it runs for at least ``length`` metres.
    """
    builder = _RouteBuilder()
    stop_arcs: list[float] = []
    connectors: list[str] = []
    spans: list[tuple[float, float]] = []
    lane_id, index, lane_changes, left_map = start_lane, start_index, 0, None
    while builder.length < length:
        lane = town.lanes[lane_id]
        limit = float(lane.speed_limit)
        if town.kinds[lane_id] != ROAD:
            entry = builder.length
            builder.add(lane.centerline[index:], limit)
            connectors.append(lane_id)
            spans.append((entry, builder.length))
            lane_id, index = lane.successors[0], 0
            continue
        if off_map and builder.length >= off_map_after and not lane.right_neighbours:
            tail = _off_map_tail(lane.centerline, index, off_map, rng, config)
            if tail is not None:
                builder.add(tail, limit)
                left_map = off_map
                break
        options = [(c, lane_id) for c in lane.successors] + [
            (c, other)
            for other in lane.left_neighbours + lane.right_neighbours
            for c in town.lanes[other].successors
        ]
        movements = sorted({town.kinds[c] for c, _ in options})
        weights = np.array([config.straight_weight if m == STRAIGHT else 1.0 for m in movements])
        movement = movements[rng.choice(len(movements), p=weights / weights.sum())]
        chosen = [(c, source) for c, source in options if town.kinds[c] == movement]
        own = [c for c, source in chosen if source == lane_id]
        points = None
        if not own:
            connector, target = chosen[rng.integers(len(chosen))]
            speed = desired_speed_factor * limit
            points = _lane_change(
                lane.centerline, town.lanes[target].centerline, index, speed, rng, config
            )
        if points is None:
            own = own or list(lane.successors)
            connector, target = own[rng.integers(len(own))], lane_id
            points = lane.centerline[index:]
        else:
            lane_changes += 1
        builder.add(points, limit)
        if target in town.stop_lanes:
            stop_arcs.append(builder.length)
        lane_id, index = connector, 0
    return Route(
        points=np.concatenate(builder.points),
        speed_limit=np.concatenate(builder.limits),
        stop_arcs=np.asarray(stop_arcs, dtype=np.float64),
        connectors=tuple(connectors),
        connector_spans=np.asarray(spans, dtype=np.float64).reshape(-1, 2),
        off_map=left_map,
        lane_changes=lane_changes,
    )
