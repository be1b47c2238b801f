"""Logs of the Argoverse 2 sensor dataset cut into windows as a scenario source
(``data=av2_sensor``)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ptnet.data.scenario import VEHICLE, Lane, Repair, Scenario, ScenarioError, Track
from ptnet.data.sources.av2.common import (
    AV2_DT,
    DEFAULT_LANE_TYPES,
    DEFAULT_SPLITS,
    SplitFolderSource,
    import_av2,
    read_file,
)
from ptnet.data.sources.av2.lane_graph import drivable_areas_from_map, lanes_from_map
from ptnet.data.sources.base import RecordError

SENSOR_EGO_ID = "ego"
"""Track id of the recording vehicle of a sensor log (:meth:`Av2SensorSource.ego_track`)."""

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

SENSOR_MODULES = ("utils.io", "geometry.geometry", "map.map_api")
"""The av2 modules the sensor converter uses, imported by its constructor to fail early."""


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


class Av2SensorSource(SplitFolderSource):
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
    timestamps: in a window (below), at the history steps and the current step from fits that
    use no sweep after the current step (one-sided next to it, as at the end of a track), so
    no model input sees the future; at the future steps (labels only) centred. Types:
    REGULAR_VEHICLE -> ``"vehicle"``, every other category lowercased (``"bus"``,
    ``"box_truck"``, ``"pedestrian"``, ...); every track has ``predict=True``. The ego vehicle
    is not annotated, so it is no track (:meth:`ego_track` gives it). Lanes follow
    :mod:`ptnet.data.sources.av2.lane_graph`.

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
        self.history_steps = int(history_steps)
        self.future_steps = int(future_steps)
        self.dt = float(dt)
        self.stride_steps = int(round(stride_steps))
        self.smoothing_window = int(smoothing_window)
        super().__init__(root, splits, lane_types)

    @property
    def window_steps(self) -> int:
        """Steps per window: history, current step and future."""
        return self.history_steps + 1 + self.future_steps

    def num_windows(self, num_steps: int) -> int:
        """Windows cut from a log of ``num_steps`` steps."""
        return max(0, (num_steps - self.window_steps) // self.stride_steps + 1)

    def _files(self, record: str) -> list[Path]:
        """The files of ``record`` the conversion reads."""
        folder = self.root / record
        return [
            folder / "annotations.feather",
            folder / "city_SE3_egovehicle.feather",
            *sorted((folder / "map").glob("log_map_archive_*.json")),
        ]

    def cache_key(self) -> str:
        return self.folder_key() + (
            f"|history={self.history_steps}|future={self.future_steps}|dt={self.dt}"
            f"|stride_steps={self.stride_steps}|smoothing={self.smoothing_window}"
        )

    def load(self, record: str) -> Iterator[Scenario | tuple[str, str]]:
        """The window scenarios of one log; ``(name, reason)`` for a log (or a window) that
        cannot be converted."""
        try:
            log_id, lanes, tracks, repairs, times, drivable = self._log(record)
        except RecordError as error:
            yield record, str(error)
            return
        num_steps = len(tracks[0].valid) if tracks else 0
        for window in range(self.num_windows(num_steps)):
            start = window * self.stride_steps
            now = start + self.history_steps
            steps = slice(start, start + self.window_steps)
            past = self._past_velocity(tracks, times, start)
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
                            velocity=np.concatenate(
                                [past[i], track.velocity[now + 1 : steps.stop]]
                            ),
                            valid=track.valid[steps],
                        )
                        for i, track in enumerate(tracks)
                        if track.valid[steps].any()
                    ],
                    repairs=repairs,
                    drivable_areas=drivable,
                )
            except ScenarioError as error:
                yield scenario_id, str(error)

    def _past_velocity(self, tracks: list[Track], times: np.ndarray, start: int) -> np.ndarray:
        """``[N, H+1, 2]`` velocities (m/s) of the N whole-log ``tracks`` at the history steps
        and the current step of the window starting at step ``start``, by
        :func:`smoothed_velocity` fits over the sweeps up to the current step only (``times``
        ``[T]``: the log's step times, seconds)."""
        first = max(0, start - self.smoothing_window // 2)  # the earliest sweep a fit reads
        steps = slice(first, start + self.history_steps + 1)
        position = np.stack([track.position[steps] for track in tracks])
        valid = np.stack([track.valid[steps] for track in tracks])
        fitted = smoothed_velocity(position, valid, times[steps], self.smoothing_window)
        return fitted[:, start - first :]

    def log_tracks(
        self, record: str
    ) -> tuple[str, dict[str, Lane], list[Track], tuple[Repair, ...]]:
        """Log id, lane graph, whole-log city-frame tracks (velocities centred at every
        step) and map repairs of one log.

        Raises:
            RecordError: naming the file and the field that cannot be converted.
        """
        return self._log(record)[:4]

    def _log(
        self, record: str
    ) -> tuple[
        str, dict[str, Lane], list[Track], tuple[Repair, ...], np.ndarray, tuple[np.ndarray, ...]
    ]:
        """:meth:`log_tracks` (its repairs with the drivable areas'), the time of each step
        ``[T]`` (seconds from the first sweep: a sweep's real timestamp, nominal where no sweep
        is) and the map's drivable-area polygons ``[N, 2]`` (metres)."""
        folder = self.root / record
        annotations, poses, archive, static_map = self._read_log(folder)
        sweeps, sweep_of_row, grid = self._sweep_grid(annotations, folder)
        position, yaw = self._city_boxes(annotations, poses, sweeps, sweep_of_row, folder)
        times = self._step_times(sweeps, grid)
        tracks = self._tracks(annotations, grid[sweep_of_row], times, position, yaw, folder)
        lanes, repairs = lanes_from_map(static_map, self.lane_types, archive)
        drivable, area_repairs = drivable_areas_from_map(static_map, archive)
        return folder.name, lanes, tracks, repairs + area_repairs, times, drivable

    def _step_times(self, sweeps: np.ndarray, grid: np.ndarray) -> np.ndarray:
        """``[T]`` seconds of each step of the grid: the real time of the sweep ``sweeps [S]``
        (ns) at its step ``grid [S]``, ``dt`` times the step where no sweep is."""
        times = self.dt * np.arange(int(grid[-1]) + 1)
        times[grid] = (sweeps - sweeps[0]) * 1e-9
        return times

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
        times = self._step_times(sweeps, grid)
        velocity = smoothed_velocity(position[None], valid[None], times, self.smoothing_window)
        return Track(SENSOR_EGO_ID, VEHICLE, position, heading, velocity[0], valid)

    def _read_log(self, folder: Path) -> tuple[Any, Any, Path, Any]:
        """The cuboid table (its :data:`SENSOR_COLUMNS` present, the cuboid poses finite), the
        ego poses by timestamp, and the map archive's path and its ``ArgoverseStaticMap`` of
        one log folder."""
        io = import_av2("utils.io")
        map_api = import_av2("map.map_api")
        annotations_path = folder / "annotations.feather"
        annotations = read_file(annotations_path, io.read_feather)
        missing = [c for c in SENSOR_COLUMNS if c not in annotations.columns]
        if missing:
            raise RecordError(f"{annotations_path}: missing field(s) {missing}")
        for column in SENSOR_COLUMNS[3:]:
            bad = np.count_nonzero(~np.isfinite(annotations[column].to_numpy(float)))
            if bad:
                raise RecordError(f"{annotations_path}: field {column}: {bad} non-finite value(s)")
        poses = read_file(
            folder / "city_SE3_egovehicle.feather", lambda path: io.read_city_SE3_ego(path.parent)
        )
        archives = sorted((folder / "map").glob("log_map_archive_*.json"))
        if len(archives) != 1:
            raise RecordError(
                f"{folder / 'map'}: expected one log_map_archive_*.json, found {len(archives)}"
            )
        static_map = read_file(archives[0], map_api.ArgoverseStaticMap.from_json)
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
        step_of_row: np.ndarray,
        times: np.ndarray,
        row_position: np.ndarray,
        row_yaw: np.ndarray,
        folder: Path,
    ) -> list[Track]:
        """One whole-log track per track uuid (sorted) on the step grid: the rows' positions
        ``[R, 2]`` and yaws ``[R]`` at their steps ``[R]``, velocities from
        :func:`smoothed_velocity` (centred) at the steps' ``times`` ``[T]`` (seconds), the
        category's type."""
        uuids, track_of_row = np.unique(
            annotations["track_uuid"].to_numpy(str), return_inverse=True
        )
        num_tracks, num_steps = len(uuids), len(times)
        valid = np.zeros((num_tracks, num_steps), bool)
        valid[track_of_row, step_of_row] = True
        position = np.zeros((num_tracks, num_steps, 2))
        position[track_of_row, step_of_row] = row_position
        heading = np.zeros((num_tracks, num_steps))
        heading[track_of_row, step_of_row] = row_yaw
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
