"""The Argoverse 2 motion-forecasting dataset as a scenario source (``data=av2``)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from ptnet.data.scenario import Scenario, ScenarioError, Track
from ptnet.data.sources.av2.common import (
    AV2_DT,
    DEFAULT_LANE_TYPES,
    DEFAULT_SPLITS,
    SplitFolderSource,
    import_av2,
    read_file,
    sub_folders,
)
from ptnet.data.sources.av2.lane_graph import drivable_areas_from_map, lanes_from_map
from ptnet.data.sources.base import RecordError

MOTION_CURRENT_INDEX = 49
"""AV2 motion: 50 observed steps, the last observed one is "now"."""

MOTION_MODULES = (
    "datasets.motion_forecasting.scenario_serialization",
    "datasets.motion_forecasting.data_schema",
    "map.map_api",
)
"""The av2 modules the motion converter uses, imported by its constructor to fail early."""


class Av2MotionSource(SplitFolderSource):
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
    so its actors never become samples. Lanes follow :mod:`ptnet.data.sources.av2.lane_graph`.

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
        super().__init__(root, splits, lane_types)

    def _files(self, record: str) -> tuple[Path, Path]:
        """The scenario parquet and the map archive of ``record``."""
        folder = self.root / record
        scenario_id = folder.name
        return (
            folder / f"scenario_{scenario_id}.parquet",
            folder / f"log_map_archive_{scenario_id}.json",
        )

    def cache_key(self) -> str:
        return self.folder_key()

    def scored_tracks(self, split: str | None) -> dict[str, dict[str, str]]:
        """Scenario id -> track id -> ``"focal"`` or ``"scored"``: the tracks the AV2
        benchmarks score (FOCAL_TRACK, SCORED_TRACK) in every scenario folder of ``split``
        (``"train"``, ``"val"``, ``"test"``; None: every split), read from the parquets'
        ``track_id`` and ``object_category`` columns (the withheld test split has them too).

        Raises:
            ValueError: an unknown split, or a scenario parquet that cannot be read.
        """
        if split is not None and split not in self.split_folders:
            raise ValueError(f"split must be one of {sorted(self.split_folders)} or None")
        schema = import_av2("datasets.motion_forecasting.data_schema")
        categories = {
            schema.TrackCategory.FOCAL_TRACK.value: "focal",
            schema.TrackCategory.SCORED_TRACK.value: "scored",
        }
        folders = self.split_folders.values() if split is None else [self.split_folders[split]]
        listing = {}
        for record in sub_folders(self.root, list(folders)):
            parquet, _ = self._files(record)
            try:
                columns = read_file(
                    parquet,
                    lambda path: pq.read_table(path, columns=["track_id", "object_category"]),
                )
            except RecordError as error:
                raise ValueError(f"the scored tracks of split {split}: {error}") from error
            tracks = zip(
                columns["track_id"].to_pylist(),
                columns["object_category"].to_pylist(),
                strict=True,
            )
            listing[parquet.parent.name] = {
                track: categories[category] for track, category in tracks if category in categories
            }
        return listing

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
        scenario = read_file(parquet, serialization.load_argoverse_scenario_parquet)
        static_map = read_file(archive, map_api.ArgoverseStaticMap.from_json)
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
        tracks = _motion_tracks(parquet, scenario.tracks, num_steps, schema.TrackCategory)
        lanes, repairs = lanes_from_map(static_map, self.lane_types, archive)
        drivable, area_repairs = drivable_areas_from_map(static_map, archive)
        try:
            return Scenario(
                id=scenario_id,
                log_id=scenario_id,
                dt=AV2_DT,
                current_index=MOTION_CURRENT_INDEX,
                lanes=lanes,
                tracks=tracks,
                repairs=repairs + area_repairs,
                drivable_areas=drivable,
            )
        except ScenarioError as error:
            raise RecordError(f"{parquet}: {error}") from error


TRACK_COLUMNS = ("timestep", "x", "y", "heading", "vx", "vy")
"""The columns of :func:`_state_table`."""


def _state_table(tracks: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """``[R, 6]`` every object state of the av2 ``tracks`` (:data:`TRACK_COLUMNS`), track by
    track, and ``[R]`` the index of each row's track."""
    rows = [
        (s.timestep, *s.position, s.heading, *s.velocity)
        for track in tracks
        for s in track.object_states
    ]
    owner = np.repeat(np.arange(len(tracks)), [len(track.object_states) for track in tracks])
    return np.array(rows, float).reshape(-1, len(TRACK_COLUMNS)), owner


def _track_problem(steps: np.ndarray, table: np.ndarray, num_steps: int) -> str | None:
    """What breaks one track's states (``steps [S]``, ``table [S, 6]``), or None."""
    if np.any((steps < 0) | (steps >= num_steps)) or len(np.unique(steps)) != len(steps):
        return f"field timestep must be distinct values in [0, {num_steps})"
    for field, columns in (("position", [1, 2]), ("heading", [3]), ("velocity", [4, 5])):
        bad = np.count_nonzero(~np.isfinite(table[:, columns]))
        if bad:
            return f"field {field}: {bad} non-finite value(s)"
    return None


def _motion_tracks(
    parquet: Path, tracks: Sequence[Any], num_steps: int, categories: Any
) -> list[Track]:
    """The av2 motion ``tracks`` on the ``num_steps`` grid (zeros where not valid), all at once;
    ``predict`` for the FOCAL_TRACK and SCORED_TRACK ``categories`` (av2's ``TrackCategory``).

    Raises:
        RecordError: naming the first track whose timesteps are outside the grid or repeated,
            or whose states hold a non-finite value.
    """
    table, owner = _state_table(tracks)
    steps = table[:, 0].astype(int)
    in_grid = (steps >= 0) & (steps < num_steps)
    cells = owner[in_grid] * num_steps + steps[in_grid]
    if not in_grid.all() or len(np.unique(cells)) != len(cells) or not np.isfinite(table).all():
        for k, track in enumerate(tracks):
            problem = _track_problem(steps[owner == k], table[owner == k], num_steps)
            if problem:
                raise RecordError(f"{parquet}: track {track.track_id!r}: {problem}")
    shape = (len(tracks), num_steps)
    position, heading, velocity = np.zeros((*shape, 2)), np.zeros(shape), np.zeros((*shape, 2))
    position[owner, steps] = table[:, 1:3]
    heading[owner, steps] = table[:, 3]
    velocity[owner, steps] = table[:, 4:6]
    valid = np.zeros(shape, bool)
    valid[owner, steps] = True
    scored = {categories.FOCAL_TRACK, categories.SCORED_TRACK}
    return [
        Track(
            id=str(track.track_id),
            type=str(track.object_type.value),
            position=position[k],
            heading=heading[k],
            velocity=velocity[k],
            valid=valid[k],
            predict=track.category in scored,
            focal=track.category == categories.FOCAL_TRACK,
        )
        for k, track in enumerate(tracks)
    ]
