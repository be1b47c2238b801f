"""The bad-input corpus: broken copies of real and fixture data, built as a long run builds them.

Every case breaks one record of a small dataset that also holds good records, then builds the
sample cache (``build_cache`` + ``load_cache``). Whatever the breakage, the build does not raise,
the good records keep their samples, and ``summary.txt`` says what became of the broken record:
a skip whose reason names the file and the field, or a counted drop. The expected lines are the
user's view of each bad input.

Datasets: the real AV2 motion scenario twice (the second copy, :data:`BROKEN`, is the one
broken), the two real AV2 sensor logs (the first is broken) and the nuScenes fixture (one scene
or one map broken).
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ptnet.data.cache.build import build_cache
from ptnet.data.cache.load import load_cache
from ptnet.data.samples.builder import SampleBuilder
from ptnet.data.samples.config import SampleConfig
from ptnet.data.sources.av2.motion import Av2MotionSource
from ptnet.data.sources.av2.sensor import Av2SensorSource
from ptnet.data.sources.base import ScenarioSource
from tests.test_av2 import (  # noqa: F401  (samples_root is a fixture)
    ALL_VAL,
    DT,
    FUTURE,
    HISTORY,
    MOTION_ID,
    SENSOR_LOGS,
    _copy_tree,
    _truncate,
    samples_root,
)

BROKEN = "bad00000-0000-4000-8000-000000000000"
"""Scenario id of the motion copy that the motion cases break."""
FOCAL = "138951"
"""The motion scenario's focal track: the one actor that becomes a sample."""
LANE = 205119124
"""A vehicle lane segment of the motion map, the first in the file; 3 other vehicle lanes link
to it."""
GOOD_ACTORS = "actors seen: 116, kept: 1"
"""Start of the actors line when the broken motion copy loses its focal track (the good copy
keeps it); both copies drop 30 context tracks, 26 other types and the parked scored track."""
GOOD_PATHS = (
    "map-based paths: 3 (lane changes: 1, of them at junction exits: 0; entry paths of actors "
    "without a start lane: 0), "
    "capped: 0, degenerate dropped: 0"
)
"""Start of the paths line of the good motion copy alone."""
TRAIN, VAL, TEST = "scene-0301", "scene-0001", "scene-0003"
"""nuScenes fixture scenes; TEST is the one in singapore-onenorth, alone on its map."""


@dataclass
class Dataset:
    """A dataset on disk with one record to break.

    Attributes:
        make_source: the source, made after the files are broken.
        builder: sample building for its time grid.
        files: role -> file to break (for nuScenes: the tables and the singapore-onenorth
            map, which only TEST uses).
        record: the broken record's name in the summary.
        log: the broken record's log id.
        good: log ids of the good records.
        info: dataset-specific facts (nuScenes: the fixture's description).
    """

    make_source: Callable[[], ScenarioSource]
    builder: SampleBuilder
    files: dict[str, Path]
    record: str
    log: str
    good: set[str]
    info: dict | None = None


@pytest.fixture
def motion(samples_root, tmp_path) -> Dataset:  # noqa: F811
    root = _copy_tree(samples_root / "motion_forecasting", tmp_path / "motion").resolve()
    good, broken = root / "val" / MOTION_ID, root / "val" / BROKEN
    broken.mkdir()
    table = pd.read_parquet(good / f"scenario_{MOTION_ID}.parquet")
    table["scenario_id"] = BROKEN
    table.to_parquet(broken / f"scenario_{BROKEN}.parquet")
    shutil.copyfile(
        good / f"log_map_archive_{MOTION_ID}.json", broken / f"log_map_archive_{BROKEN}.json"
    )
    return Dataset(
        make_source=lambda: Av2MotionSource(root, splits=ALL_VAL),
        builder=SampleBuilder(SampleConfig(), HISTORY, FUTURE, DT),
        files={
            "parquet": broken / f"scenario_{BROKEN}.parquet",
            "map": broken / f"log_map_archive_{BROKEN}.json",
        },
        record=f"val/{BROKEN}",
        log=BROKEN,
        good={MOTION_ID},
    )


@pytest.fixture
def sensor(samples_root, tmp_path) -> Dataset:  # noqa: F811
    root = _copy_tree(samples_root / "sensor", tmp_path / "sensor").resolve()
    folder = root / "val" / SENSOR_LOGS[0]
    (archive,) = (folder / "map").glob("log_map_archive_*.json")
    return Dataset(
        make_source=lambda: Av2SensorSource(
            root, HISTORY, FUTURE, DT, window_stride=5.0, splits=ALL_VAL
        ),
        builder=SampleBuilder(SampleConfig(), HISTORY, FUTURE, DT),
        files={
            "annotations": folder / "annotations.feather",
            "poses": folder / "city_SE3_egovehicle.feather",
            "map": archive,
        },
        record=f"val/{SENSOR_LOGS[0]}",
        log=SENSOR_LOGS[0],
        good={SENSOR_LOGS[1]},
    )


@pytest.fixture
def nuscenes(tmp_path) -> Dataset:
    pytest.importorskip("nuscenes")
    from ptnet.data.sources.nuscenes.source import NuScenesSource
    from tests.nuscenes_fixture import write_nuscenes_fixture

    info = write_nuscenes_fixture(tmp_path / "nuscenes")
    root = Path(info["root"]).resolve()
    return Dataset(
        make_source=lambda: NuScenesSource(root, info["version"]),
        builder=SampleBuilder(SampleConfig(), history_steps=4, future_steps=12, dt=0.5),
        files={
            "sample": root / info["version"] / "sample.json",
            "sample_annotation": root / info["version"] / "sample_annotation.json",
            "map": Path(info["map_files"]["singapore-onenorth"]).resolve(),
        },
        record=TRAIN,
        log=TRAIN,
        good={VAL, TEST},
        info=info,
    )


# -- editing files ----------------------------------------------------------------------------


def _edit_parquet(path: Path, edit: Callable[[pd.DataFrame], pd.DataFrame]) -> None:
    edit(pd.read_parquet(path)).to_parquet(path)


def _edit_feather(path: Path, edit: Callable[[pd.DataFrame], pd.DataFrame]) -> None:
    edit(pd.read_feather(path)).reset_index(drop=True).to_feather(path)


def _edit_json(path: Path, edit: Callable[[object], None]) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))  # NaN and infinity as the JSON extensions Python reads


def _rows(table: pd.DataFrame, track: str, timestep: int | None = None) -> pd.Series:
    rows = table["track_id"] == track
    return rows if timestep is None else rows & (table["timestep"] == timestep)


Expected = tuple[list[str], set[str]]
"""Summary lines the user sees (an expected line ending in "..." is a prefix), and the log ids
that keep samples."""


# -- AV2 motion: the parquet ------------------------------------------------------------------


def motion_nan_position(d: Dataset) -> Expected:
    def edit(t):
        t.loc[_rows(t, FOCAL, 60), "position_y"] = np.nan
        return t

    _edit_parquet(d.files["parquet"], edit)
    reason = f"{d.files['parquet']}: track '{FOCAL}': field position: 1 non-finite value(s)"
    return [f"skipped {d.record}: {reason}"], d.good


def motion_infinite_heading(d: Dataset) -> Expected:
    def edit(t):
        t.loc[_rows(t, FOCAL, 60), "heading"] = np.inf
        return t

    _edit_parquet(d.files["parquet"], edit)
    reason = f"{d.files['parquet']}: track '{FOCAL}': field heading: 1 non-finite value(s)"
    return [f"skipped {d.record}: {reason}"], d.good


def motion_missing_step(d: Dataset) -> Expected:
    _edit_parquet(d.files["parquet"], lambda t: t[~_rows(t, FOCAL, 60)])
    return [
        f"{GOOD_ACTORS}, dropped incomplete_track: 1, dropped not_to_predict: 60, "
        "dropped other_type: 52, dropped parked: 2"
    ], d.good | {d.log}  # a gap in the future drops the track from training, not from evaluation


def motion_teleport_jump(d: Dataset) -> Expected:
    def edit(t):  # 30 m in one 0.1 s step from step 70 on
        t.loc[_rows(t, FOCAL) & (t["timestep"] >= 70), "position_x"] += 30.0
        return t

    _edit_parquet(d.files["parquet"], edit)
    return [
        f"{GOOD_ACTORS}, dropped not_to_predict: 60, dropped other_type: 52, dropped parked: 2, "
        "dropped teleport: 1"
    ], d.good | {d.log}  # the jump is in the future: the track is still evaluated


def motion_duplicate_timestep(d: Dataset) -> Expected:
    _edit_parquet(d.files["parquet"], lambda t: pd.concat([t, t[_rows(t, FOCAL, 60)]]))
    reason = (
        f"{d.files['parquet']}: track '{FOCAL}': field timestep must be distinct values in [0, 110)"
    )
    return [f"skipped {d.record}: {reason}"], d.good


def motion_truncated_parquet(d: Dataset) -> Expected:
    _truncate(d.files["parquet"])
    return [f"skipped {d.record}: {d.files['parquet']}: unreadable (..."], d.good


def motion_unreadable_parquet(d: Dataset) -> Expected:
    d.files["parquet"].write_bytes(b"this is no parquet file\n")
    return [f"skipped {d.record}: {d.files['parquet']}: unreadable (ArrowInvalid: ..."], d.good


def motion_actor_without_lane(d: Dataset) -> Expected:
    def edit(t):  # the same motion 1 km away from every lane
        t.loc[_rows(t, FOCAL), ["position_x", "position_y"]] += 1000.0
        return t

    _edit_parquet(d.files["parquet"], edit)
    paths = (
        f"{GOOD_PATHS}, actors with no lane nearby (map-free path only): 1, map-free labels: 1, ..."
    )
    return [paths], d.good | {d.log}


# -- AV2 motion: the map ----------------------------------------------------------------------


def motion_missing_map(d: Dataset) -> Expected:
    d.files["map"].unlink()
    return [f"skipped {d.record}: {d.files['map']}: file is missing"], d.good


def motion_truncated_map(d: Dataset) -> Expected:
    _truncate(d.files["map"])
    return [f"skipped {d.record}: {d.files['map']}: unreadable (JSONDecodeError: ..."], d.good


def motion_map_without_lanes(d: Dataset) -> Expected:
    _edit_json(d.files["map"], lambda m: m.update(lane_segments={}))
    paths = (
        f"{GOOD_PATHS}, actors with no lane nearby (map-free path only): 1, map-free labels: 1, ..."
    )
    return [paths, "map elements dropped by the converter: 12, unknown_lane_link: 12"], d.good | {
        d.log
    }


def _cut_boundaries(d: Dataset, points: int) -> Expected:
    """Keep the first ``points`` points of both boundaries of :data:`LANE`."""

    def edit(m):
        segment = m["lane_segments"][str(LANE)]
        for side in ("left_lane_boundary", "right_lane_boundary"):
            segment[side] = segment[side][:points]

    _edit_json(d.files["map"], edit)
    return [
        # the good copy's 12 links out of the archive, the broken one's 12 and 3 to LANE
        "map elements dropped by the converter: 28, degenerate_lane: 1, unknown_lane_link: 27",
        f"repaired {d.files['map']}: lane_segments [{LANE}]: fields left_lane_boundary/"
        "right_lane_boundary give a centerline of fewer than 2 distinct points; segments dropped",
        f"repaired {d.files['map']}: lane_segments: 15 link(s) to no lane segment of the "
        "archive (or a dropped one), removed: ...",
    ], d.good | {d.log}


def motion_one_point_centerline(d: Dataset) -> Expected:
    return _cut_boundaries(d, 1)


def motion_lane_without_points(d: Dataset) -> Expected:
    return _cut_boundaries(d, 0)  # av2 itself fails on it; the converter drops the lane


def motion_unknown_successor(d: Dataset) -> Expected:
    _edit_json(d.files["map"], lambda m: m["lane_segments"][str(LANE)]["successors"].append(999))
    return [
        "map elements dropped by the converter: 25, unknown_lane_link: 25",
        f"repaired {d.files['map']}: lane_segments: 13 link(s) to no lane segment of the "
        f"archive (or a dropped one), removed: {LANE}.successors -> 999, ...",
    ], d.good | {d.log}


# -- AV2 sensor -------------------------------------------------------------------------------


def sensor_truncated_annotations(d: Dataset) -> Expected:
    _truncate(d.files["annotations"])
    return [f"skipped {d.record}: {d.files['annotations']}: unreadable (..."], d.good


def sensor_unreadable_poses(d: Dataset) -> Expected:
    d.files["poses"].write_bytes(b"this is no feather file\n")
    return [f"skipped {d.record}: {d.files['poses']}: unreadable (..."], d.good


def sensor_nan_translation(d: Dataset) -> Expected:
    def edit(t):
        t.loc[0, "tx_m"] = np.nan
        return t

    _edit_feather(d.files["annotations"], edit)
    return [
        f"skipped {d.record}: {d.files['annotations']}: field tx_m: 1 non-finite value(s)"
    ], d.good


def sensor_duplicate_timestamp(d: Dataset) -> Expected:
    table = pd.read_feather(d.files["annotations"])
    first = table.iloc[0]
    _edit_feather(d.files["annotations"], lambda t: pd.concat([t, t.iloc[[0]]]))
    reason = (
        f"{d.files['annotations']}: fields track_uuid/timestamp_ns: 1 duplicate cuboid(s) of a "
        f"track in one sweep, first track {first['track_uuid']} at {first['timestamp_ns']}"
    )
    return [f"skipped {d.record}: {reason}"], d.good


def sensor_nan_ego_pose(d: Dataset) -> Expected:
    stamp = int(pd.read_feather(d.files["annotations"])["timestamp_ns"].min())

    def edit(t):
        t.loc[t["timestamp_ns"] == stamp, "ty_m"] = np.nan
        return t

    _edit_feather(d.files["poses"], edit)
    reason = (
        f"{d.files['poses']}: fields qw/qx/qy/qz/tx_m/ty_m/tz_m: non-finite ego pose at 1 "
        f"annotation timestamp(s), first {stamp}"
    )
    return [f"skipped {d.record}: {reason}"], d.good


# -- nuScenes ---------------------------------------------------------------------------------


def _annotation(d: Dataset, agent: str, keyframe: int):
    """``(records, record)``: the annotation table and the record of ``agent`` at ``keyframe``
    of the broken scene."""
    records = json.loads(d.files["sample_annotation"].read_text())
    instance = d.info["instances"][TRAIN][agent]
    sample = d.info["samples"][TRAIN][keyframe]
    record = next(
        r for r in records if r["instance_token"] == instance and r["sample_token"] == sample
    )
    return records, record


def _challenge_scenarios(d: Dataset) -> list[str]:
    from tests.nuscenes_fixture import CHALLENGE_KEYFRAMES

    return [f"{TRAIN}-{d.info['samples'][TRAIN][k]}" for k in CHALLENGE_KEYFRAMES]


def _bad_annotation(d: Dataset, field: str, index: int, value: float) -> Expected:
    records, record = _annotation(d, "turning_car", 10)  # in the window of every challenge sample
    record[field][index] = value
    d.files["sample_annotation"].write_text(json.dumps(records))
    reason = (
        f"{d.files['sample_annotation']}: record {record['token']}: field {field}: non-finite "
        f"value(s) {record[field]}"
    )
    return [f"skipped {name}: {reason}" for name in _challenge_scenarios(d)], d.good


def nuscenes_nan_translation(d: Dataset) -> Expected:
    return _bad_annotation(d, "translation", 0, math.nan)


def nuscenes_infinite_rotation(d: Dataset) -> Expected:
    return _bad_annotation(d, "rotation", 3, math.inf)


def nuscenes_duplicate_timestamp(d: Dataset) -> Expected:
    samples = d.info["samples"][TRAIN]
    stamps = {}

    def edit(records):
        by_token = {r["token"]: r for r in records}
        by_token[samples[6]]["timestamp"] = by_token[samples[5]]["timestamp"]
        stamps["5"] = by_token[samples[5]]["timestamp"]

    _edit_json(d.files["sample"], edit)
    reason = (
        f"{d.files['sample']}: field timestamp: keyframe {samples[6]} of scene {TRAIN} is not "
        f"later than the one before it ({stamps['5']} <= {stamps['5']} us)"
    )
    return [f"skipped {TRAIN}: {reason}"], d.good


def nuscenes_map_without_lanes(d: Dataset) -> Expected:
    _edit_json(d.files["map"], lambda m: m.update(lane=[], lane_connector=[]))
    # both moving cars of the 4 challenge samples of the scene on the emptied map
    paths = (
        "map-based paths: 32 (lane changes: 0, of them at junction exits: 0; entry paths of actors "
        "without a start lane: 0), "
        "capped: 0, degenerate dropped: 0, actors with "
        "no lane nearby (map-free path only): 8, map-free labels: 8, ..."
    )
    return [paths], d.good | {d.log}


def _lane(d: Dataset, name: str) -> str:
    return d.info["lanes"]["singapore-onenorth"][name]


def nuscenes_one_point_centerline(d: Dataset) -> Expected:
    def edit(m):
        x, y, _ = m["arcline_path_3"][_lane(d, "east_exit")][0]["start_pose"]
        m["arcline_path_3"][_lane(d, "east_exit")] = [
            {
                "start_pose": [x, y, 0.0],
                "end_pose": [x, y, 0.0],
                "shape": "LSL",
                "radius": 999.999,
                "segment_length": [0.0, 0.0, 0.0],
            }
        ]

    _edit_json(d.files["map"], edit)
    return [
        "map elements dropped by the converter: 2, degenerate_lane: 1, unknown_lane_link: 1",
        f"repaired {d.files['map']}: lane/lane_connector [{_lane(d, 'east_exit')}]: field "
        "arcline_path_3 gives no centerline of 2 distinct points; lanes dropped",
        f"repaired {d.files['map']}: connectivity: 1 link(s) to no usable lane, removed: "
        f"{_lane(d, 'straight_connector')}.outgoing -> {_lane(d, 'east_exit')}",
    ], d.good | {d.log}


def nuscenes_unknown_successor(d: Dataset) -> Expected:
    unknown = "ffffffff-ffff-4fff-8fff-ffffffffffff"
    _edit_json(
        d.files["map"],
        lambda m: m["connectivity"][_lane(d, "approach")]["outgoing"].append(unknown),
    )
    return [
        "map elements dropped by the converter: 1, unknown_lane_link: 1",
        f"repaired {d.files['map']}: connectivity: 1 link(s) to no usable lane, removed: "
        f"{_lane(d, 'approach')}.outgoing -> {unknown}",
    ], d.good | {d.log}


def nuscenes_truncated_map(d: Dataset) -> Expected:
    _truncate(d.files["map"])
    return [f"skipped {TEST}: map file {d.files['map']}: JSONDecodeError: ..."], {TRAIN, VAL}


CASES = [
    ("motion", motion_nan_position),
    ("motion", motion_infinite_heading),
    ("motion", motion_missing_step),
    ("motion", motion_teleport_jump),
    ("motion", motion_duplicate_timestep),
    ("motion", motion_truncated_parquet),
    ("motion", motion_unreadable_parquet),
    ("motion", motion_actor_without_lane),
    ("motion", motion_missing_map),
    ("motion", motion_truncated_map),
    ("motion", motion_map_without_lanes),
    ("motion", motion_one_point_centerline),
    ("motion", motion_lane_without_points),
    ("motion", motion_unknown_successor),
    ("sensor", sensor_truncated_annotations),
    ("sensor", sensor_unreadable_poses),
    ("sensor", sensor_nan_translation),
    ("sensor", sensor_duplicate_timestamp),
    ("sensor", sensor_nan_ego_pose),
    ("nuscenes", nuscenes_nan_translation),
    ("nuscenes", nuscenes_infinite_rotation),
    ("nuscenes", nuscenes_duplicate_timestamp),
    ("nuscenes", nuscenes_map_without_lanes),
    ("nuscenes", nuscenes_one_point_centerline),
    ("nuscenes", nuscenes_unknown_successor),
    ("nuscenes", nuscenes_truncated_map),
]


def _shows(line: str, expected: str) -> bool:
    """Whether summary ``line`` is ``expected``, or starts with it where it ends in "..."."""
    if expected.endswith("..."):
        return line.startswith(expected[:-3])
    return line == expected


@pytest.mark.parametrize(
    ("dataset", "corrupt"), [pytest.param(d, c, id=c.__name__) for d, c in CASES]
)
def test_bad_input_is_skipped_or_counted_and_named_in_the_summary(
    dataset, corrupt, request, tmp_path
):
    data: Dataset = request.getfixturevalue(dataset)
    expected, logs = corrupt(data)
    directory = tmp_path / "cache"
    build_cache(data.make_source(), data.builder, directory, records_per_shard=1, progress=False)
    samples = load_cache(directory)
    lines = (directory / "summary.txt").read_text().splitlines()
    assert lines == samples.summary.lines()
    missing = [e for e in expected if not any(_shows(line, e) for line in lines)]
    assert not missing, "\n".join(["not in the summary:", *missing, "--- summary:", *lines])
    assert set(samples.log_ids) == logs and logs & data.good
    assert set(samples.sample_logs()) == logs


def test_an_unreadable_nuscenes_table_stops_the_build_naming_the_file(nuscenes, tmp_path):
    _truncate(nuscenes.files["sample_annotation"])
    directory = tmp_path / "cache"
    build_cache(nuscenes.make_source(), nuscenes.builder, directory, progress=False)
    with pytest.raises(ValueError, match="preprocessing kept no sample") as raised:
        load_cache(directory)  # every scene reads the tables: no good record is left
    reason = f"{nuscenes.files['sample_annotation']}: unreadable (JSONDecodeError: "
    for scene in (TRAIN, VAL, TEST):
        assert f"skipped {scene}: {reason}" in str(raised.value)
