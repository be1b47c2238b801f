"""nuScenes as a scenario source: the prediction challenge's samples on the 2 Hz keyframe grid.

One record is one scene; it yields one :class:`~ptnet.data.scenario.Scenario` per prediction
challenge sample of that scene (the challenge tokens are ``"<instance>_<sample>"``), with
``log_id`` = the scene name (splits are by scene) and ``id`` = ``"<scene name>-<sample token>"``.

Conversion, in the global map frame (metres, radians counter-clockwise from +x):

- **Time grid**: the scene's keyframes (2 Hz, ``dt`` = 0.5 s); ``history_steps`` before and
  ``future_steps`` after the challenge sample (4 and 12 by default: 2 s and 6 s, current
  index 4).
  Keyframes outside the scene are invalid steps.
- **Tracks**: every agent annotated at the challenge sample whose category maps to a type
  (``category_types``, longest dotted prefix wins; unmapped categories such as barriers and
  traffic cones are left out; a challenge instance of an unmapped category is kept, typed by its
  category name), with its past and future annotations from
  :class:`nuscenes.prediction.PredictHelper`. Agents annotated only before or after the sample
  are left out, and so is the ego vehicle (it is not annotated). ``valid`` is False where the
  agent has no annotation; such steps hold zeros. ``heading`` is the yaw of the annotation's
  rotation quaternion. ``predict`` is True only for the challenge instances of that sample.
- **Velocity**: at the current step, ``PredictHelper.get_velocity_for_agent`` (the speed from
  the previous annotation) along the direction of that displacement; zero where the helper has
  none (NaN: no previous annotation within 1.5 s), since a forward difference would use the
  future. At every other step, finite differences of the positions over the keyframe
  timestamps: central where both neighbours are annotated, one-sided where one is, zero where
  none is; the current step never borrows the next one.
- **Lane graph**: lanes and lane connectors of the map expansion of the scene's log location,
  discretised from their arcline paths every ``lane_resolution`` metres, kept when a centerline
  point lies within ``lane_radius`` of an agent's current position. Successors and
  predecessors come from the map's connectivity, restricted to the kept lanes. The map
  expansion has no lane-change relation, so lanes have no neighbours; it has no speed limits.
  A lane's width (:attr:`~ptnet.data.scenario.Lane.width`) is
  :func:`~ptnet.data.sources.nuscenes.map_graph.polygon_width`, its polygon's area over its
  centerline's length (the mean across-width of a band along the centerline); a lane whose
  polygon is missing, invalid or empty keeps ``width`` None, reported as a repair.
  Lanes without an arcline path of 2 distinct points and connectivity tokens naming no usable
  lane are dropped, reported as repairs (:class:`~ptnet.data.scenario.Repair`) of the map file,
  which the preprocessing summary counts and names.
- **Traffic controls**: stop lines whose ``stop_line_type`` is in ``stop_line_types``
  (default STOP_SIGN and TRAFFIC_LIGHT: places a vehicle must or may have to stop; YIELD,
  PED_CROSSING and TURN_STOP lines are left out by default, the last two lie inside junctions
  and bind only when pedestrians cross). A STOP_SIGN line becomes a
  :data:`~ptnet.data.scenario.STOP_SIGN`, every other type a
  :data:`~ptnet.data.scenario.STOP_LINE`, on every kept lane whose centerline crosses the stop
  line polygon, at the middle of the centerline's part inside the polygon.

The devkit is imported lazily (:func:`~ptnet.data.sources.nuscenes.devkit.import_devkit`); the
tables, the prediction helper and the maps are opened on first use, once per process, and are
never pickled with the source.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ptnet.data.scenario import Scenario, ScenarioError, Track
from ptnet.data.sources.base import CONVERTER_VERSION, RecordError
from ptnet.data.sources.nuscenes.challenge import (
    CHALLENGE_SPLITS,
    DEFAULT_SPLITS,
    ChallengeIndex,
    challenge_index,
)
from ptnet.data.sources.nuscenes.devkit import (
    MAP_FOLDER,
    PREDICTION_SCENES,
    TABLES,
    import_devkit,
    open_dataset,
    reading,
)
from ptnet.data.sources.nuscenes.drivable_area import NuScenesDrivableArea
from ptnet.data.sources.nuscenes.map_graph import (
    DEFAULT_STOP_LINE_TYPES,
    STOP_LINE_TYPES,
    MapGraph,
    load_map_graph,
)

KEYFRAME_DT = 0.5
"""Seconds between nuScenes keyframes (samples)."""

DEFAULT_CATEGORY_TYPES: Mapping[str, str] = MappingProxyType(
    {
        "vehicle.car": "vehicle",
        "vehicle.emergency": "vehicle",
        "vehicle.bus": "bus",
        "vehicle.truck": "truck",
        "vehicle.construction": "construction_vehicle",
        "vehicle.trailer": "trailer",
        "vehicle.motorcycle": "motorcycle",
        "vehicle.bicycle": "bicycle",
        "human.pedestrian": "pedestrian",
        "animal": "animal",
    }
)
"""Category-name prefix -> track type; a category matching no prefix is not an agent."""


def quaternion_yaw(rotation: Sequence[float]) -> float:
    """Yaw (radians, about +z) of a rotation quaternion ``[w, x, y, z]``."""
    w, x, y, z = (float(v) for v in rotation)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def finite_difference_velocity(
    position: np.ndarray, valid: np.ndarray, times: np.ndarray, current_index: int
) -> np.ndarray:
    """Velocities ``[T, 2]`` (m/s) from positions ``[T, 2]`` (m) at ``times`` ``[T]`` (s).

    Central differences where both neighbours are ``valid`` ``[T]``, one-sided where one is,
    zero where none is or the step itself is invalid. Step ``current_index`` uses only its past.
    """
    steps = np.arange(len(valid))
    has_before = np.zeros(len(valid), dtype=bool)
    has_before[1:] = valid[1:] & valid[:-1]
    has_after = np.zeros(len(valid), dtype=bool)
    has_after[:-1] = valid[:-1] & valid[1:]
    has_after[current_index] = False
    before = np.where(has_before, steps - 1, steps)
    after = np.where(has_after, steps + 1, steps)
    moving = after != before
    velocity = np.zeros((len(valid), 2))
    velocity[moving] = (position[after[moving]] - position[before[moving]]) / (
        times[after[moving]] - times[before[moving]]
    )[:, None]
    return velocity


def _check_steps(value: int, key: str) -> int:
    """``value`` of the parameter ``key`` as a whole number of keyframe steps >= 1."""
    if int(value) != value or value < 1:
        raise ValueError(f"{key} must be an integer >= 1, got {value}")
    return int(value)


@dataclass(frozen=True)
class _SceneGrid:
    """A scene's keyframes: sample tokens ``[S]`` in time order, their index and times (s)."""

    name: str
    samples: list[str]
    index: dict[str, int]
    times: np.ndarray


class NuScenesSource:
    """The nuScenes prediction challenge as scenarios (see the module docstring).

    Args:
        root: dataset root (holds ``<version>/`` and ``maps/``).
        version: table folder, e.g. ``"v1.0-trainval"`` or ``"v1.0-mini"``.
        splits: our split (``train``/``val``/``test``) -> challenge split (one of
            :data:`CHALLENGE_SPLITS`); only scenes of these splits are records.
        history_steps / future_steps: keyframes before / after the challenge sample (the
            defaults 4 and 12 are the challenge's 2 s and 6 s).
        dt: seconds per step; must be 0.5, the keyframe spacing.
        lane_resolution: metres between discretised centerline points.
        lane_radius: lanes with a centerline point within this many metres of an agent's
            current position are kept.
        stop_line_types: ``stop_line_type`` values that become traffic controls.
        category_types: category-name prefix -> track type.

    Raises:
        ValueError: an option is invalid or a file is missing; the message names the parameter.
        ImportError: nuscenes-devkit is not installed.
    """

    name = "nuscenes"

    def __init__(
        self,
        root: str | Path,
        version: str = "v1.0-trainval",
        splits: Mapping[str, str] = DEFAULT_SPLITS,
        history_steps: int = 4,
        future_steps: int = 12,
        dt: float = KEYFRAME_DT,
        lane_resolution: float = 1.0,
        lane_radius: float = 80.0,
        stop_line_types: Sequence[str] = DEFAULT_STOP_LINE_TYPES,
        category_types: Mapping[str, str] = DEFAULT_CATEGORY_TYPES,
    ):
        import_devkit()
        self.root = Path(root).expanduser().resolve()
        if not self.root.is_dir():
            raise ValueError(f"root: nuScenes root {self.root} is not a folder")
        self.version = str(version)
        tables = self.root / self.version
        if not tables.is_dir():
            raise ValueError(f"version: no table folder {tables}")
        missing = [f"{t}.json" for t in TABLES if not (tables / f"{t}.json").is_file()]
        if missing:
            raise ValueError(f"version: {tables} lacks the tables {missing}")
        if not (self.root / PREDICTION_SCENES).is_file():
            raise ValueError(
                f"root: {self.root / PREDICTION_SCENES} (the prediction challenge split) is "
                "missing; it comes with the map expansion download"
            )
        self.challenge_splits = dict(splits)
        if not self.challenge_splits:
            raise ValueError("splits must name at least one split")
        for ours, challenge in self.challenge_splits.items():
            if ours not in ("train", "val", "test") or challenge not in CHALLENGE_SPLITS:
                raise ValueError(
                    f"splits: {ours}: {challenge} is not <train|val|test>: "
                    f"<one of {', '.join(CHALLENGE_SPLITS)}>"
                )
        if len(set(self.challenge_splits.values())) < len(self.challenge_splits):
            raise ValueError(f"splits: a challenge split is used twice: {splits}")
        if abs(dt - KEYFRAME_DT) > 1e-9:
            raise ValueError(
                f"dt must be {KEYFRAME_DT} s (the nuScenes keyframe spacing), got {dt}"
            )
        self.history_steps = _check_steps(history_steps, "history_steps")
        self.future_steps = _check_steps(future_steps, "future_steps")
        self.history_seconds = self.history_steps * KEYFRAME_DT
        self.future_seconds = self.future_steps * KEYFRAME_DT
        self.lane_resolution = float(lane_resolution)
        self.lane_radius = float(lane_radius)
        for key in ("lane_resolution", "lane_radius"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a positive number of metres")
        self.stop_line_types = tuple(stop_line_types)
        unknown = [t for t in self.stop_line_types if t not in STOP_LINE_TYPES]
        if unknown:
            raise ValueError(
                f"stop_line_types: unknown {unknown}, expected some of {list(STOP_LINE_TYPES)}"
            )
        self.category_types = {str(k): str(v) for k, v in category_types.items()}
        if not self.category_types or any(not v for v in self.category_types.values()):
            raise ValueError("category_types must map category prefixes to non-empty types")

    @property
    def num_steps(self) -> int:
        """Steps of every scenario: history, the current step and the future."""
        return self.history_steps + 1 + self.future_steps

    def files(self) -> list[Path]:
        """Every table, map expansion and the split file."""
        files = [self.root / self.version / f"{t}.json" for t in TABLES]
        return (
            files
            + sorted((self.root / MAP_FOLDER).glob("*.json"))
            + [self.root / PREDICTION_SCENES]
        )

    def cache_key(self) -> str:
        """The options and the resolved root, as JSON."""
        return json.dumps(
            {
                "converter": CONVERTER_VERSION,
                "root": str(self.root),
                "version": self.version,
                "splits": self.challenge_splits,
                "history_steps": self.history_steps,
                "future_steps": self.future_steps,
                "lane_resolution": self.lane_resolution,
                "lane_radius": self.lane_radius,
                "stop_line_types": self.stop_line_types,
                "category_types": self.category_types,
            },
            sort_keys=True,
        )

    def _table(self, name: str) -> Path:
        """The file of table ``name``."""
        return self.root / self.version / f"{name}.json"

    def _index(self) -> ChallengeIndex:
        return challenge_index(
            str(self.root), self.version, tuple(sorted(self.challenge_splits.items()))
        )

    def records(self) -> list[str]:
        """Sorted names of the scenes with challenge samples in the configured splits."""
        return sorted(self._index().samples)

    def splits(self) -> dict[str, list[str]]:
        """Our split -> scene names (the scenarios' ``log_id``), as the challenge splits say."""
        return dict(self._index().scenes)

    def scored_tracks(self, split: str | None) -> dict[str, dict[str, str]]:
        """Scenario id (``"<scene name>-<sample token>"``) -> instance token -> ``"scored"``:
        the instances the prediction challenge scores in every challenge sample of ``split``
        (``"train"``, ``"val"``, ``"test"``; None: every split), from its split file.

        Raises:
            ValueError: an unknown split.
        """
        index = self._index()
        if split is not None and split not in index.scenes:
            raise ValueError(f"split must be one of {sorted(index.scenes)} or None")
        scenes = sorted(index.samples) if split is None else index.scenes[split]
        return {
            f"{scene}-{sample}": dict.fromkeys(sorted(instances), "scored")
            for scene in scenes
            for sample, instances in sorted(index.samples[scene].items())
        }

    def drivable_area(self) -> NuScenesDrivableArea:
        """The maps' drivable area, for the ``off_road_rate`` of ``metrics=nuscenes``."""
        return NuScenesDrivableArea(self.root, self.version)

    def agent_type(self, category: str) -> str | None:
        """Track type of a category name (longest matching dotted prefix), or None."""
        matches = [
            prefix
            for prefix in self.category_types
            if category == prefix or category.startswith(prefix + ".")
        ]
        return self.category_types[max(matches, key=len)] if matches else None

    def load(self, record: str) -> Iterator[Scenario | tuple[str, str]]:
        """Scenarios of the challenge samples of scene ``record``, in time order; ``(name,
        reason)`` for the scene (no map) or a sample that cannot be converted."""
        challenge = self._index().samples.get(record)
        if challenge is None:
            yield record, "not a scene with challenge samples in the configured splits"
            return
        try:
            nusc, helper = open_dataset(str(self.root), self.version)
            grid, location = self._scene_grid(nusc, record)
        except RecordError as error:
            yield record, str(error)
            return
        map_file = self.root / MAP_FOLDER / f"{location}.json"
        if not map_file.is_file():
            yield record, f"map file {map_file} missing (log location {location!r})"
            return
        try:
            graph = load_map_graph(
                str(self.root), location, self.lane_resolution, self.stop_line_types
            )
        except Exception as error:  # any unreadable map skips only its own scenes
            yield record, f"map file {map_file}: {type(error).__name__}: {error}"
            return
        for sample in sorted(challenge, key=lambda token: grid.index.get(token, -1)):
            name = f"{record}-{sample}"
            try:
                yield self._scenario(nusc, helper, graph, grid, sample, challenge[sample])
            except (RecordError, ScenarioError) as error:
                yield name, str(error)

    def _scene_grid(self, nusc: Any, scene_name: str) -> tuple[_SceneGrid, str]:
        """The keyframes of a scene and its log location."""
        with reading("scene"):
            scene = next((s for s in nusc.scene if s["name"] == scene_name), None)
            if scene is None:
                raise RecordError(f"scene: no scene named {scene_name!r}")
            token = scene["first_sample_token"]
        samples, stamps = [], []
        with reading("sample"):
            while token:
                sample = nusc.get("sample", token)
                samples.append(token)
                stamps.append(int(sample["timestamp"]))
                token = sample["next"]
        with reading("log"):
            location = nusc.get("log", scene["log_token"])["location"]
        for k in range(1, len(stamps)):
            if stamps[k] <= stamps[k - 1]:
                raise RecordError(
                    f"{self._table('sample')}: field timestamp: keyframe {samples[k]} of scene "
                    f"{scene_name} is not later than the one before it ({stamps[k]} <= "
                    f"{stamps[k - 1]} us)"
                )
        index = {token: i for i, token in enumerate(samples)}
        times = 1e-6 * np.asarray(stamps, dtype=float)
        return _SceneGrid(scene_name, samples, index, times), location

    def _scenario(
        self,
        nusc: Any,
        helper: Any,
        graph: MapGraph,
        grid: _SceneGrid,
        sample: str,
        to_predict: frozenset[str],
    ) -> Scenario:
        now = grid.index.get(sample)
        if now is None:
            raise RecordError(f"sample: challenge sample {sample} is not a keyframe of the scene")
        offsets = np.arange(self.num_steps) - self.history_steps
        steps = now + offsets
        inside = (steps >= 0) & (steps < len(grid.samples))
        times = np.where(
            inside,
            grid.times[np.clip(steps, 0, len(grid.samples) - 1)],
            grid.times[now] + KEYFRAME_DT * offsets,
        )
        tracks = []
        with reading("sample_annotation"):
            annotations = helper.get_annotations_for_sample(sample)
        for annotation in annotations:
            with reading("instance / category"):
                category = annotation["category_name"]
                agent_type = self.agent_type(category)
            if agent_type is None and annotation["instance_token"] in to_predict:
                agent_type = category  # the challenge scores it whatever its category
            if agent_type is not None:
                tracks.append(
                    self._track(nusc, helper, grid, annotation, now, times, agent_type, to_predict)
                )
        if not tracks:
            raise RecordError("sample_annotation: no annotated agent of a mapped category")
        current = np.stack([t.position[self.history_steps] for t in tracks])
        lanes, controls = graph.scene(current, self.lane_radius)
        return Scenario(
            id=f"{grid.name}-{sample}",
            log_id=grid.name,
            dt=KEYFRAME_DT,
            current_index=self.history_steps,
            lanes=lanes,
            tracks=tracks,
            traffic_controls=controls,
            repairs=graph.repairs,
        )

    def _track(
        self,
        nusc: Any,
        helper: Any,
        grid: _SceneGrid,
        annotation: dict,
        now: int,
        times: np.ndarray,
        agent_type: str,
        to_predict: frozenset[str],
    ) -> Track:
        """One agent on the grid around keyframe ``now``; ``times`` ``[T]`` are the grid's
        keyframe timestamps (s)."""
        h, num_steps = self.history_steps, self.num_steps
        position = np.zeros((num_steps, 2))
        heading = np.zeros(num_steps)
        valid = np.zeros(num_steps, dtype=bool)
        with reading("sample_annotation"):
            instance, sample = annotation["instance_token"], annotation["sample_token"]
            past = helper.get_past_for_agent(
                instance, sample, self.history_seconds, in_agent_frame=False, just_xy=False
            )
            future = helper.get_future_for_agent(
                instance, sample, self.future_seconds, in_agent_frame=False, just_xy=False
            )
            for record in [*past, annotation, *future]:
                step = grid.index[record["sample_token"]] - now + h
                if 0 <= step < num_steps:
                    pose = {
                        k: np.asarray(record[k], dtype=float) for k in ("translation", "rotation")
                    }
                    for name, values in pose.items():
                        if not np.all(np.isfinite(values)):
                            raise RecordError(
                                f"{self._table('sample_annotation')}: record {record['token']}: "
                                f"field {name}: non-finite value(s) {values.tolist()}"
                            )
                    position[step] = pose["translation"][:2]
                    heading[step] = quaternion_yaw(pose["rotation"])
                    valid[step] = True
            velocity = finite_difference_velocity(position, valid, times, h)
            speed = helper.get_velocity_for_agent(instance, sample)
            velocity[h] = 0.0
            if np.isfinite(speed):
                previous = nusc.get("sample_annotation", annotation["prev"])
                displacement = position[h] - np.asarray(previous["translation"], dtype=float)[:2]
                distance = np.linalg.norm(displacement)
                if distance > 0:
                    velocity[h] = speed * displacement / distance
        return Track(
            id=instance,
            type=agent_type,
            position=position,
            heading=heading,
            velocity=velocity,
            valid=valid,
            predict=instance in to_predict,
        )
