"""The scenario model: the one contract every dataset converts to.

A :class:`Scenario` is a lane graph plus agent tracks on a fixed time grid, all in one metric
frame (metres; x east / y north or the dataset's own world frame; headings in radians,
counter-clockwise from +x). Everything downstream (goal paths, labels, features, models, metrics)
reads only this structure, so a new dataset needs nothing but a converter to it.

Construction validates the data and raises :class:`ScenarioError` naming the scenario and the
field that is wrong, so a converter never hands a broken scenario to the sample builder. Where a
converter repairs its input to meet the contract instead (drops a degenerate lane, removes a link
to a lane the map lacks, leaves a width unknown that the map's boundaries do not give, drops a
degenerate boundary or drivable area), it says so in :attr:`Scenario.repairs`, which the
preprocessing summary counts and names.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

VEHICLE = "vehicle"
STOP_SIGN = "stop_sign"
STOP_LINE = "stop_line"

MIN_DISTINCT_POINT_SPACING = 1e-3
"""Two centerline points closer than this (metres) count as one point."""

DEGENERATE_LANE = "degenerate_lane"
"""Repair kind: a lane whose centerline has fewer than 2 distinct points, dropped."""
UNKNOWN_LANE_LINK = "unknown_lane_link"
"""Repair kind: a successor, predecessor or neighbour id naming no lane of the map (or a
dropped one), removed."""
UNKNOWN_LANE_WIDTH = "unknown_lane_width"
"""Repair kind: a lane whose boundaries give no usable width (a boundary of fewer than 2
distinct points, a non-finite or non-positive width); its width is left None."""
DEGENERATE_BOUNDARY = "degenerate_boundary"
"""Repair kind: a lane boundary with a non-finite point or fewer than 2 distinct points; the
lane keeps no boundaries (its area is its centreline offset by half its width)."""
DEGENERATE_DRIVABLE_AREA = "degenerate_drivable_area"
"""Repair kind: a drivable-area polygon with a non-finite point or fewer than 3 distinct
points, dropped."""


class ScenarioError(ValueError):
    """A scenario, lane or track violates the scenario contract."""


@dataclass(frozen=True)
class Lane:
    """One lane of the lane graph.

    Attributes:
        id: unique lane id within the scenario.
        centerline: ``[P, 2]`` centerline polyline in metres, in driving direction, P >= 2.
        successors / predecessors: ids of the lanes this lane leads into / comes from.
        left_neighbours / right_neighbours: ids of adjacent lanes in the same direction
            (lane changes are possible into them).
        speed_limit: metres per second, or None where the map does not say.
        in_intersection: True for a lane inside an intersection (a junction connector; the
            junction's conflict area), False for one outside, None where the map does not say.
        width: the lane's mean width in metres (between its left and right boundaries), or
            None where the map does not say.
        left_boundary / right_boundary: ``[N, 2]`` the lane's boundary polylines in metres,
            in driving direction, N >= 2 distinct points, or None where the map has none
            (both or neither); the lane's area is the polygon between them
            (:mod:`ptnet.data.lane_areas`).
    """

    id: str
    centerline: np.ndarray
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()
    left_neighbours: tuple[str, ...] = ()
    right_neighbours: tuple[str, ...] = ()
    speed_limit: float | None = None
    in_intersection: bool | None = None
    width: float | None = None
    left_boundary: np.ndarray | None = None
    right_boundary: np.ndarray | None = None


def usable_polyline(points, min_points: int = 2) -> np.ndarray | None:
    """``points`` as a float ``[N, 2]`` array (xy of ``[N, 2+]``), or None where they are not
    a polyline of at least ``min_points`` distinct finite points (the input of a converter's
    :data:`DEGENERATE_BOUNDARY` / :data:`DEGENERATE_DRIVABLE_AREA` repairs)."""
    return usable_polylines([points], min_points)[0]


def usable_polylines(lines: Sequence, min_points: int = 2) -> list[np.ndarray | None]:
    """:func:`usable_polyline` of each of ``lines``, their points measured all at once."""
    arrays = [np.asarray(points, dtype=np.float64) for points in lines]
    shaped = [k for k, array in enumerate(arrays) if array.ndim == 2 and array.shape[1] >= 2]
    xy = [arrays[k][:, :2] for k in shaped]
    usable: list[np.ndarray | None] = [None] * len(arrays)
    for k, line, count in zip(shaped, xy, distinct_points(xy), strict=True):
        if count >= min_points:
            usable[k] = line
    return usable


def distinct_points(lines: Sequence[np.ndarray]) -> np.ndarray:
    """``[L]`` the distinct points of each of the polylines ``lines`` ``[N, 2]`` (one plus the
    steps longer than ``MIN_DISTINCT_POINT_SPACING``; 0 for no points or a non-finite one),
    all measured at once."""
    sizes = np.array([len(line) for line in lines], dtype=int)
    counts = np.zeros(len(lines), dtype=int)
    filled = np.flatnonzero(sizes)
    if not len(filled):
        return counts
    points = np.concatenate([lines[k] for k in filled])
    sizes = sizes[filled]
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    finite = np.logical_and.reduceat(np.isfinite(points).all(1), starts)
    distinct = np.linalg.norm(np.diff(points, axis=0), axis=1) > MIN_DISTINCT_POINT_SPACING
    distinct = np.append(distinct, False)
    distinct[starts + sizes - 1] = False  # the step from a polyline's last point to the next
    counts[filled] = np.where(finite, 1 + np.add.reduceat(distinct.astype(int), starts), 0)
    return counts


@dataclass(frozen=True)
class Repair:
    """Elements a converter dropped from one map file so that its scenarios meet the contract.

    Attributes:
        kind: what was dropped, :data:`DEGENERATE_LANE`, :data:`UNKNOWN_LANE_LINK`,
            :data:`UNKNOWN_LANE_WIDTH`, :data:`DEGENERATE_BOUNDARY` or
            :data:`DEGENERATE_DRIVABLE_AREA`.
        count: how many elements.
        detail: names the file, the field and the elements; scenarios sharing a map file carry
            the same detail, and the summary counts each detail once.
    """

    kind: str
    count: int
    detail: str


def repairs_made(*repairs: Repair) -> tuple[Repair, ...]:
    """The ``repairs`` that happened (a count above zero), in their order."""
    return tuple(repair for repair in repairs if repair.count)


def listed(items: list[str], limit: int = 10) -> str:
    """``items`` joined by commas, cut after ``limit`` with how many more there are."""
    more = f", ... ({len(items) - limit} more)" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


@dataclass(frozen=True)
class TrafficControl:
    """A traffic control element (stop sign or stop line) at ``position`` ``[2]`` (metres),
    controlling the lane ``lane_id`` (vehicles on that lane must stop there)."""

    kind: str
    position: np.ndarray
    lane_id: str


@dataclass(frozen=True)
class Track:
    """One agent's states on the scenario's time grid.

    Attributes:
        id: agent id, unique within the scenario.
        type: agent type, e.g. ``"vehicle"``.
        position: ``[T, 2]`` metres.
        heading: ``[T]`` bounding-box heading in radians.
        velocity: ``[T, 2]`` metres per second.
        valid: ``[T]`` bool, True where the agent was observed. Invalid steps still hold finite
            placeholder values (converters write zeros there).
        predict: False for context-only agents the dataset does not ask to predict (AV2's
            unscored tracks, nuScenes instances outside the challenge split); such tracks never
            become samples.
        focal: True for the one track per scenario a single-agent benchmark scores (AV2's
            FOCAL_TRACK); False where the dataset names none.
    """

    id: str
    type: str
    position: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray
    predict: bool = True
    focal: bool = False


@dataclass(frozen=True)
class Scenario:
    """A lane graph and tracks on a fixed time grid.

    Attributes:
        id: scenario id (unique in the dataset).
        log_id: the recording this scenario comes from; the unit of data splits and of the
            training-fraction experiments.
        dt: time step of the grid, seconds.
        current_index: index of the "now" step; steps before it are history, after it future.
        lanes: lane id -> lane.
        tracks: all agents.
        traffic_controls: stop signs and stop lines.
        drivable_areas: polygons ``[N, 2]`` (metres, N >= 3) of the drivable surface the map
            draws besides its lanes (AV2's drivable areas); empty where the map has none.
        repairs: what the converter dropped from the source map to meet the contract.
    """

    id: str
    log_id: str
    dt: float
    current_index: int
    lanes: dict[str, Lane]
    tracks: list[Track]
    traffic_controls: list[TrafficControl] = field(default_factory=list)
    repairs: tuple[Repair, ...] = ()
    drivable_areas: tuple[np.ndarray, ...] = ()

    def __post_init__(self) -> None:
        validate_scenario(self)

    @property
    def num_steps(self) -> int:
        return len(self.tracks[0].valid) if self.tracks else 0


def _fail(scenario_id: str, where: str, problem: str) -> None:
    raise ScenarioError(f"scenario {scenario_id!r}: {where}: {problem}")


def _check_finite(scenario_id: str, where: str, values: np.ndarray) -> None:
    if not np.all(np.isfinite(values)):
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
        _fail(scenario_id, where, f"{bad} non-finite value(s) (NaN or infinity)")


def _check_shape(scenario_id: str, where: str, values: np.ndarray, shape: tuple) -> None:
    if values.ndim != len(shape) or any(
        s is not None and s != v for s, v in zip(shape, values.shape, strict=True)
    ):
        expected = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        _fail(scenario_id, where, f"expected shape {expected}, got {list(values.shape)}")


def _check_boundaries(scenario_id: str, where: str, lane: Lane, check_numbers: bool) -> None:
    """Fail unless ``lane`` has both boundaries (finite ``[N, 2]``, >= 2 distinct points) or
    neither; the finite and distinct tests only with ``check_numbers``."""
    boundaries = (lane.left_boundary, lane.right_boundary)
    if (boundaries[0] is None) != (boundaries[1] is None):
        _fail(scenario_id, where, "has one boundary; give both or neither")
    for name, boundary in zip(("left_boundary", "right_boundary"), boundaries, strict=True):
        if boundary is None:
            continue
        values = np.asarray(boundary)
        _check_shape(scenario_id, f"{where}.{name}", values, (None, 2))
        if check_numbers:
            _check_finite(scenario_id, f"{where}.{name}", values)
            if usable_polyline(values) is None:
                _fail(scenario_id, f"{where}.{name}", "degenerate: fewer than 2 distinct points")


def _numbers_sound(scenario: Scenario) -> bool:
    """True when every centreline and boundary is a finite ``[N, 2]`` polyline of at least 2
    distinct points, every drivable area one of at least 3 and every track field finite,
    tested for the whole scenario at once; False leaves these tests to the item-by-item
    checks, which name the first failure."""
    lanes = scenario.lanes.values()
    lines = [np.asarray(lane.centerline) for lane in lanes] + [
        np.asarray(boundary)
        for lane in lanes
        for boundary in (lane.left_boundary, lane.right_boundary)
        if boundary is not None
    ]
    areas = [np.asarray(area) for area in scenario.drivable_areas]
    if any(line.ndim != 2 or line.shape[1:] != (2,) for line in lines + areas):
        return False
    if np.any(distinct_points(lines) < 2) or np.any(distinct_points(areas) < 3):
        return False
    fields = [
        np.asarray(getattr(track, name), dtype=float).ravel()
        for track in scenario.tracks
        for name in ("position", "heading", "velocity")
    ]
    return not fields or bool(np.all(np.isfinite(np.concatenate(fields))))


def validate_scenario(scenario: Scenario) -> None:
    """Raise :class:`ScenarioError` naming the field if ``scenario`` breaks the contract."""
    sid = scenario.id
    if not (np.isfinite(scenario.dt) and scenario.dt > 0):
        _fail(sid, "dt", f"must be a positive number of seconds, got {scenario.dt}")
    check_numbers = not _numbers_sound(scenario)
    _validate_lanes(scenario, check_numbers)
    for i, polygon in enumerate(scenario.drivable_areas):
        where = f"drivable_areas[{i}]"
        _check_shape(sid, where, np.asarray(polygon), (None, 2))
        if check_numbers and usable_polyline(polygon, min_points=3) is None:
            _fail(sid, where, "non-finite, or fewer than 3 distinct points")
    lane_ids = set(scenario.lanes)
    for i, control in enumerate(scenario.traffic_controls):
        where = f"traffic_controls[{i}]"
        position = np.asarray(control.position)
        _check_shape(sid, f"{where}.position", position, (2,))
        _check_finite(sid, f"{where}.position", position)
        if control.lane_id not in lane_ids:
            _fail(sid, f"{where}.lane_id", f"unknown lane id {control.lane_id!r}")
    _validate_tracks(scenario, check_numbers)


def _validate_lanes(scenario: Scenario, check_numbers: bool) -> None:
    """The lane checks of :func:`validate_scenario`; the finite and distinct-point tests only
    with ``check_numbers``."""
    sid, lane_ids = scenario.id, set(scenario.lanes)
    for key, lane in scenario.lanes.items():
        where = f"lane {lane.id!r}"
        if key != lane.id:
            _fail(sid, where, f"stored under key {key!r}")
        centerline = np.asarray(lane.centerline)
        _check_shape(sid, f"{where}.centerline", centerline, (None, 2))
        if check_numbers:
            _check_finite(sid, f"{where}.centerline", centerline)
            steps = np.linalg.norm(np.diff(centerline, axis=0), axis=1)
            if np.count_nonzero(steps > MIN_DISTINCT_POINT_SPACING) < 1:
                _fail(sid, f"{where}.centerline", "degenerate: fewer than 2 distinct points")
        for name in ("successors", "predecessors", "left_neighbours", "right_neighbours"):
            unknown = [other for other in getattr(lane, name) if other not in lane_ids]
            if unknown:
                _fail(sid, f"{where}.{name}", f"unknown lane id(s) {unknown}")
        if lane.speed_limit is not None and not (
            np.isfinite(lane.speed_limit) and lane.speed_limit > 0
        ):
            _fail(sid, f"{where}.speed_limit", f"must be positive m/s, got {lane.speed_limit}")
        if lane.width is not None and not (np.isfinite(lane.width) and lane.width > 0):
            _fail(sid, f"{where}.width", f"must be a positive number of metres, got {lane.width}")
        _check_boundaries(sid, where, lane, check_numbers)
        if lane.in_intersection not in (None, True, False):
            _fail(
                sid,
                f"{where}.in_intersection",
                f"must be True, False or None, got {lane.in_intersection!r}",
            )


def _validate_tracks(scenario: Scenario, check_numbers: bool) -> None:
    """The track checks of :func:`validate_scenario`; the finite tests only with
    ``check_numbers``."""
    if not scenario.tracks:
        return
    sid = scenario.id
    num_steps = len(scenario.tracks[0].valid)
    if not 0 <= scenario.current_index < num_steps:
        _fail(sid, "current_index", f"{scenario.current_index} outside [0, {num_steps})")
    seen: set[str] = set()
    for track in scenario.tracks:
        where = f"track {track.id!r}"
        if track.id in seen:
            _fail(sid, where, "duplicate track id")
        seen.add(track.id)
        _check_shape(sid, f"{where}.valid", np.asarray(track.valid), (num_steps,))
        for name, shape in (
            ("position", (num_steps, 2)),
            ("heading", (num_steps,)),
            ("velocity", (num_steps, 2)),
        ):
            values = np.asarray(getattr(track, name))
            _check_shape(sid, f"{where}.{name}", values, shape)
            if check_numbers:
                _check_finite(sid, f"{where}.{name}", values)
