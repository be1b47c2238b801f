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
