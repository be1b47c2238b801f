"""Traffic simulation: varied drivers on random routes, IDM + lane keeping, kinematic bicycle.

Each simulated vehicle follows a reference path built once from its route through the lane
graph: at every junction it picks a movement (left / straight / right) at random, changing into
the neighbour lane first when the movement leaves from there (a smooth quintic lateral transition
over 30-50 m); some vehicles leave the map, either pulling over ~3 m to the right of the kerb
lane or turning into a driveway (a right arc off the road), and stop there.

Per simulation step (``sim_dt``), vectorised over all vehicles of all logs at once (vehicles of
different logs never interact; pairwise terms are ``[L, N, N]``):

* longitudinal: the Intelligent Driver Model towards the desired speed, read from a preview
  speed profile (speed limit times the driver's factor, capped at
  ``sqrt(a_lat_comfort / curvature)`` and lowered ahead of slow stretches so that they are reached
  at a comfortable deceleration), and following the leader found geometrically ahead on the
  vehicle's own path; braking at constant deceleration for the next stop line (full stop, wait
  ``stop_wait``, go), for the end of the path and, at intersections, for a vehicle with right of
  way on a crossing or merging connector (first come, first served; vehicles that can no longer
  stop comfortably go first); with ``halt_probability``, some vehicles also halt once in their
  lane, away from junctions and stop lines, and stand for ``halt_duration`` (a stop target like
  a stop line's, with its own wait), so that the traffic behind them queues;
* lateral: rear-axle lane keeping (:func:`_lane_keeping_steer`): the curvature feed-forward
  ``atan(wheelbase k)`` plus the rear axle's heading error and a Stanley-like cross-track term
  ``-atan(gain e / (1 + v))``, so that without offsets the rear axle stays on the path, in
  steady turns too (the curvature is counted once). The reference is shifted sideways by each
  driver's behaviour: a corner cut towards the inside of left and right turns (a per-driver
  amount times the path curvature averaged over 15 m, full at ``corner_cut_curvature``) plus a
  smooth Ornstein-Uhlenbeck lane drift (per-driver std and time constant), together within
  ``max_lane_offset``; these ranges come from ``python -m ptnet.tasks.calibrate`` on real AV2
  recordings. The steering angle and rate are limited, the angle also by the grip limit
  ``max_lateral_acceleration / v^2``;
* dynamics: the kinematic bicycle model about the rear axle; speed never negative and the
  acceleration within ``acceleration_limits``.

The recorded state is the rear-axle midpoint (the point whose velocity is along the heading, so
the vehicle has no lateral slip there), the yaw and the speed, every ``dt`` seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.town import ROAD, STRAIGHT, Town, polyline_normals

PATH_SPACING = 1.0
"""Reference paths are resampled every metre, so arc length in metres is a fractional index."""

LEADER_RANGE = 80.0
"""Leaders are looked for up to this far ahead (metres)."""

LEADER_LATERAL = 2.0
"""A vehicle is on the path when its centre is within this distance (metres) of it."""

LEADER_MAX_ANGLE = np.pi / 3
"""A leader's heading is within this angle (radians) of the path direction where it stands."""

STOP_REACHED = 1.0
"""A stop is made once the rear axle is this close (metres) to its target and the speed is 0."""

STOP_LINE_MARGIN = 0.3
"""The front bumper stops this far (metres) before the stop line or the end of the path."""

SPEED_PREVIEW = 0.5
"""The desired speed is read this many seconds of travel ahead on the profile."""

BRAKE_ONSET = 0.6
"""Drivers start braking for a stop once it takes this fraction of their comfortable
deceleration."""

PROFILE_DECELERATION = 0.8
"""Slow stretches ahead are planned for at this fraction of the comfortable deceleration."""

YIELD_HORIZON = 10.0
"""Vehicles this close (metres, front bumper to box) to an intersection take part in its
right-of-way (or closer than :data:`YIELD_TIME` seconds of travel)."""

YIELD_TIME = 4.0
"""Seconds of travel to an intersection box within which a vehicle takes part in its right of
way."""

STANLEY_SOFTENING = 1.0
"""Speed (m/s) added to the cross-track term's denominator so it stays finite at rest."""

CORNER_SMOOTHING = 15.0
"""Metres of path (Hann window) over which the curvature behind the corner-cutting offset is
averaged, so the offset builds up before a turn and fades after it."""

SKIP_DECELERATION = 0.8
"""At the start a stop is skipped if making it would take more than this fraction of the
hardest allowed braking."""

START_SPACING = 15.0
"""Metres between the start positions of the driven vehicles (and from parked ones)."""

PARKED_SPACING = 8.0
"""Metres between parked vehicles."""

HALT_CLEARANCE = 15.0
"""A halt keeps this far (metres of route) from connectors, stop lines and the route's end."""

HALT_START = 30.0
"""A halt lies at least this far (metres) along the route: farther than any vehicle needs to
stop from its initial speed, so no halt is skipped as too close at the start."""

PULL_OVER = "pull_over"
DRIVEWAY = "driveway"


@dataclass(frozen=True)
class Drivers:
    """Per-vehicle driver and vehicle parameters, each an array ``[M]``.

    Attributes:
        desired_speed_factor: desired speed / speed limit.
        time_headway: IDM time gap, seconds.
        min_gap: IDM standstill gap, metres.
        max_acceleration: IDM maximum acceleration, m/s^2.
        comfortable_deceleration: IDM comfortable deceleration, m/s^2 (positive).
        lateral_acceleration_comfort: curve comfort, m/s^2.
        stop_wait: seconds standing at a stop line.
        wheelbase, front_overhang, rear_overhang: metres.
    """

    desired_speed_factor: np.ndarray
    time_headway: np.ndarray
    min_gap: np.ndarray
    max_acceleration: np.ndarray
    comfortable_deceleration: np.ndarray
    lateral_acceleration_comfort: np.ndarray
    stop_wait: np.ndarray
    wheelbase: np.ndarray
    front_overhang: np.ndarray
    rear_overhang: np.ndarray

    @property
    def length(self) -> np.ndarray:
        """``[M]`` bumper-to-bumper length, metres."""
        return self.wheelbase + self.front_overhang + self.rear_overhang


def sample_drivers(rng: np.random.Generator, count: int, config: SyntheticTownConfig) -> Drivers:
    """Draw ``count`` drivers from the ranges in ``config``."""
    names = (
        "desired_speed_factor",
        "time_headway",
        "min_gap",
        "max_acceleration",
        "comfortable_deceleration",
        "lateral_acceleration_comfort",
        "stop_wait",
        "wheelbase",
    )
    values = {name: rng.uniform(*getattr(config, name), size=count) for name in names}
    values["front_overhang"] = rng.uniform(*config.overhang, size=count)
    values["rear_overhang"] = rng.uniform(*config.overhang, size=count)
    return Drivers(**values)


def sample_lane_keeping(
    rng: np.random.Generator, count: int, steps: int, config: SyntheticTownConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Corner-cutting amounts ``[count, 2]`` (metres, left and right turns) and lane drift
    ``[count, steps]`` (metres, + left, every ``sim_dt``) of ``count`` drivers.

    The drift is an Ornstein-Uhlenbeck process passed through a first-order lag of the same
    time constant (so the lateral offset is smooth), with per-driver stationary standard
    deviation ``config.lane_drift_std`` and time constant ``config.lane_drift_time``, started
    from its stationary distribution.
    """
    corner_cut = np.stack(
        [
            rng.uniform(*config.corner_cut_left, size=count),
            rng.uniform(*config.corner_cut_right, size=count),
        ],
        axis=1,
    )
    std = rng.uniform(*config.lane_drift_std, size=count)
    tau = rng.uniform(*config.lane_drift_time, size=count)
    white = rng.standard_normal((steps + 1, count))
    decay = np.exp(-config.sim_dt / tau)
    # A lag of time constant tau halves the OU variance: drive it with sqrt(2) std.
    innovation = np.sqrt(2.0 * (1.0 - decay**2)) * std
    lag = config.sim_dt / tau
    driver = np.sqrt(2.0) * std * white[0]
    drift = np.empty((count, steps))
    drift[:, 0] = std * rng.standard_normal(count)
    for step in range(1, steps):
        driver = decay * driver + innovation * white[step]
        drift[:, step] = drift[:, step - 1] + lag * (driver - drift[:, step - 1])
    return corner_cut, drift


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


def _random_lane_points(
    town: Town,
    rng: np.random.Generator,
    lane_ids: tuple[str, ...],
    count: int,
    min_distance: float,
    taken: list[np.ndarray],
    margin: int = 0,
) -> list[tuple[str, int]]:
    """``count`` (lane id, point index) picks on ``lane_ids`` (weighted by length), each at least
    ``min_distance`` metres from the others and from ``taken`` (extended in place)."""
    lengths = np.array([len(town.lanes[i].centerline) for i in lane_ids], dtype=np.float64)
    picks: list[tuple[str, int]] = []
    for _ in range(200 * count):
        if len(picks) == count:
            break
        lane_id = lane_ids[rng.choice(len(lane_ids), p=lengths / lengths.sum())]
        line = town.lanes[lane_id].centerline
        if len(line) <= 2 * margin + 2:
            continue
        index = int(rng.integers(margin, len(line) - 1 - margin))
        if all(np.linalg.norm(line[index] - other) >= min_distance for other in taken):
            picks.append((lane_id, index))
            taken.append(line[index])
    if len(picks) < count:
        raise ValueError(f"town {town.index}: no room for {count} vehicles {min_distance} m apart")
    return picks


@dataclass(frozen=True)
class _Paths:
    """Reference paths of ``M`` vehicles resampled every :data:`PATH_SPACING`, flattened to
    ``[M * K]`` (row m at ``m * K``) for gathers.

    Attributes:
        x, y: metres. heading: radians (unwrapped along each path). curvature: 1/m.
        speed: preview speed profile, m/s.
        cut: corner-cutting offset of the driver (+ left, towards the inside of left turns),
            metres. cut_slope: its derivative along the path.
        width: K. end: ``[M]`` usable arc length, metres.
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    speed: np.ndarray
    cut: np.ndarray
    cut_slope: np.ndarray
    width: int
    end: np.ndarray


def _corner_cut(
    curvature: np.ndarray, corner_cut: np.ndarray, config: SyntheticTownConfig
) -> np.ndarray:
    """``[M, K]`` lateral offset (metres, + left) towards the inside of the turns of paths with
    ``curvature`` ``[M, K]`` (1/m): each driver's cut ``corner_cut`` ``[M, 2]`` (metres, left
    and right turns) times the curvature averaged over :data:`CORNER_SMOOTHING` metres,
    relative to ``config.corner_cut_curvature`` (full cut at and above it)."""
    taps = np.hanning(int(CORNER_SMOOTHING / PATH_SPACING) + 2)[1:-1]
    taps /= taps.sum()
    half = len(taps) // 2
    padded = np.pad(curvature, ((0, 0), (half, len(taps) - 1 - half)), mode="edge")
    window = np.lib.stride_tricks.sliding_window_view(padded, len(taps), axis=1)
    smooth = window @ taps
    share = np.clip(smooth / config.corner_cut_curvature, -1.0, 1.0)
    return np.where(share > 0.0, corner_cut[:, :1], corner_cut[:, 1:]) * share


def _resample_paths(
    routes: list[Route], drivers: Drivers, corner_cut: np.ndarray, config: SyntheticTownConfig
) -> _Paths:
    """Uniformly resample ``routes`` and compute headings, curvature, the speed profile and
    the corner-cutting offset (``corner_cut`` ``[M, 2]`` metres per driver, left and right)."""
    lengths = np.array([route.length for route in routes])
    width = int(np.ceil(lengths.max() / PATH_SPACING)) + 8
    arcs = np.arange(width) * PATH_SPACING
    xs, ys, limits = (np.empty((len(routes), width)) for _ in range(3))
    for m, route in enumerate(routes):
        cumulative = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(route.points, axis=0), axis=1))]
        )
        tangent = route.points[-1] - route.points[-2]
        tangent /= np.linalg.norm(tangent)
        beyond = np.maximum(arcs - cumulative[-1], 0.0)
        xs[m] = np.interp(arcs, cumulative, route.points[:, 0]) + beyond * tangent[0]
        ys[m] = np.interp(arcs, cumulative, route.points[:, 1]) + beyond * tangent[1]
        limits[m] = np.interp(arcs, cumulative, route.speed_limit)
    heading = np.unwrap(np.arctan2(np.gradient(ys, axis=1), np.gradient(xs, axis=1)), axis=1)
    curvature = np.gradient(heading, PATH_SPACING, axis=1)
    padded = np.pad(curvature, ((0, 0), (1, 1)), mode="edge")
    curvature = (padded[:, :-2] + padded[:, 1:-1] + padded[:, 2:]) / 3.0
    window = np.lib.stride_tricks.sliding_window_view(
        np.pad(np.abs(curvature), ((0, 0), (3, 3)), mode="edge"), 7, axis=1
    )
    curve_speed = np.sqrt(
        drivers.lateral_acceleration_comfort[:, None] / np.maximum(window.max(axis=2), 1e-6)
    )
    target = np.minimum(drivers.desired_speed_factor[:, None] * limits, curve_speed)
    decel = PROFILE_DECELERATION * drivers.comfortable_deceleration[:, None]
    reach = np.minimum.accumulate((target**2 + 2.0 * decel * arcs)[:, ::-1], axis=1)[:, ::-1]
    speed = np.sqrt(np.maximum(reach - 2.0 * decel * arcs, 0.0))
    cut = _corner_cut(curvature, corner_cut, config)
    return _Paths(
        x=xs.ravel(),
        y=ys.ravel(),
        heading=heading.ravel(),
        curvature=curvature.ravel(),
        speed=speed.ravel(),
        cut=cut.ravel(),
        cut_slope=np.gradient(cut, PATH_SPACING, axis=1).ravel(),
        width=width,
        end=lengths,
    )


class _PathSampler:
    """Linear interpolation of flattened path arrays at per-vehicle arc lengths."""

    def __init__(self, paths: _Paths) -> None:
        self.paths = paths
        self.base = np.arange(len(paths.end)) * paths.width
        self.top = (paths.width - 1) * PATH_SPACING - 1e-6

    def locate(
        self, arc: np.ndarray, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flat index and fraction of ``arc`` (metres) on path ``rows`` (all when None)."""
        position = np.clip(arc, 0.0, self.top) / PATH_SPACING
        whole = np.floor(position)
        base = self.base if rows is None else self.base[rows]
        return base + whole.astype(np.int64), position - whole

    @staticmethod
    def at(values: np.ndarray, where: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """``values`` (flattened ``[M * K]``) interpolated at ``where`` from :meth:`locate`."""
        index, fraction = where
        return values[index] + fraction * (values[index + 1] - values[index])

    def project(
        self,
        px: np.ndarray,
        py: np.ndarray,
        arc: np.ndarray,
        rows: np.ndarray | None = None,
        iterations: int = 2,
    ) -> np.ndarray:
        """Arc length of the foot of points ``(px, py)`` near ``arc`` on path ``rows``."""
        for _ in range(iterations):
            where = self.locate(arc, rows)
            heading = self.at(self.paths.heading, where)
            dx = px - self.at(self.paths.x, where)
            dy = py - self.at(self.paths.y, where)
            arc = np.clip(arc + dx * np.cos(heading) + dy * np.sin(heading), 0.0, self.top)
        return arc


def _idm_brake(
    gap: np.ndarray, speed: np.ndarray, closing: np.ndarray, drivers: Drivers
) -> np.ndarray:
    """IDM interaction term (m/s^2, <= 0) for a ``gap`` (metres) closed at ``closing`` m/s."""
    desired = drivers.min_gap + np.maximum(
        0.0,
        speed * drivers.time_headway
        + speed
        * closing
        / (2.0 * np.sqrt(drivers.max_acceleration * drivers.comfortable_deceleration)),
    )
    return -drivers.max_acceleration * (desired / np.maximum(gap, 0.1)) ** 2


def _stopping(distance: np.ndarray, speed: np.ndarray, drivers: Drivers) -> np.ndarray:
    """Acceleration (m/s^2; +inf where not braking yet) to stop ``distance`` metres ahead: the
    constant deceleration that stops there, once it exceeds :data:`BRAKE_ONSET` times the
    comfortable deceleration (drivers hold their speed until then)."""
    need = speed**2 / (2.0 * np.maximum(distance, 0.05))
    return np.where(need > BRAKE_ONSET * drivers.comfortable_deceleration, -need, np.inf)


def _leaders(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    arc: np.ndarray,
    sampler: _PathSampler,
    drivers: Drivers,
    logs: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Gap (metres, front bumper to rear bumper; inf when none) to the nearest vehicle ahead on
    each vehicle's own path within its log, and that leader's speed along the path (m/s)."""
    count = len(x) // logs
    centre_offset = drivers.length / 2.0 - drivers.rear_overhang
    cx = (x + centre_offset * np.cos(heading)).reshape(logs, count)
    cy = (y + centre_offset * np.sin(heading)).reshape(logs, count)
    rx, ry = x.reshape(logs, count), y.reshape(logs, count)
    dx = cx[:, None, :] - rx[:, :, None]
    dy = cy[:, None, :] - ry[:, :, None]
    distance2 = dx * dx + dy * dy
    forward = (
        dx * np.cos(heading).reshape(logs, count)[:, :, None]
        + dy * np.sin(heading).reshape(logs, count)[:, :, None]
    ) > 0.0
    candidate = forward & (distance2 < LEADER_RANGE**2)
    candidate &= ~np.eye(count, dtype=bool)[None]
    log, row, other = np.nonzero(candidate)
    me, them = log * count + row, log * count + other
    px, py = cx.ravel()[them], cy.ravel()[them]
    foot = sampler.project(px, py, arc[me] + np.sqrt(distance2[log, row, other]), me)
    where = sampler.locate(foot, me)
    path_heading = sampler.at(sampler.paths.heading, where)
    lateral = np.cos(path_heading) * (py - sampler.at(sampler.paths.y, where)) - np.sin(
        path_heading
    ) * (px - sampler.at(sampler.paths.x, where))
    alignment = np.cos(heading[them] - path_heading)
    ahead = foot - arc[me]
    valid = (
        (np.abs(lateral) < LEADER_LATERAL)
        & (alignment > np.cos(LEADER_MAX_ANGLE))
        & (ahead > 0.0)
        & (ahead < LEADER_RANGE)
    )
    gaps = np.full((len(x), count), np.inf)
    leads = np.full((len(x), count), np.inf)
    speeds = np.zeros((len(x), count))
    me, other = me[valid], other[valid]
    gaps[me, other] = (
        ahead[valid]
        - drivers.wheelbase[me]
        - drivers.front_overhang[me]
        - drivers.length[them[valid]] / 2.0
    )
    leads[me, other] = ahead[valid]
    speeds[me, other] = speed[them[valid]] * alignment[valid]
    # Two vehicles side by side can each see the other ahead; only the one behind follows.
    leads = leads.reshape(logs, count, count)
    swapped = leads.transpose(0, 2, 1)
    behind = (leads > swapped) | (
        (leads == swapped) & ~np.eye(count, dtype=bool) & np.tri(count, k=-1, dtype=bool)
    )
    gaps[~(np.isinf(swapped) | behind).reshape(len(x), count)] = np.inf
    nearest = np.argmin(gaps, axis=1)
    rows = np.arange(len(x))
    return gaps[rows, nearest], speeds[rows, nearest]


@dataclass(frozen=True)
class SimulatedLogs:
    """True motion of every vehicle of every log at the recording rate.

    Vehicles ``[:vehicles_per_log]`` of a log are driven, the rest are parked.

    Attributes:
        town_of_log: ``[L]`` town index of each log.
        position: ``[L, V, T, 2]`` rear-axle midpoint, metres.
        heading: ``[L, V, T]`` yaw in [-pi, pi), radians.
        speed: ``[L, V, T]`` m/s, never negative (velocity = speed * (cos, sin) heading).
        parked: ``[V]`` True for the parked vehicles.
        off_map: ``[L, V]`` :data:`PULL_OVER`, :data:`DRIVEWAY` or "" (parked: "").
        lane_changes: ``[L, V]`` number of lane changes on each vehicle's route.
        halted: ``[L, V]`` True for the vehicles whose route has a halt in its lane.
    """

    town_of_log: np.ndarray
    position: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    parked: np.ndarray
    off_map: np.ndarray
    lane_changes: np.ndarray
    halted: np.ndarray


def _place_log(
    town: Town,
    rng: np.random.Generator,
    drivers: Drivers,
    config: SyntheticTownConfig,
) -> tuple[list[Route], np.ndarray, np.ndarray]:
    """Routes of one log's driven vehicles and the poses ``[P, 2]``, ``[P]`` of its parked ones."""
    taken: list[np.ndarray] = []
    starts = _random_lane_points(
        town, rng, town.road_lane_ids, config.vehicles_per_log, START_SPACING, taken
    )
    parked = _random_lane_points(
        town,
        rng,
        town.rightmost_road_lane_ids,
        config.parked_per_log,
        PARKED_SPACING,
        taken,
        margin=3,
    )
    duration = config.warmup + config.log_duration
    routes = []
    for n, (lane_id, index) in enumerate(starts):
        factor = float(drivers.desired_speed_factor[n])
        reach = factor * town.max_speed_limit * duration
        off_map = None
        if rng.random() < config.off_map_probability:
            off_map = DRIVEWAY if rng.random() < config.driveway_fraction else PULL_OVER
        routes.append(
            build_route(
                town,
                rng,
                lane_id,
                index,
                reach + 60.0,
                factor,
                off_map,
                rng.uniform(*config.off_map_after),
                config,
            )
        )
    poses = []
    for lane_id, index in parked:
        tangent, right = polyline_normals(town.lanes[lane_id].centerline)
        offset = rng.uniform(*config.pull_over_offset)
        point = town.lanes[lane_id].centerline[index] + offset * right[index]
        poses.append((point, np.arctan2(tangent[index, 1], tangent[index, 0])))
    positions = np.array([p for p, _ in poses]).reshape(-1, 2)
    headings = np.array([h for _, h in poses])
    if config.halt_probability > 0:
        routes = [_with_halt(route, rng, config) for route in routes]
    return routes, positions, headings


def _with_halt(route: Route, rng: np.random.Generator, config: SyntheticTownConfig) -> Route:
    """``route`` with a halt, with probability ``config.halt_probability``: after a distance
    drawn from ``halt_after`` (at least :data:`HALT_START`), moved forward out of the
    :data:`HALT_CLEARANCE` of every connector and stop line, standing for a time drawn from
    ``halt_duration``; none where that leaves no room before the route's end."""
    if rng.random() >= config.halt_probability:
        return route
    arc = max(rng.uniform(*config.halt_after), HALT_START)
    duration = rng.uniform(*config.halt_duration)
    kept_clear = sorted(
        [(entry, exit_) for entry, exit_ in route.connector_spans]
        + [(stop, stop) for stop in route.stop_arcs]
    )
    for start, end in kept_clear:
        if start - HALT_CLEARANCE <= arc <= end + HALT_CLEARANCE:
            arc = end + HALT_CLEARANCE
    if arc > route.length - HALT_CLEARANCE:
        return route
    return replace(route, halt=(float(arc), float(duration)))


def simulate_logs(
    towns: list[Town],
    town_of_log: np.ndarray,
    rngs: list[np.random.Generator],
    config: SyntheticTownConfig,
) -> SimulatedLogs:
    """Place, route and simulate the vehicles of every log (log ``l`` in town
    ``towns[town_of_log[l]]`` with randomness from ``rngs[l]``) and record them every ``dt``."""
    logs, count = len(town_of_log), config.vehicles_per_log
    routes: list[Route] = []
    driver_list: list[Drivers] = []
    parked_position, parked_heading = [], []
    for log, rng in enumerate(rngs):
        drivers = sample_drivers(rng, count, config)
        log_routes, position, heading = _place_log(towns[town_of_log[log]], rng, drivers, config)
        routes.extend(log_routes)
        driver_list.append(drivers)
        parked_position.append(position)
        parked_heading.append(heading)
    drivers = Drivers(
        **{
            item.name: np.concatenate([getattr(d, item.name) for d in driver_list])
            for item in fields(Drivers)
        }
    )
    initial_speed = np.concatenate([rng.uniform(0.3, 1.0, count) for rng in rngs])
    keeping = [sample_lane_keeping(rng, count, config.sim_steps, config) for rng in rngs]
    corner_cut = np.concatenate([cut for cut, _ in keeping])
    drift = np.concatenate([d for _, d in keeping])
    paths = _resample_paths(routes, drivers, corner_cut, config)
    plan = _make_plan(routes, towns, np.repeat(town_of_log, count), drivers, initial_speed)
    x_rec, y_rec, heading_rec, speed_rec = _run(paths, drivers, plan, drift, logs, config)
    records = config.recorded_steps
    position = np.zeros((logs, count + config.parked_per_log, records, 2))
    heading = np.zeros((logs, count + config.parked_per_log, records))
    position[:, :count, :, 0] = x_rec.reshape(logs, count, records)
    position[:, :count, :, 1] = y_rec.reshape(logs, count, records)
    heading[:, :count] = heading_rec.reshape(logs, count, records)
    position[:, count:] = np.stack(parked_position)[:, :, None, :]
    heading[:, count:] = np.stack(parked_heading)[:, :, None]
    speed = np.zeros_like(heading)
    speed[:, :count] = speed_rec.reshape(logs, count, records)
    parked = np.arange(count + config.parked_per_log) >= count
    off_map = np.full((logs, len(parked)), "", dtype=object)
    off_map[:, :count] = np.array([r.off_map or "" for r in routes], dtype=object).reshape(
        logs, count
    )
    lane_changes = np.zeros((logs, len(parked)), dtype=np.int64)
    lane_changes[:, :count] = np.array([r.lane_changes for r in routes]).reshape(logs, count)
    halted = np.zeros((logs, len(parked)), dtype=bool)
    halted[:, :count] = np.array([r.halt is not None for r in routes]).reshape(logs, count)
    return SimulatedLogs(
        town_of_log=np.asarray(town_of_log),
        position=position,
        heading=heading,
        speed=speed,
        parked=parked,
        off_map=off_map,
        lane_changes=lane_changes,
        halted=halted,
    )


@dataclass(frozen=True)
class _Plan:
    """What lies along each of the ``M`` paths, arc lengths in metres along the path.

    Attributes:
        stops: ``[M, S]`` rear-axle targets of the stop lines and halts, ascending, inf-padded.
        waits: ``[M, S]`` seconds to stand at each of them before going on.
        span_id: ``[M, C]`` global index of each connector on the route (``G``: none).
        span_entry / span_exit: ``[M, C]`` where each connector starts / ends (inf-padded).
        conflict: ``[G + 1, G + 1]`` True where two connectors cross or merge.
        initial_speed: ``[M]`` initial speed as a fraction of the profile speed at the start.
    """

    stops: np.ndarray
    waits: np.ndarray
    span_id: np.ndarray
    span_entry: np.ndarray
    span_exit: np.ndarray
    conflict: np.ndarray
    initial_speed: np.ndarray


def _make_plan(
    routes: list[Route],
    towns: list[Town],
    town_of_vehicle: np.ndarray,
    drivers: Drivers,
    initial_speed: np.ndarray,
) -> _Plan:
    """Stop targets (stop lines and halts, with their waits) and connector spans of
    ``routes``, with a conflict matrix over the connectors of all ``towns``."""
    index: dict[tuple[int, str], int] = {}
    for t, town in enumerate(towns):
        for connector in town.conflicts:
            index[(t, connector)] = len(index)
    conflict = np.zeros((len(index) + 1, len(index) + 1), dtype=bool)
    for t, town in enumerate(towns):
        for connector, others in town.conflicts.items():
            conflict[index[(t, connector)], [index[(t, o)] for o in others]] = True
    count = len(routes)
    stops = np.full(
        (count, 1 + max(len(r.stop_arcs) + (r.halt is not None) for r in routes)), np.inf
    )
    waits = np.zeros_like(stops)
    width = 1 + max(len(r.connectors) for r in routes)
    span_id = np.full((count, width), len(index))
    span_entry = np.full((count, width), np.inf)
    span_exit = np.full((count, width), np.inf)
    to_front = drivers.wheelbase + drivers.front_overhang + STOP_LINE_MARGIN
    for m, route in enumerate(routes):
        targets = [(arc, drivers.stop_wait[m]) for arc in route.stop_arcs - to_front[m]]
        targets = sorted(targets + ([route.halt] if route.halt else []))
        stops[m, : len(targets)] = [arc for arc, _ in targets]
        waits[m, : len(targets)] = [wait for _, wait in targets]
        used = len(route.connectors)
        span_id[m, :used] = [index[(town_of_vehicle[m], c)] for c in route.connectors]
        span_entry[m, :used], span_exit[m, :used] = route.connector_spans.T
    return _Plan(
        stops=stops,
        waits=waits,
        span_id=span_id,
        span_entry=span_entry,
        span_exit=span_exit,
        conflict=conflict,
        initial_speed=initial_speed,
    )


def _must_yield(
    connector: np.ndarray,
    active: np.ndarray,
    committed: np.ndarray,
    order: np.ndarray,
    conflict: np.ndarray,
    logs: int,
) -> np.ndarray:
    """``[M]`` True where a vehicle must wait for a conflicting vehicle of its log that comes
    first (smaller ``order``, ties by index) at the next intersection; committed vehicles (that
    cannot stop before the box any more) never wait."""
    count = len(connector) // logs
    connector, active, order = (a.reshape(logs, count) for a in (connector, active, order))
    clash = conflict[connector[:, :, None], connector[:, None, :]]
    clash &= active[:, :, None] & active[:, None, :]
    index = np.arange(count)
    first = (order[:, None, :] < order[:, :, None]) | (
        (order[:, None, :] == order[:, :, None]) & (index[None, :] < index[:, None])
    )
    return (clash & first).any(axis=2).ravel() & ~committed


def _lane_keeping_steer(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    arc: np.ndarray,
    drift: np.ndarray,
    sampler: _PathSampler,
    wheelbase: np.ndarray,
    config: SyntheticTownConfig,
) -> np.ndarray:
    """Commanded steering angle ``[M]`` (radians) of the rear-axle lane-keeping law.

    The reference is the path at rear-axle arc length ``arc`` shifted to the left by
    ``clip(cut + drift, -max_lane_offset, max_lane_offset)`` (metres). With ``e`` the rear
    axle's cross-track error to it (+ left), ``psi_e`` the heading error to its tangent and
    ``k`` its curvature, the command is ``atan(wheelbase k) + psi_e - atan(gain e / (1 + v))``:
    the kinematic bicycle turns its rear axle at curvature ``tan(steer) / wheelbase``, so on the
    reference (``e = psi_e = 0``) the feed-forward alone holds it there, in steady turns too.
    """
    paths = sampler.paths
    where = sampler.locate(arc)
    path_heading = sampler.at(paths.heading, where)
    curvature = sampler.at(paths.curvature, where)
    lateral = np.cos(path_heading) * (y - sampler.at(paths.y, where)) - np.sin(path_heading) * (
        x - sampler.at(paths.x, where)
    )
    limit = config.max_lane_offset
    offset = np.clip(sampler.at(paths.cut, where) + drift, -limit, limit)
    slope = sampler.at(paths.cut_slope, where)
    reference_curvature = curvature / np.maximum(1.0 - curvature * offset, 0.5)
    heading_error = np.angle(np.exp(1j * (path_heading + np.arctan(slope) - heading)))
    return (
        np.arctan(wheelbase * reference_curvature)
        + heading_error
        - np.arctan(config.stanley_gain * (lateral - offset) / (STANLEY_SOFTENING + speed))
    )


@dataclass
class _Vehicles:
    """The state of the ``M`` simulated vehicles at the start of a sim step.

    Attributes:
        x, y: ``[M]`` rear-axle midpoint, metres.
        heading: ``[M]`` yaw, radians (not wrapped).
        speed: ``[M]`` m/s, >= 0.
        arc: ``[M]`` arc length of the rear axle's foot on its path, metres.
        steer: ``[M]`` steering angle, radians.
        next_stop: ``[M]`` column of the next stop line in :attr:`_Plan.stops`.
        waited: ``[M]`` seconds stood still at that stop line so far.
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    arc: np.ndarray
    steer: np.ndarray
    next_stop: np.ndarray
    waited: np.ndarray


def _run(
    paths: _Paths,
    drivers: Drivers,
    plan: _Plan,
    drift: np.ndarray,
    logs: int,
    config: SyntheticTownConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Simulate all vehicles along ``paths`` as ``plan`` says, each keeping the lateral offset
    ``paths.cut + drift`` (``drift`` ``[M, config.sim_steps]`` metres, + left) from its path;
    returns x, y, yaw, speed ``[M, T]`` at the recording steps."""
    sampler = _PathSampler(paths)
    dt = config.sim_dt
    ratio = int(round(config.dt / dt))
    warmup_steps = int(round(config.warmup / dt))
    steps = config.sim_steps - 1
    end_target = paths.end - drivers.wheelbase - drivers.front_overhang - STOP_LINE_MARGIN
    vehicles = _start_vehicles(sampler, drivers, plan, config)
    out = np.empty((4, len(paths.end), config.recorded_steps))
    for step in range(steps + 1):
        if step >= warmup_steps and (step - warmup_steps) % ratio == 0:
            k = (step - warmup_steps) // ratio
            out[:, :, k] = vehicles.x, vehicles.y, vehicles.heading, vehicles.speed
        if step == steps:
            break
        vehicles.arc = sampler.project(vehicles.x, vehicles.y, vehicles.arc)
        vehicles.steer = _limited_steer(vehicles, drift[:, step], sampler, drivers, config)
        accel, at_stop = _acceleration(vehicles, sampler, drivers, plan, end_target, logs, config)
        new_speed = np.maximum(vehicles.speed + accel * dt, 0.0)
        _count_stop_wait(vehicles, at_stop, new_speed, plan, dt)
        _bicycle_step(vehicles, new_speed, drivers.wheelbase, dt)
    out[2] = np.angle(np.exp(1j * out[2]))
    return out[0], out[1], out[2], out[3]


def _start_vehicles(
    sampler: _PathSampler, drivers: Drivers, plan: _Plan, config: SyntheticTownConfig
) -> _Vehicles:
    """Every vehicle at the start of its path, heading along it at its initial speed with the
    curvature feed-forward steering; stop lines it could not stop for (within
    :data:`SKIP_DECELERATION` of the strongest braking) are skipped."""
    paths = sampler.paths
    total = len(paths.end)
    start = sampler.locate(np.zeros(total))
    speed = sampler.at(paths.speed, start) * plan.initial_speed
    braking = speed**2 / (2.0 * SKIP_DECELERATION * -config.acceleration_limits[0])
    return _Vehicles(
        x=sampler.at(paths.x, start),
        y=sampler.at(paths.y, start),
        heading=sampler.at(paths.heading, start),
        speed=speed,
        arc=np.zeros(total),
        steer=np.arctan(drivers.wheelbase * sampler.at(paths.curvature, start)),
        next_stop=(plan.stops < braking[:, None]).sum(axis=1),
        waited=np.zeros(total),
    )


def _limited_steer(
    vehicles: _Vehicles,
    drift: np.ndarray,
    sampler: _PathSampler,
    drivers: Drivers,
    config: SyntheticTownConfig,
) -> np.ndarray:
    """Steering angle ``[M]`` (radians) after one sim step: the lane-keeping command (with this
    step's ``drift`` ``[M]``, metres) within the steering rate, the steering angle limit and
    the grip limit ``atan(wheelbase a_lat / v^2)``."""
    v, wheelbase = vehicles, drivers.wheelbase
    command = _lane_keeping_steer(
        v.x, v.y, v.heading, v.speed, v.arc, drift, sampler, wheelbase, config
    )
    grip = np.arctan(wheelbase * config.max_lateral_acceleration / np.maximum(v.speed**2, 1e-6))
    limit = np.minimum(config.max_steering_angle, grip)
    max_rate = config.max_steering_rate * config.sim_dt
    return np.clip(v.steer + np.clip(command - v.steer, -max_rate, max_rate), -limit, limit)


def _yield_target(vehicles: _Vehicles, drivers: Drivers, plan: _Plan, logs: int) -> np.ndarray:
    """Rear-axle arc length ``[M]`` (metres; inf where free to go) at which each vehicle must
    stop to give way at its next intersection (see :func:`_must_yield`)."""
    arc, speed = vehicles.arc, vehicles.speed
    rows = np.arange(len(arc))
    to_front = drivers.wheelbase + drivers.front_overhang
    upcoming = (plan.span_exit <= arc[:, None]).sum(axis=1)
    entry = plan.span_entry[rows, upcoming]
    to_box = entry - arc - to_front
    active = to_box < np.maximum(YIELD_HORIZON, YIELD_TIME * speed)
    committed = (to_box < -0.5) | (
        (speed > 0.5) & (to_box < speed**2 / (2.0 * drivers.comfortable_deceleration))
    )
    order = np.where(committed, -1.0, np.maximum(to_box, 0.0) / np.maximum(speed, 1.0))
    waits = _must_yield(plan.span_id[rows, upcoming], active, committed, order, plan.conflict, logs)
    return np.where(waits, entry - to_front - STOP_LINE_MARGIN, np.inf)


def _acceleration(
    vehicles: _Vehicles,
    sampler: _PathSampler,
    drivers: Drivers,
    plan: _Plan,
    end_target: np.ndarray,
    logs: int,
    config: SyntheticTownConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Acceleration ``[M]`` (m/s^2) of the sim step and ``[M]`` whether each vehicle is at its
    next stop line: IDM towards the previewed profile speed behind the leader, braking for the
    stop line, the path's end (``end_target`` ``[M]``, metres) and vehicles with right of way,
    within ``acceleration_limits``; vehicles (nearly) standing at a stop hold still."""
    v = vehicles
    lo, hi = config.acceleration_limits
    preview = sampler.locate(v.arc + SPEED_PREVIEW * v.speed)
    desired = np.maximum(sampler.at(sampler.paths.speed, preview), 0.5)
    free = drivers.max_acceleration * (1.0 - (v.speed / desired) ** 4)
    gap, leader_speed = _leaders(v.x, v.y, v.heading, v.speed, v.arc, sampler, drivers, logs)
    yield_target = _yield_target(v, drivers, plan, logs)
    stop_target = plan.stops[np.arange(len(v.arc)), v.next_stop]
    following = free + _idm_brake(gap, v.speed, v.speed - leader_speed, drivers)
    stopping = np.minimum.reduce(
        [
            _stopping(target - v.arc, v.speed, drivers)
            for target in (stop_target, end_target, yield_target)
        ]
    )
    accel = np.clip(np.minimum(following, stopping), lo, hi)
    at_stop = v.arc >= stop_target - STOP_REACHED
    at_end = v.arc >= end_target - STOP_REACHED
    accel = np.where(
        (at_stop | at_end) & (v.speed < 0.5),
        np.minimum(accel, -drivers.comfortable_deceleration),
        accel,
    )
    return accel, at_stop


def _count_stop_wait(
    vehicles: _Vehicles, at_stop: np.ndarray, new_speed: np.ndarray, plan: _Plan, dt: float
) -> None:
    """Add the sim step (``dt`` seconds) to the wait of the vehicles standing at their stop
    (``at_stop`` and ``new_speed`` ``[M]``); those that waited its :attr:`_Plan.waits` move on
    to their next stop."""
    waiting = at_stop & (new_speed == 0.0)
    vehicles.waited = np.where(waiting, vehicles.waited + dt, 0.0)
    wait = plan.waits[np.arange(len(waiting)), vehicles.next_stop]
    released = waiting & (vehicles.waited >= wait)
    vehicles.next_stop = vehicles.next_stop + released
    vehicles.waited[released] = 0.0


def _bicycle_step(
    vehicles: _Vehicles, new_speed: np.ndarray, wheelbase: np.ndarray, dt: float
) -> None:
    """Move the kinematic bicycle (rear-axle reference) over one sim step of ``dt`` seconds at
    the mean of its speed and ``new_speed`` ``[M]`` (m/s), with the midpoint heading."""
    v = vehicles
    mean_speed = 0.5 * (v.speed + new_speed)
    yaw_rate = mean_speed * np.tan(v.steer) / wheelbase
    mid = v.heading + 0.5 * yaw_rate * dt
    v.x = v.x + mean_speed * np.cos(mid) * dt
    v.y = v.y + mean_speed * np.sin(mid) * dt
    v.heading = v.heading + yaw_rate * dt
    v.speed = new_speed
