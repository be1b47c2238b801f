"""Argoverse 2 converters: the motion-forecasting and the sensor dataset as scenario sources.

Both sources follow the scenario-source protocol of the preprocessing pipeline: ``records()``
names independently loadable units, ``load(record)`` runs in a spawned worker process and yields
:class:`~ptnet.data.scenario.Scenario` objects, or ``(name, reason)`` pairs for what it cannot
read (the reason names the file and the field), ``splits()`` gives the log ids of the dataset's
own train/val/test folders and ``cache_key()`` changes whenever the yielded scenarios would.

Shared map conversion (both datasets ship AV2 vector maps, ``log_map_archive_*.json``):

* Lanes are the lane segments whose ``lane_type`` is in ``lane_types`` (default vehicle and bus
  lanes; bike lanes would offer cars goal paths along the kerb). The centerline is the xy part of
  ``ArgoverseStaticMap.get_lane_segment_centerline`` (the midpoint ladder of the left and right
  boundaries, 10 points), so both datasets get the same centerlines. Segments whose centerline
  has fewer than 2 distinct points (or a non-finite one, or none) are dropped.
* The lane width (:attr:`~ptnet.data.scenario.Lane.width`) is :func:`boundary_width`: the mean
  distance between the left and right boundaries, measured perpendicular to the opposite
  boundary from :data:`WIDTH_SAMPLES` points spread evenly along each boundary (both ways,
  averaged). A segment whose boundaries give none (a boundary of fewer than 2 distinct points,
  as at a cul-de-sac, or a non-finite one) keeps ``width`` None, reported as a repair.
* Successors and predecessors come from the map. AV2 local maps reference lanes outside the
  archive; such ids (and ids of dropped segments) are removed, since the lane contract allows
  known ids only. Dropped segments and removed ids are reported as repairs
  (:class:`~ptnet.data.scenario.Repair`) naming the archive and the segments, which the
  preprocessing summary counts and names (links to segments of other lane types are left out
  silently: they are known, only not wanted).
* AV2 neighbours may run in the opposite direction (across the centre line); the contract's
  neighbours are same-direction lanes, so a neighbour is kept only where its start-to-end chord
  points the same way (positive dot product) as the lane's.
* AV2 maps carry no speed limits (``speed_limit`` is None) and no stop signs or stop lines
  (``traffic_controls`` is empty).

``av2`` is an optional dependency, imported lazily through :func:`import_av2`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

import numpy as np

from ptnet.data.geometry import arc_length, project_onto_polylines, resample_polyline
from ptnet.data.scenario import (
    DEGENERATE_LANE,
    MIN_DISTINCT_POINT_SPACING,
    UNKNOWN_LANE_LINK,
    UNKNOWN_LANE_WIDTH,
    VEHICLE,
    Lane,
    Repair,
    Scenario,
    ScenarioError,
    Track,
    listed,
)
from ptnet.data.sources.base import CONVERTER_VERSION, RecordError, install_hint

SPLIT_NAMES = ("train", "val", "test")
DEFAULT_SPLITS = {"train": "train", "val": "val", "test": "test"}
DEFAULT_LANE_TYPES = ("VEHICLE", "BUS")
SENSOR_EGO_ID = "ego"
"""Track id of the recording vehicle of a sensor log (:meth:`Av2SensorSource.ego_track`)."""
AV2_DT = 0.1
"""Seconds between steps of both AV2 datasets (10 Hz)."""

MOTION_CURRENT_INDEX = 49
"""AV2 motion: 50 observed steps, the last observed one is "now"."""

SENSOR_COLUMNS = (
    "timestamp_ns",
    "track_uuid",
    "category",
    "qw",
    "qx",
    "qy",
    "qz",
    "tx_m",
    "ty_m",
    "tz_m",
)
"""Columns of ``annotations.feather`` the sensor converter reads (box sizes are not needed)."""

MOTION_MODULES = (
    "datasets.motion_forecasting.scenario_serialization",
    "datasets.motion_forecasting.data_schema",
    "map.map_api",
)
SENSOR_MODULES = ("utils.io", "geometry.geometry", "map.map_api")
"""The av2 modules each converter uses, imported by its constructor to fail early."""

T = TypeVar("T")

WIDTH_SAMPLES = 10
"""Points per boundary at which :func:`boundary_width` measures the lane width."""


def import_av2(module: str) -> ModuleType:
    """Import ``av2.<module>``, raising an ImportError with the install hint if it fails.

    Every use of ``av2`` in ptnet goes through here, so ptnet imports without it.
    """
    try:
        return importlib.import_module(f"av2.{module}")
    except ImportError as error:
        raise ImportError(
            f"the Argoverse 2 sources need the av2 package (importing av2.{module} failed: "
            f"{error}); {install_hint('av2')}"
        ) from error


def _read(path: Path, reader: Callable[[Path], T]) -> T:
    """``reader(path)``, turning a missing or unreadable file into a :class:`RecordError`."""
    if not path.is_file():
        raise RecordError(f"{path}: file is missing")
    try:
        return reader(path)
    except Exception as error:  # any parser failure of one file must not stop the pipeline
        raise RecordError(f"{path}: unreadable ({type(error).__name__}: {error})") from error


def _check_root(root: str | Path) -> Path:
    resolved = Path(root).expanduser().resolve()
    if not resolved.is_dir():
        raise FileNotFoundError(f"root: {resolved} is not an existing folder")
    return resolved


def _check_splits(root: Path, splits: Mapping[str, str]) -> dict[str, str]:
    """``splits`` as a plain dict, every split folder checked to exist under ``root``."""
    checked = {str(k): str(v) for k, v in dict(splits).items()}
    if set(checked) != set(SPLIT_NAMES):
        raise ValueError(
            f"splits must name a folder for each of {list(SPLIT_NAMES)} (two may "
            f"name the same folder), got keys {sorted(checked)}"
        )
    for split, folder in checked.items():
        if not (root / folder).is_dir():
            existing = sorted(p.name for p in root.iterdir() if p.is_dir())
            raise FileNotFoundError(
                f"splits.{split}: folder {folder!r} does not exist under root "
                f"{root}; folders there: {existing}"
            )
    return checked


def _check_lane_types(lane_types: Sequence[str]) -> tuple[str, ...]:
    known = [t.value for t in import_av2("map.lane_segment").LaneType]
    checked = tuple(str(t) for t in lane_types)
    unknown = [t for t in checked if t not in known]
    if not checked or unknown:
        raise ValueError(f"lane_types must be a non-empty subset of {known}, got {list(checked)}")
    return checked


def _sub_folders(root: Path, folders: Sequence[str]) -> list[str]:
    """Sorted ``"<folder>/<name>"`` of every sub-folder of the distinct ``folders``."""
    return sorted(
        f"{folder}/{entry.name}"
        for folder in sorted(set(folders))
        for entry in (root / folder).iterdir()
        if entry.is_dir()
    )


def _split_log_ids(root: Path, splits: dict[str, str]) -> dict[str, list[str]]:
    """Log ids per split: the record folder names of each split folder."""
    return {
        split: sorted(e.name for e in (root / folder).iterdir() if e.is_dir())
        for split, folder in splits.items()
    }


def boundary_width(left: np.ndarray, right: np.ndarray) -> float | None:
    """Mean width (metres) of a lane between its ``left`` and ``right`` boundaries ``[N, 2+]``
    (xy first): the distance of :data:`WIDTH_SAMPLES` points spread evenly along each boundary
    (ends excluded) from the other boundary polyline (its end segments extended as rays), the
    two directions averaged. None for a boundary of fewer than 2 distinct points or with a
    non-finite point, and for a width that is not positive."""
    sides = [np.asarray(line, float) for line in (left, right)]
    if any(side.ndim != 2 or len(side) < 2 or side.shape[1] < 2 for side in sides):
        return None
    sides = [side[:, :2] for side in sides]
    if any(not np.all(np.isfinite(side)) for side in sides):
        return None
    if any(arc_length(side)[-1] <= MIN_DISTINCT_POINT_SPACING for side in sides):
        return None
    distances = []
    for side, other in (sides, sides[::-1]):
        total = arc_length(side)[-1]
        stations = total * (np.arange(WIDTH_SAMPLES) + 0.5) / WIDTH_SAMPLES
        _, cross, _ = project_onto_polylines(resample_polyline(side, stations), other)
        distances.append(np.abs(cross).mean())
    width = float(np.mean(distances))
    return width if np.isfinite(width) and width > 0 else None


def lanes_from_map(
    static_map: Any, lane_types: tuple[str, ...], map_file: str | Path = "map"
) -> tuple[dict[str, Lane], tuple[Repair, ...]]:
    """The lane graph of an ``av2.map.map_api.ArgoverseStaticMap`` (rules in the module doc).

    Args:
        static_map: the map.
        lane_types: AV2 lane types that become lanes.
        map_file: the archive the map was read from, named in the repairs.

    Returns:
        lane id (the segment id as a string) -> :class:`Lane`, centerlines ``[10, 2]`` metres in
        the map's city frame; and the repairs: dropped degenerate segments, removed links to ids
        that are no segment of the archive or a dropped one, segments without a width (at most
        one repair of each kind).
    """
    all_segments = static_map.vector_lane_segments
    segments = {sid: seg for sid, seg in all_segments.items() if seg.lane_type.value in lane_types}
    centerlines: dict[int, np.ndarray] = {}
    degenerate: set[int] = set()
    for sid in segments:
        try:
            centerline = np.asarray(static_map.get_lane_segment_centerline(sid), float)[:, :2]
        except (ValueError, IndexError):  # av2 fails on a boundary without points
            centerline = np.zeros((0, 2))
        steps = np.linalg.norm(np.diff(centerline, axis=0), axis=1)
        if np.all(np.isfinite(centerline)) and np.any(steps > MIN_DISTINCT_POINT_SPACING):
            centerlines[sid] = centerline
        else:
            degenerate.add(sid)
    chords = {sid: c[-1] - c[0] for sid, c in centerlines.items()}
    widths = {
        sid: boundary_width(
            segments[sid].left_lane_boundary.xyz, segments[sid].right_lane_boundary.xyz
        )
        for sid in centerlines
    }
    unknown: list[str] = []

    def known(sid: int, name: str, others: list[int | None]) -> list[int]:
        """``others`` that are kept lanes; ids of no segment or of dropped ones are noted."""
        for other in others:
            if other is not None and (other not in all_segments or other in degenerate):
                unknown.append(f"{sid}.{name} -> {other}")
        return [other for other in others if other in centerlines]

    def same_direction(sid: int, name: str, other: int | None) -> tuple[str, ...]:
        if known(sid, name, [other]) and float(chords[sid] @ chords[other]) > 0:
            return (str(other),)
        return ()

    lanes = {
        str(sid): Lane(
            id=str(sid),
            centerline=centerline,
            successors=tuple(str(s) for s in known(sid, "successors", segments[sid].successors)),
            predecessors=tuple(
                str(p) for p in known(sid, "predecessors", segments[sid].predecessors)
            ),
            left_neighbours=same_direction(sid, "left_neighbor_id", segments[sid].left_neighbor_id),
            right_neighbours=same_direction(
                sid, "right_neighbor_id", segments[sid].right_neighbor_id
            ),
            in_intersection=bool(segments[sid].is_intersection),
            width=widths[sid],
        )
        for sid, centerline in centerlines.items()
    }
    repairs = []
    no_width = sorted(str(sid) for sid, width in widths.items() if width is None)
    if degenerate:
        repairs.append(
            Repair(
                DEGENERATE_LANE,
                len(degenerate),
                f"{map_file}: lane_segments [{listed([str(d) for d in sorted(degenerate)])}]: "
                "fields left_lane_boundary/right_lane_boundary give a centerline of fewer than "
                "2 distinct points; segments dropped",
            )
        )
    if unknown:
        repairs.append(
            Repair(
                UNKNOWN_LANE_LINK,
                len(unknown),
                f"{map_file}: lane_segments: {len(unknown)} link(s) to no lane segment of the "
                f"archive (or a dropped one), removed: {listed(unknown)}",
            )
        )
    if no_width:
        repairs.append(
            Repair(
                UNKNOWN_LANE_WIDTH,
                len(no_width),
                f"{map_file}: lane_segments [{listed(no_width)}]: fields "
                "left_lane_boundary/right_lane_boundary give no lane width (a boundary of fewer "
                "than 2 distinct points, or a non-finite one); width left unknown",
            )
        )
    return lanes, tuple(repairs)


class Av2MotionSource:
    """The Argoverse 2 motion-forecasting dataset (``data=av2``).

    Layout: ``<root>/<split folder>/<scenario_id>/scenario_<scenario_id>.parquet`` and
    ``log_map_archive_<scenario_id>.json``; one record is one scenario folder,
    ``"<split folder>/<scenario_id>"``. Each scenario has 110 steps at 10 Hz (dt 0.1 s), the
    first 50 observed, so ``current_index`` is 49. Tracks lie on that grid with ``valid`` where
    the parquet has a state (positions, box headings and the dataset's velocities as given, in
    the city frame); types are the lowercase ``ObjectType`` values (``"vehicle"``, ``"bus"``,
    ``"pedestrian"``, ...), and ``predict`` is True only for FOCAL_TRACK and SCORED_TRACK tracks
    (the AV and unscored tracks and fragments are context). AV2 motion has no log id shared by
    scenarios, so ``Scenario.log_id`` is the scenario id. The test split withholds the future,
    so its actors never become samples. Lanes follow the module docstring.

    Args:
        root: dataset folder holding the split folders (config key ``data.root``).
        splits: folder of each of "train", "val" and "test" under ``root``; two may name the
            same folder.
        lane_types: AV2 lane types that become lanes (``"VEHICLE"``, ``"BUS"``, ``"BIKE"``).
    """

    name = "av2"

    def __init__(
        self,
        root: str | Path,
        splits: Mapping[str, str] = DEFAULT_SPLITS,
        lane_types: Sequence[str] = DEFAULT_LANE_TYPES,
    ):
        for module in MOTION_MODULES:
            import_av2(module)
        self.root = _check_root(root)
        self.split_folders = _check_splits(self.root, splits)
        self.lane_types = _check_lane_types(lane_types)

    def _files(self, record: str) -> tuple[Path, Path]:
        """The scenario parquet and the map archive of ``record``."""
        folder = self.root / record
        scenario_id = folder.name
        return (
            folder / f"scenario_{scenario_id}.parquet",
            folder / f"log_map_archive_{scenario_id}.json",
        )

    def records(self) -> list[str]:
        """Sorted ``"<split folder>/<scenario_id>"`` of every scenario folder."""
        return _sub_folders(self.root, list(self.split_folders.values()))

    def cache_key(self) -> str:
        return (
            f"{self.name}|converter={CONVERTER_VERSION}|root={self.root}"
            f"|splits={sorted(self.split_folders.items())}|lane_types={list(self.lane_types)}"
        )

    def files(self) -> list[Path]:
        return [path for record in self.records() for path in self._files(record)]

    def splits(self) -> dict[str, list[str]]:
        """Scenario ids (= log ids) per split, from the split folders."""
        return _split_log_ids(self.root, self.split_folders)

    def load(self, record: str) -> Iterator[Scenario | tuple[str, str]]:
        """The one scenario of ``record``, or ``(record, reason)`` if it cannot be read."""
        try:
            yield self._convert(record)
        except RecordError as error:
            yield record, str(error)

    def _convert(self, record: str) -> Scenario:
        serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
        schema = import_av2("datasets.motion_forecasting.data_schema")
        map_api = import_av2("map.map_api")
        parquet, archive = self._files(record)
        scenario = _read(parquet, serialization.load_argoverse_scenario_parquet)
        static_map = _read(archive, map_api.ArgoverseStaticMap.from_json)
        scenario_id = str(scenario.scenario_id)
        if scenario_id != parquet.parent.name:
            raise RecordError(
                f"{parquet}: field scenario_id is {scenario_id!r}, expected the folder name "
                f"{parquet.parent.name!r}"
            )
        num_steps = len(scenario.timestamps_ns)
        if num_steps > 1:
            step = (scenario.timestamps_ns[-1] - scenario.timestamps_ns[0]) / (num_steps - 1)
            if abs(step * 1e-9 - AV2_DT) > 1e-3:
                raise RecordError(
                    f"{parquet}: fields start_timestamp/end_timestamp give {step * 1e-9:.4f} s "
                    f"per step, expected {AV2_DT}"
                )
        scored = {schema.TrackCategory.FOCAL_TRACK, schema.TrackCategory.SCORED_TRACK}
        tracks = [
            _motion_track(
                parquet,
                track,
                num_steps,
                predict=track.category in scored,
                focal=track.category == schema.TrackCategory.FOCAL_TRACK,
            )
            for track in scenario.tracks
        ]
        lanes, repairs = lanes_from_map(static_map, self.lane_types, archive)
        try:
            return Scenario(
                id=scenario_id,
                log_id=scenario_id,
                dt=AV2_DT,
                current_index=MOTION_CURRENT_INDEX,
                lanes=lanes,
                tracks=tracks,
                repairs=repairs,
            )
        except ScenarioError as error:
            raise RecordError(f"{parquet}: {error}") from error


def _motion_track(parquet: Path, track: Any, num_steps: int, predict: bool, focal: bool) -> Track:
    """One av2 motion ``Track`` on the ``num_steps`` grid (zeros where not valid)."""
    states = track.object_states
    steps = np.array([s.timestep for s in states], dtype=int)
    where = f"{parquet}: track {track.track_id!r}"
    if np.any((steps < 0) | (steps >= num_steps)) or len(np.unique(steps)) != len(steps):
        raise RecordError(f"{where}: field timestep must be distinct values in [0, {num_steps})")
    values = {
        "position": np.array([s.position for s in states], float).reshape(-1, 2),
        "heading": np.array([s.heading for s in states], float),
        "velocity": np.array([s.velocity for s in states], float).reshape(-1, 2),
    }
    grids: dict[str, np.ndarray] = {}
    for field, value in values.items():
        bad = np.count_nonzero(~np.isfinite(value))
        if bad:
            raise RecordError(f"{where}: field {field}: {bad} non-finite value(s)")
        grids[field] = np.zeros((num_steps, *value.shape[1:]))
        grids[field][steps] = value
    valid = np.zeros(num_steps, bool)
    valid[steps] = True
    return Track(
        id=str(track.track_id),
        type=str(track.object_type.value),
        valid=valid,
        predict=predict,
        focal=focal,
        **grids,
    )


def smoothed_velocity(
    position: np.ndarray, valid: np.ndarray, times: np.ndarray, window: int
) -> np.ndarray:
    """Velocities ``[N, T, 2]`` (m/s) by a moving least-squares line fit (Savitzky-Golay of
    order 1, first derivative) over ``window`` steps centred on each step.

    Only valid steps of the same contiguous valid run enter a fit: at the ends of a run the
    window is one-sided, and a run of one step gets velocity 0, as do invalid steps.

    Args:
        position: ``[N, T, 2]`` metres.
        valid: ``[N, T]`` bool.
        times: ``[T]`` seconds of each step.
        window: odd number of steps, >= 3.
    """
    num_steps = valid.shape[1]
    half = window // 2
    run = np.cumsum(~valid, axis=1)  # equal within one contiguous valid run
    neighbours = np.arange(num_steps)[:, None] + np.arange(-half, half + 1)  # [T, W]
    inside = (neighbours >= 0) & (neighbours < num_steps)
    neighbours = np.clip(neighbours, 0, num_steps - 1)
    weight = (
        inside[None]
        & valid[:, neighbours]
        & valid[:, :, None]
        & (run[:, neighbours] == run[:, :, None])
    ).astype(float)  # [N, T, W]
    count = np.maximum(weight.sum(-1, keepdims=True), 1.0)
    t = times[neighbours][None]  # [1, T, W]
    t_mean = (weight * t).sum(-1, keepdims=True) / count
    centred = weight * (t - t_mean)  # [N, T, W]
    spread = (centred * (t - t_mean)).sum(-1)  # [N, T]
    p = position[:, neighbours]  # [N, T, W, 2]
    covariance = np.einsum("ntw,ntwk->ntk", centred, p)
    has_fit = spread > 1e-9
    return np.where(has_fit[..., None], covariance / np.where(has_fit, spread, 1.0)[..., None], 0)


def sensor_type(category: str) -> str:
    """ptnet track type of an AV2 sensor annotation category (REGULAR_VEHICLE -> "vehicle")."""
    return "vehicle" if category == "REGULAR_VEHICLE" else category.lower()


class Av2SensorSource:
    """Logs of the Argoverse 2 sensor dataset cut into windows (``data=av2_sensor``).

    Layout: ``<root>/<split folder>/<log_id>/annotations.feather`` (3D cuboid tracks, each in
    the ego frame of its timestamp), ``city_SE3_egovehicle.feather`` (ego poses in the city
    frame) and ``map/log_map_archive_*.json``; one record is one log, ``"<split folder>/<log_id>"``.

    Conversion: the log's grid is its annotation sweeps, step ``round((t - t_0) / 0.1 s)``
    (a sweep missing from the log leaves a step where no track is valid). Each cuboid is put in
    the city frame by composing the ego pose of its timestamp with the cuboid pose; the position
    is the composed translation (x, y) and the heading the yaw of the composed rotation (the box
    heading). A track is valid where it has a cuboid. Velocities come from the positions by
    :func:`smoothed_velocity` over ``smoothing_window`` steps, using the sweeps' real
    timestamps. Types: REGULAR_VEHICLE -> ``"vehicle"``, every other category lowercased
    (``"bus"``, ``"box_truck"``, ``"pedestrian"``, ...); every track has ``predict=True``. The
    ego vehicle is not annotated, so it is no track (:meth:`ego_track` gives it). Lanes follow
    the module docstring.

    Windows: a log of T steps is cut into windows of ``W = history_steps + 1 + future_steps``
    steps starting at ``0, s, 2 s, ...`` with ``s = window_stride / dt`` steps, as long as the
    window fits: ``max(0, (T - W) // s + 1)`` windows. Window ``start`` is the scenario
    ``f"{log_id}-w{start:04d}"`` with ``current_index = history_steps`` and ``log_id`` the log id;
    it holds the tracks valid at one or more of its steps.

    Args:
        root: dataset folder holding the split folders (``data.root``).
        history_steps / future_steps: steps before / after the current step of a window.
        dt: seconds per step; must be 0.1 (the sensor annotations are at 10 Hz).
        window_stride: seconds between the starts of consecutive windows, a multiple of dt.
        smoothing_window: odd number of steps (>= 3) of the velocity fit.
        splits: folder of each of "train", "val" and "test" under ``root``.
        lane_types: AV2 lane types that become lanes.
    """

    name = "av2_sensor"

    def __init__(
        self,
        root: str | Path,
        history_steps: int,
        future_steps: int,
        dt: float,
        window_stride: float = 1.0,
        smoothing_window: int = 5,
        splits: Mapping[str, str] = DEFAULT_SPLITS,
        lane_types: Sequence[str] = DEFAULT_LANE_TYPES,
    ):
        for module in SENSOR_MODULES:
            import_av2(module)
        if abs(dt - AV2_DT) > 1e-9:
            raise ValueError(f"dt must be {AV2_DT} s for AV2 sensor logs, got {dt}")
        for key, value in (("history_steps", history_steps), ("future_steps", future_steps)):
            if int(value) != value or value < 1:
                raise ValueError(f"{key} must be an integer >= 1, got {value}")
        stride_steps = window_stride / dt
        if not (window_stride > 0 and abs(stride_steps - round(stride_steps)) < 1e-6):
            raise ValueError(
                f"window_stride must be a positive multiple of dt = {dt} s, got {window_stride}"
            )
        if smoothing_window < 3 or smoothing_window % 2 != 1:
            raise ValueError(
                f"smoothing_window must be an odd integer >= 3, got {smoothing_window}"
            )
        self.root = _check_root(root)
        self.history_steps = int(history_steps)
        self.future_steps = int(future_steps)
        self.dt = float(dt)
        self.stride_steps = int(round(stride_steps))
        self.smoothing_window = int(smoothing_window)
        self.split_folders = _check_splits(self.root, splits)
        self.lane_types = _check_lane_types(lane_types)

    @property
    def window_steps(self) -> int:
        """Steps per window: history, current step and future."""
        return self.history_steps + 1 + self.future_steps

    def num_windows(self, num_steps: int) -> int:
        """Windows cut from a log of ``num_steps`` steps."""
        return max(0, (num_steps - self.window_steps) // self.stride_steps + 1)

    def records(self) -> list[str]:
        """Sorted ``"<split folder>/<log_id>"`` of every log folder."""
        return _sub_folders(self.root, list(self.split_folders.values()))

    def _files(self, record: str) -> list[Path]:
        """The files of ``record`` the conversion reads."""
        folder = self.root / record
        return [
            folder / "annotations.feather",
            folder / "city_SE3_egovehicle.feather",
            *sorted((folder / "map").glob("log_map_archive_*.json")),
        ]

    def cache_key(self) -> str:
        return (
            f"{self.name}|converter={CONVERTER_VERSION}|root={self.root}"
            f"|splits={sorted(self.split_folders.items())}|lane_types={list(self.lane_types)}"
            f"|history={self.history_steps}|future={self.future_steps}|dt={self.dt}"
            f"|stride_steps={self.stride_steps}|smoothing={self.smoothing_window}"
        )

    def files(self) -> list[Path]:
        return [path for record in self.records() for path in self._files(record)]

    def splits(self) -> dict[str, list[str]]:
        """Log ids per split, from the split folders."""
        return _split_log_ids(self.root, self.split_folders)

    def load(self, record: str) -> Iterator[Scenario | tuple[str, str]]:
        """The window scenarios of one log; ``(name, reason)`` for a log (or a window) that
        cannot be converted."""
        try:
            log_id, lanes, tracks, repairs = self.log_tracks(record)
        except RecordError as error:
            yield record, str(error)
            return
        num_steps = len(tracks[0].valid) if tracks else 0
        for window in range(self.num_windows(num_steps)):
            start = window * self.stride_steps
            steps = slice(start, start + self.window_steps)
            scenario_id = f"{log_id}-w{start:04d}"
            try:
                yield Scenario(
                    id=scenario_id,
                    log_id=log_id,
                    dt=self.dt,
                    current_index=self.history_steps,
                    lanes=lanes,
                    tracks=[
                        Track(
                            id=track.id,
                            type=track.type,
                            position=track.position[steps],
                            heading=track.heading[steps],
                            velocity=track.velocity[steps],
                            valid=track.valid[steps],
                        )
                        for track in tracks
                        if track.valid[steps].any()
                    ],
                    repairs=repairs,
                )
            except ScenarioError as error:
                yield scenario_id, str(error)

    def log_tracks(
        self, record: str
    ) -> tuple[str, dict[str, Lane], list[Track], tuple[Repair, ...]]:
        """Log id, lane graph, whole-log city-frame tracks and map repairs of one log.

        Raises:
            RecordError: naming the file and the field that cannot be converted.
        """
        folder = self.root / record
        annotations, poses, archive, static_map = self._read_log(folder)
        sweeps, sweep_of_row, grid = self._sweep_grid(annotations, folder)
        position, yaw = self._city_boxes(annotations, poses, sweeps, sweep_of_row, folder)
        tracks = self._tracks(annotations, sweeps, grid[sweep_of_row], grid, position, yaw, folder)
        lanes, repairs = lanes_from_map(static_map, self.lane_types, archive)
        return folder.name, lanes, tracks, repairs

    def ego_track(self, record: str) -> Track:
        """The recording vehicle of one log on the step grid of :meth:`log_tracks`: id
        :data:`SENSOR_EGO_ID`, type ``"vehicle"``, valid at every sweep, its city-frame pose
        there (the egovehicle frame's origin, the centre of the rear axle; heading its yaw).

        Raises:
            RecordError: naming the file and the field that cannot be converted.
        """
        folder = self.root / record
        annotations, poses, _, _ = self._read_log(folder)
        sweeps, _, grid = self._sweep_grid(annotations, folder)
        unposed = [int(t) for t in sweeps if t not in poses]
        if unposed:
            raise RecordError(
                f"{folder / 'city_SE3_egovehicle.feather'}: field timestamp_ns: no ego pose at "
                f"{len(unposed)} annotation timestamp(s), first {unposed[0]}"
            )
        num_steps = int(grid[-1]) + 1
        valid = np.zeros(num_steps, bool)
        valid[grid] = True
        position, heading = np.zeros((num_steps, 2)), np.zeros(num_steps)
        position[grid] = [poses[t].translation[:2] for t in sweeps]
        heading[grid] = [
            np.arctan2(poses[t].rotation[1, 0], poses[t].rotation[0, 0]) for t in sweeps
        ]
        times = self.dt * np.arange(num_steps)
        times[grid] = (sweeps - sweeps[0]) * 1e-9
        velocity = smoothed_velocity(position[None], valid[None], times, self.smoothing_window)
        return Track(SENSOR_EGO_ID, VEHICLE, position, heading, velocity[0], valid)

    def _read_log(self, folder: Path) -> tuple[Any, Any, Path, Any]:
        """The cuboid table (its :data:`SENSOR_COLUMNS` present, the cuboid poses finite), the
        ego poses by timestamp, and the map archive's path and its ``ArgoverseStaticMap`` of
        one log folder."""
        io = import_av2("utils.io")
        map_api = import_av2("map.map_api")
        annotations_path = folder / "annotations.feather"
        annotations = _read(annotations_path, io.read_feather)
        missing = [c for c in SENSOR_COLUMNS if c not in annotations.columns]
        if missing:
            raise RecordError(f"{annotations_path}: missing field(s) {missing}")
        for column in SENSOR_COLUMNS[3:]:
            bad = np.count_nonzero(~np.isfinite(annotations[column].to_numpy(float)))
            if bad:
                raise RecordError(f"{annotations_path}: field {column}: {bad} non-finite value(s)")
        poses = _read(
            folder / "city_SE3_egovehicle.feather", lambda path: io.read_city_SE3_ego(path.parent)
        )
        archives = sorted((folder / "map").glob("log_map_archive_*.json"))
        if len(archives) != 1:
            raise RecordError(
                f"{folder / 'map'}: expected one log_map_archive_*.json, found {len(archives)}"
            )
        static_map = _read(archives[0], map_api.ArgoverseStaticMap.from_json)
        return annotations, poses, archives[0], static_map

    def _sweep_grid(
        self, annotations: Any, folder: Path
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The log's sweeps: sorted timestamps ``[S]`` (ns), the sweep of each cuboid row
        ``[R]`` and the step of each sweep ``[S]``, ``round((t - t_0) / dt)``; at least one
        row, at most one cuboid per track and sweep, at most one sweep per step."""
        annotations_path = folder / "annotations.feather"
        if len(annotations) == 0:
            raise RecordError(f"{annotations_path}: no cuboid rows")
        twice = annotations.duplicated(["track_uuid", "timestamp_ns"])
        if twice.any():
            first = annotations[twice].iloc[0]
            raise RecordError(
                f"{annotations_path}: fields track_uuid/timestamp_ns: {int(twice.sum())} "
                f"duplicate cuboid(s) of a track in one sweep, first track {first['track_uuid']} "
                f"at {int(first['timestamp_ns'])}"
            )
        stamps = annotations["timestamp_ns"].to_numpy(np.int64)
        sweeps, sweep_of_row = np.unique(stamps, return_inverse=True)
        grid = np.round((sweeps - sweeps[0]) * 1e-9 / self.dt).astype(int)
        if len(np.unique(grid)) != len(grid):
            raise RecordError(
                f"{annotations_path}: field timestamp_ns: two sweeps fall into one {self.dt} s step"
            )
        return sweeps, sweep_of_row, grid

    def _city_boxes(
        self,
        annotations: Any,
        poses: Mapping[int, Any],
        sweeps: np.ndarray,
        sweep_of_row: np.ndarray,
        folder: Path,
    ) -> tuple[np.ndarray, np.ndarray]:
        """City-frame position ``[R, 2]`` (metres) and yaw ``[R]`` (radians) of every cuboid
        row: the ego pose of its sweep composed with the cuboid pose."""
        geometry = import_av2("geometry.geometry")
        poses_path = folder / "city_SE3_egovehicle.feather"
        unposed = [int(t) for t in sweeps if t not in poses]
        if unposed:
            raise RecordError(
                f"{poses_path}: field timestamp_ns: no ego pose at {len(unposed)} annotation "
                f"timestamp(s), first {unposed[0]}"
            )
        ego_rotation = np.stack([poses[t].rotation for t in sweeps])  # [S, 3, 3]
        ego_translation = np.stack([poses[t].translation for t in sweeps])
        bad = ~(np.isfinite(ego_rotation).all((1, 2)) & np.isfinite(ego_translation).all(1))
        if bad.any():
            raise RecordError(
                f"{poses_path}: fields qw/qx/qy/qz/tx_m/ty_m/tz_m: non-finite ego pose at "
                f"{int(bad.sum())} annotation timestamp(s), first {int(sweeps[bad][0])}"
            )
        ego_rotation, ego_translation = ego_rotation[sweep_of_row], ego_translation[sweep_of_row]
        box_rotation = geometry.quat_to_mat(annotations[["qw", "qx", "qy", "qz"]].to_numpy(float))
        box_translation = annotations[["tx_m", "ty_m", "tz_m"]].to_numpy(float)
        city_translation = np.einsum("rij,rj->ri", ego_rotation, box_translation) + ego_translation
        city_rotation = ego_rotation @ box_rotation
        yaw = np.arctan2(city_rotation[:, 1, 0], city_rotation[:, 0, 0])
        return city_translation[:, :2], yaw

    def _tracks(
        self,
        annotations: Any,
        sweeps: np.ndarray,
        step_of_row: np.ndarray,
        grid: np.ndarray,
        row_position: np.ndarray,
        row_yaw: np.ndarray,
        folder: Path,
    ) -> list[Track]:
        """One whole-log track per track uuid (sorted) on the step grid: the rows' positions
        ``[R, 2]`` and yaws ``[R]`` at their steps ``[R]``, velocities from
        :func:`smoothed_velocity` at the sweeps' real times, the category's type."""
        uuids, track_of_row = np.unique(
            annotations["track_uuid"].to_numpy(str), return_inverse=True
        )
        num_tracks, num_steps = len(uuids), int(grid[-1]) + 1
        valid = np.zeros((num_tracks, num_steps), bool)
        valid[track_of_row, step_of_row] = True
        position = np.zeros((num_tracks, num_steps, 2))
        position[track_of_row, step_of_row] = row_position
        heading = np.zeros((num_tracks, num_steps))
        heading[track_of_row, step_of_row] = row_yaw
        times = self.dt * np.arange(num_steps)
        times[grid] = (sweeps - sweeps[0]) * 1e-9
        velocity = smoothed_velocity(position, valid, times, self.smoothing_window)
        categories = annotations["category"].to_numpy(str)
        category = np.empty(num_tracks, dtype=object)
        category[track_of_row] = categories
        if np.any(category[track_of_row] != categories):
            raise RecordError(
                f"{folder / 'annotations.feather'}: field category changes within a track"
            )
        return [
            Track(
                id=str(uuid),
                type=sensor_type(str(category[i])),
                position=position[i],
                heading=heading[i],
                velocity=velocity[i],
                valid=valid[i],
            )
            for i, uuid in enumerate(uuids)
        ]
