"""Driving statistics of recorded tracks: lane offsets, accelerations, jerk, lane changes.

The same measurements are taken on any dataset converted to :class:`~ptnet.data.scenario.Scenario`
tracks (see :mod:`ptnet.tools.calibration.calibrate`, which compares the synthetic town with real
recordings):

* **smoothing**: every contiguous valid run of a track is smoothed with one Savitzky-Golay
  least-squares fit (cubic, :data:`SMOOTHING_WINDOW` steps, centred; fitted to the ends of the
  run): velocity and acceleration vectors from the positions, then longitudinal acceleration and
  jerk as the first and second derivative of the speed profile with the same window;
* **lane matching**: each moving step is matched to the nearest lane centreline point within
  :data:`MATCH_DISTANCE` whose direction agrees with the direction of motion within
  :data:`MATCH_HEADING`; the lateral offset is signed, + to the left of the lane; the lane's
  curvature (signed, + left) is its heading change over :data:`LANE_CURVATURE_BASE` metres;
* per-step statistics use only steps faster than :data:`MIN_SPEED`.

All lengths are metres, times seconds, angles radians, curvature 1/m.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import savgol_filter
from scipy.spatial import cKDTree

from ptnet.data.geometry import arc_length, resample_polyline, wrap_angle
from ptnet.data.scenario import Lane

SMOOTHING_WINDOW = 11
"""Steps of the Savitzky-Golay fit (1.1 s at 10 Hz)."""

SMOOTHING_ORDER = 3
"""Polynomial order of the fit (a constant jerk is reproduced exactly)."""

MIN_SPEED = 1.0
"""Steps slower than this (m/s) are left out of the per-step statistics."""

TURN_CURVATURE = 0.02
"""Curvature (1/m) above which a lane (or a trajectory) counts as a turn."""

TURN_MIN_SPEED = 2.0
"""Lateral acceleration in turns is measured above this speed (m/s), where the trajectory's
curvature is not dominated by position noise."""

MATCH_DISTANCE = 2.0
"""A step is matched to a lane within this distance (metres) of its centreline."""

MATCH_HEADING = 0.6
"""... whose direction agrees with the direction of motion within this angle (radians)."""

MATCH_CANDIDATES = 48
"""Nearest centreline points examined per step for a direction match."""

LANE_SPACING = 0.25
"""Centrelines are resampled every this many metres for matching."""

LANE_CURVATURE_BASE = 4.0
"""Lane curvature is the heading change over this arc length (metres), centred."""

MIN_LANE_RUN = 10
"""A lane change counts only between matched lanes held for at least this many steps."""

MIN_VEHICLE_SAMPLES = 20
"""Vehicles with fewer matched straight-lane steps give no per-vehicle offset."""

SPEED_BINS = (0.0, 0.02, 0.05, 0.1, np.inf)
"""Edges of the |lane curvature| bins (1/m) of the speed-against-curvature statistic."""


@dataclass(frozen=True)
class Distribution:
    """Mean, standard deviation, 10th / 90th percentiles and number of values."""

    mean: float
    std: float
    p10: float
    p90: float
    count: int


def distribution(values: np.ndarray) -> Distribution:
    """:class:`Distribution` of ``values`` ``[N]`` (NaN statistics when empty)."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if len(values) == 0:
        return Distribution(np.nan, np.nan, np.nan, np.nan, 0)
    p10, p90 = np.percentile(values, [10, 90])
    return Distribution(
        float(values.mean()), float(values.std()), float(p10), float(p90), len(values)
    )


@dataclass(frozen=True)
class Motion:
    """Smoothed kinematics of one track run of ``T`` steps, each an array ``[T]``.

    Attributes:
        speed: m/s. accel: longitudinal acceleration, m/s^2. jerk: m/s^3.
        lateral_accel: signed (+ left), m/s^2. curvature: of the trajectory, signed, 1/m
            (0 where slower than :data:`MIN_SPEED`). heading: direction of motion, radians.
    """

    speed: np.ndarray
    accel: np.ndarray
    jerk: np.ndarray
    lateral_accel: np.ndarray
    curvature: np.ndarray
    heading: np.ndarray


def smooth_motion(position: np.ndarray, dt: float, window: int = SMOOTHING_WINDOW) -> Motion:
    """:class:`Motion` of positions ``[T, 2]`` (metres, every ``dt`` seconds, T >= window)."""
    if len(position) < window:
        raise ValueError(f"a run of {len(position)} steps is shorter than the window {window}")

    def fit(values: np.ndarray, deriv: int) -> np.ndarray:
        return savgol_filter(values, window, SMOOTHING_ORDER, deriv=deriv, delta=dt, axis=0)

    velocity, acceleration = fit(position, 1), fit(position, 2)
    speed = np.linalg.norm(velocity, axis=1)
    cross = velocity[:, 0] * acceleration[:, 1] - velocity[:, 1] * acceleration[:, 0]
    moving = speed > MIN_SPEED
    safe = np.where(moving, speed, 1.0)
    return Motion(
        speed=speed,
        accel=fit(speed, 1),
        jerk=fit(speed, 2),
        lateral_accel=np.where(moving, cross / safe, 0.0),
        curvature=np.where(moving, cross / safe**3, 0.0),
        heading=np.arctan2(velocity[:, 1], velocity[:, 0]),
    )


class LaneMatcher:
    """Nearest direction-agreeing lane of points, for the lanes of one map.

    Args:
        lanes: lane id -> :class:`Lane` (centrelines in metres).
    """

    def __init__(self, lanes: dict[str, Lane]) -> None:
        self.lane_ids = list(lanes)
        points, headings, curvatures, owners = [], [], [], []
        half = max(1, int(round(LANE_CURVATURE_BASE / 2 / LANE_SPACING)))
        for k, lane in enumerate(lanes.values()):
            length = arc_length(np.asarray(lane.centerline, dtype=np.float64))[-1]
            stations = np.linspace(0.0, length, max(2, int(np.ceil(length / LANE_SPACING)) + 1))
            line = resample_polyline(np.asarray(lane.centerline, dtype=np.float64), stations)
            step = np.diff(line, axis=0)
            heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
            heading = np.concatenate([heading, heading[-1:]])
            ahead = np.minimum(np.arange(len(line)) + half, len(line) - 1)
            behind = np.maximum(np.arange(len(line)) - half, 0)
            base = np.maximum(stations[ahead] - stations[behind], 1e-6)
            points.append(line)
            headings.append(heading)
            curvatures.append((heading[ahead] - heading[behind]) / base)
            owners.append(np.full(len(line), k))
        self.points = np.concatenate(points)
        self.heading = wrap_angle(np.concatenate(headings))
        self.curvature = np.concatenate(curvatures)
        self.owner = np.concatenate(owners)
        self.tree = cKDTree(self.points)
        index = {lane_id: k for k, lane_id in enumerate(self.lane_ids)}
        self.neighbours = {
            index[lane_id]: {index[o] for o in lane.left_neighbours + lane.right_neighbours}
            for lane_id, lane in lanes.items()
        }

    def match(
        self, position: np.ndarray, heading: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lane index (-1: none), signed offset (+ left, metres) and lane curvature (1/m) of
        points ``[T, 2]`` moving in direction ``heading`` ``[T]``; each ``[T]``."""
        count = min(MATCH_CANDIDATES, len(self.points))
        distance, index = self.tree.query(position, k=count, distance_upper_bound=MATCH_DISTANCE)
        distance, index = distance.reshape(len(position), -1), index.reshape(len(position), -1)
        found = np.isfinite(distance)
        safe = np.where(found, index, 0)
        agrees = found & (np.abs(wrap_angle(self.heading[safe] - heading[:, None])) < MATCH_HEADING)
        first = np.argmax(agrees, axis=1)
        matched = agrees[np.arange(len(position)), first]
        best = safe[np.arange(len(position)), first]
        along = self.heading[best]
        relative = position - self.points[best]
        offset = np.cos(along) * relative[:, 1] - np.sin(along) * relative[:, 0]
        lane = np.where(matched, self.owner[best], -1)
        return lane, np.where(matched, offset, 0.0), np.where(matched, self.curvature[best], 0.0)


def count_lane_changes(lane: np.ndarray, neighbours: dict[int, set[int]]) -> int:
    """Changes between neighbouring lanes in a sequence of matched lane indices ``[T]`` (-1:
    unmatched, skipped); lanes held for fewer than :data:`MIN_LANE_RUN` steps are ignored, so
    tracker jitter across a lane boundary does not count."""
    lane = lane[lane >= 0]
    if len(lane) == 0:
        return 0
    starts = np.flatnonzero(np.concatenate([[True], lane[1:] != lane[:-1]]))
    lengths = np.diff(np.concatenate([starts, [len(lane)]]))
    held = lane[starts][lengths >= MIN_LANE_RUN]
    held = held[np.concatenate([[True], held[1:] != held[:-1]])] if len(held) else held
    return sum(
        int(b in neighbours.get(int(a), ())) for a, b in zip(held[:-1], held[1:], strict=True)
    )


@dataclass(frozen=True)
class DriveSamples:
    """Per-step measurements of one track run, each ``[T]`` unless said.

    Attributes:
        motion: the smoothed kinematics.
        lane: matched lane index, -1 where unmatched or slower than :data:`MIN_SPEED`.
        offset: signed lateral offset from the matched centreline (+ left), metres.
        lane_curvature: signed curvature of the matched lane, 1/m.
        distance: metres driven (scalar). lane_changes: count (scalar).
    """

    motion: Motion
    lane: np.ndarray
    offset: np.ndarray
    lane_curvature: np.ndarray
    distance: float
    lane_changes: int


def measure_drive(position: np.ndarray, dt: float, matcher: LaneMatcher) -> DriveSamples:
    """Measure one contiguous run of positions ``[T, 2]`` (metres every ``dt`` s) on a map."""
    motion = smooth_motion(position, dt)
    lane, offset, curvature = matcher.match(position, motion.heading)
    lane = np.where(motion.speed > MIN_SPEED, lane, -1)
    return DriveSamples(
        motion=motion,
        lane=lane,
        offset=offset,
        lane_curvature=curvature,
        distance=float(motion.speed.sum() * dt),
        lane_changes=count_lane_changes(lane, matcher.neighbours),
    )


def _lane_run_deviations(drive: DriveSamples) -> tuple[float, float] | None:
    """Mean offset and pooled within-run standard deviation (metres) of one drive over its
    runs of at least :data:`MIN_VEHICLE_SAMPLES` steps on one straight lane (None: no such
    run), so that the jump of a lane change is no drift."""
    keep = (drive.lane >= 0) & (np.abs(drive.lane_curvature) < TURN_CURVATURE)
    label = np.where(keep, drive.lane, -1)
    starts = np.flatnonzero(np.concatenate([[True], label[1:] != label[:-1]]))
    stops = np.concatenate([starts[1:], [len(label)]])
    runs = [
        drive.offset[a:b]
        for a, b in zip(starts, stops, strict=True)
        if label[a] >= 0 and b - a >= MIN_VEHICLE_SAMPLES
    ]
    if not runs:
        return None
    joined = np.concatenate(runs)
    residual = np.concatenate([run - run.mean() for run in runs])
    return float(joined.mean()), float(np.sqrt(np.mean(residual**2)))


def driving_statistics(drives: list[DriveSamples]) -> dict[str, Distribution]:
    """Every statistic of :mod:`ptnet.tools.calibration.calibrate` over ``drives``, by name.

    Offsets are split by lane class (``straight``: |k| < :data:`TURN_CURVATURE`, ``left``,
    ``right``); ``vehicle mean offset`` summarises one mean per drive on straight lanes
    (driver to driver) and ``vehicle offset std`` one within-drive standard deviation each
    (within runs on one lane, see :func:`_lane_run_deviations`);
    ``lane changes per km`` has the rate as mean and the number of changes as count.
    """
    if not drives:
        raise ValueError("no drives to measure")

    def joined(name: str) -> np.ndarray:
        return np.concatenate([getattr(d.motion, name) for d in drives])

    speed = joined("speed")
    moving = speed > MIN_SPEED
    lane = np.concatenate([d.lane for d in drives])
    offset = np.concatenate([d.offset for d in drives])
    lane_curvature = np.concatenate([d.lane_curvature for d in drives])
    matched = lane >= 0
    classes = {
        "straight": np.abs(lane_curvature) < TURN_CURVATURE,
        "left": lane_curvature >= TURN_CURVATURE,
        "right": lane_curvature <= -TURN_CURVATURE,
    }
    stats: dict[str, Distribution] = {}
    for name, where in classes.items():
        stats[f"offset {name} (+left)"] = distribution(offset[matched & where])
    for name, where in classes.items():
        stats[f"|offset| {name}"] = distribution(np.abs(offset[matched & where]))
    means, stds = [], []
    for d in drives:
        deviations = _lane_run_deviations(d)
        if deviations is not None:
            means.append(deviations[0])
            stds.append(deviations[1])
    stats["vehicle mean offset"] = distribution(np.array(means))
    stats["vehicle offset std"] = distribution(np.array(stds))
    turning = (speed > TURN_MIN_SPEED) & (np.abs(joined("curvature")) > TURN_CURVATURE)
    stats["|lateral accel| in turns"] = distribution(np.abs(joined("lateral_accel")[turning]))
    stats["longitudinal accel"] = distribution(joined("accel")[moving])
    stats["jerk"] = distribution(joined("jerk")[moving])
    for low, high in zip(SPEED_BINS[:-1], SPEED_BINS[1:], strict=True):
        where = matched & (np.abs(lane_curvature) >= low) & (np.abs(lane_curvature) < high)
        stats[f"speed, |k| in [{low:g}, {high:g})"] = distribution(speed[where])
    changes = sum(d.lane_changes for d in drives)
    kilometres = sum(d.distance for d in drives) / 1000.0
    stats["lane changes per km"] = Distribution(
        changes / max(kilometres, 1e-9), np.nan, np.nan, np.nan, changes
    )
    stats["km driven"] = Distribution(kilometres, np.nan, np.nan, np.nan, len(drives))
    return stats


def as_dict(stats: dict[str, Distribution]) -> dict[str, dict[str, float]]:
    """``stats`` as plain dicts (for JSON)."""
    return {name: asdict(summary) for name, summary in stats.items()}
