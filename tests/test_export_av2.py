"""The synthetic town exported as an Argoverse 2 motion-forecasting dataset and read back."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

pytest.importorskip("av2.datasets.motion_forecasting.scenario_serialization")

from av2.datasets.motion_forecasting.data_schema import TrackCategory  # noqa: E402
from av2.datasets.motion_forecasting.scenario_serialization import (  # noqa: E402
    load_argoverse_scenario_parquet,
    serialize_argoverse_scenario_parquet,
)
from av2.map.map_api import ArgoverseStaticMap  # noqa: E402

from ptnet.data.scenario import Scenario  # noqa: E402
from ptnet.data.sources.av2.motion import Av2MotionSource  # noqa: E402
from ptnet.data.sources.synthetic import SyntheticTownConfig, generate_scenarios  # noqa: E402
from ptnet.data.sources.synthetic.export_av2 import (  # noqa: E402
    MANIFEST,
    export_town,
    main,
    parse_settings,
)
from ptnet.data.sources.synthetic.export_av2_map import LANE_ID_BASE  # noqa: E402
from ptnet.data.sources.synthetic.export_av2_scenarios import (  # noqa: E402
    SCORED_RADIUS,
    av2_town_config,
    focal_candidates,
    track_categories,
)
from ptnet.data.sources.synthetic.export_av2_splits import (  # noqa: E402
    LogAssignment,
    assign_logs,
    split_targets,
)
from tests.test_av2 import MOTION_ID, samples_root  # noqa: E402, F401 (a fixture)

# ruff: noqa: F811 (the imported fixture is a parameter of the tests)

SMALL_TOWN = replace(
    SyntheticTownConfig(),
    grid_x=2,
    grid_y=3,
    towns=2,
    vehicles_per_log=8,
    parked_per_log=1,
    log_duration=22.0,
    window_stride=11.0,
)
"""Two small towns, 22 s logs: two disjoint 11 s windows per log."""
SMALL_SETTINGS = [
    "grid_x=2",
    "grid_y=3",
    "towns=2",
    "vehicles_per_log=8",
    "parked_per_log=1",
    "log_duration=22",
]
"""SMALL_TOWN as command-line settings (window_stride is the exporter's default, 11 s)."""
SEED = 3
SPLIT_FOLDERS = {"train": "train", "val": "val", "test": "test"}


def _distance(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """``[N]`` metres from ``points`` ``[N, 2]`` to the polyline ``line`` ``[M, 2]``."""
    start, step = line[:-1], np.diff(line, axis=0)
    length2 = np.maximum((step**2).sum(1), 1e-12)  # chained segments repeat their joints
    along = np.einsum("nmk,mk->nm", points[:, None] - start, step) / length2
    nearest = start + np.clip(along, 0, 1)[..., None] * step
    return np.linalg.norm(points[:, None] - nearest, axis=-1).min(1)


def _load(root: Path, splits: dict[str, str]) -> dict[str, Scenario]:
    source = Av2MotionSource(root, splits=splits)
    loaded = {}
    for record in source.records():
        (item,) = source.load(record)
        assert isinstance(item, Scenario), item
        loaded[f"{record.split('/')[0]}/{item.id}"] = item
    return loaded


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict:
    """Ten scenarios of the small town (seed 3, futures withheld), the manifest, the town
    scenarios by id and the scenarios read back through :class:`Av2MotionSource`."""
    root = tmp_path_factory.mktemp("av2_town")
    written = export_town(root, 10, seed=SEED, config=SMALL_TOWN)
    logs = max(e.log for e in written) + 1
    town = {s.id: s for s in generate_scenarios(av2_town_config(SMALL_TOWN, logs), SEED)}
    loaded = _load(root, SPLIT_FOLDERS)
    loaded |= _load(root, {"train": "test_full", "val": "test_full", "test": "test_full"})
    return {
        "root": root,
        "written": written,
        "manifest": json.loads((root / MANIFEST).read_text()),
        "town": town,
        "loaded": loaded,
    }


def _full(item) -> str:
    """The loaded key of the 110-step version of an exported scenario."""
    folder = "test_full" if item.split == "test" else item.split
    return f"{folder}/{item.scenario_id}"


def test_tracks_read_back_as_the_town_wrote_them(exported):
    for item in exported["written"]:
        town = exported["town"][item.town_scenario_id]
        loaded = exported["loaded"][_full(item)]
        assert loaded.num_steps == 110 and loaded.current_index == 49 and loaded.dt == 0.1
        by_id = {track.id: track for track in loaded.tracks}
        assert sorted(by_id) == sorted(track.id for track in town.tracks)
        for track in town.tracks:
            back = by_id[track.id]
            np.testing.assert_array_equal(back.valid, track.valid)
            for name in ("position", "heading", "velocity"):
                np.testing.assert_array_equal(
                    getattr(back, name)[back.valid].astype(np.float32),
                    getattr(track, name)[track.valid].astype(np.float32),
                )
            assert back.type == "vehicle"


def test_focal_and_predict_flags_follow_the_categories(exported):
    for item in exported["written"]:
        town = exported["town"][item.town_scenario_id]
        loaded = exported["loaded"][_full(item)]
        focal = next(t for t in town.tracks if t.id == item.focal_track_id)
        flags = {t.id: (t.focal, t.predict) for t in loaded.tracks}
        assert [i for i, (is_focal, _) in flags.items() if is_focal] == [item.focal_track_id]
        assert np.linalg.norm(focal.position[49:] - focal.position[49], axis=1).max() >= 1.0
        for track in town.tracks:
            gap = np.linalg.norm(track.position - focal.position, axis=1).max()
            scored = track.valid.all() and gap <= SCORED_RADIUS
            assert flags[track.id][1] == (track.id == focal.id or scored)


def test_some_tracks_are_scored_and_some_unscored(exported):
    """The category rule is not vacuous on the town: both kinds occur."""
    predicted = [t.predict for s in exported["loaded"].values() for t in s.tracks if not t.focal]
    assert 0 < sum(predicted) < len(predicted)


def test_every_parquet_reads_with_av2_and_has_one_focal_track(exported):
    root = exported["root"]
    parquets = sorted(root.glob("*/*/scenario_*.parquet"))
    assert len(parquets) == 10 + sum(e.split == "test" for e in exported["written"])
    for path in parquets:
        scenario = load_argoverse_scenario_parquet(path)
        assert scenario.scenario_id == path.parent.name
        assert scenario.city_name == "ptnet_town"
        focal = [t for t in scenario.tracks if t.category == TrackCategory.FOCAL_TRACK]
        assert [t.track_id for t in focal] == [scenario.focal_track_id]
        assert np.allclose(np.diff(scenario.timestamps_ns), 1e8)
        steps = len(scenario.timestamps_ns)
        assert len(focal[0].object_states) == steps
        assert all(
            s.observed == (s.timestep < 50) for t in scenario.tracks for s in t.object_states
        )


def test_scenario_ids_are_unique_and_name_seed_log_and_window(exported):
    ids = [e.scenario_id for e in exported["written"]]
    assert len(set(ids)) == len(ids)
    for item in exported["written"]:
        assert item.scenario_id == f"town{item.town}-s{SEED}-log{item.log:04d}-step{item.start:03d}"


def test_withheld_test_split_holds_the_observed_steps_of_the_full_one(exported):
    root = exported["root"]
    tests = [e for e in exported["written"] if e.split == "test"]
    assert tests
    for item in tests:
        name = f"{item.scenario_id}/scenario_{item.scenario_id}.parquet"
        observed = load_argoverse_scenario_parquet(root / "test" / name)
        full = load_argoverse_scenario_parquet(root / "test_full" / name)
        assert len(observed.timestamps_ns) == 50 and len(full.timestamps_ns) == 110
        np.testing.assert_array_equal(observed.timestamps_ns, full.timestamps_ns[:50])
        assert observed.focal_track_id == full.focal_track_id
        full_tracks = {t.track_id: t for t in full.tracks}
        for track in observed.tracks:
            assert track.category == full_tracks[track.track_id].category
            assert track.object_states == full_tracks[track.track_id].object_states[:50]
        loaded = exported["loaded"][f"test/{item.scenario_id}"]
        assert loaded.num_steps == 50
        back = exported["loaded"][f"test_full/{item.scenario_id}"]
        for short, long in zip(loaded.tracks, back.tracks, strict=True):
            np.testing.assert_array_equal(short.position, long.position[:50])


def test_every_map_reads_with_from_json(exported):
    maps = sorted(exported["root"].glob("*/*/log_map_archive_*.json"))
    assert len(maps) == len(list(exported["root"].glob("*/*/scenario_*.parquet")))
    for path in maps:
        static_map = ArgoverseStaticMap.from_json(path)
        town = path.parent.name.split("-")[0]
        segments = exported["manifest"]["lane_segments"][town]
        assert len(static_map.vector_lane_segments) == sum(len(s) for s in segments.values())
        assert static_map.vector_drivable_areas
        assert all(s.lane_type.value == "VEHICLE" for s in static_map.vector_lane_segments.values())


def _lanes_by_town(exported) -> dict[str, tuple[Scenario, Scenario]]:
    """Per town: a town scenario and the same one read back."""
    pairs = {}
    for item in exported["written"]:
        pairs.setdefault(
            f"town{item.town}",
            (exported["town"][item.town_scenario_id], exported["loaded"][_full(item)]),
        )
    return pairs


def test_lane_centrelines_round_trip_within_one_centimetre(exported):
    for town_key, (town, loaded) in _lanes_by_town(exported).items():
        assert loaded.repairs == ()
        segments = exported["manifest"]["lane_segments"][town_key]
        assert sum(len(ids) for ids in segments.values()) == len(loaded.lanes)
        for lane_id, lane in town.lanes.items():
            chain = [loaded.lanes[str(i)] for i in segments[lane_id]]
            exported_line = np.concatenate([c.centerline for c in chain])
            assert _distance(lane.centerline, exported_line).max() < 0.01, lane_id
            for segment in chain:
                assert _distance(segment.centerline, lane.centerline).max() < 0.01, lane_id
                assert segment.in_intersection == lane.in_intersection
            straight = _distance(lane.centerline, lane.centerline[[0, -1]]).max() < 1e-3
            assert len(chain) == 1 or not straight, f"{lane_id}: straight but cut"
        assert max(len(ids) for ids in segments.values()) > 1, "no lane needed cutting"


def test_successors_and_neighbours_survive_the_segment_chains(exported):
    for town_key, (town, loaded) in _lanes_by_town(exported).items():
        segments = exported["manifest"]["lane_segments"][town_key]
        for lane_id, lane in town.lanes.items():
            ids = [str(i) for i in segments[lane_id]]
            assert all(
                i // LANE_ID_BASE == list(town.lanes).index(lane_id) + 1 for i in map(int, ids)
            )
            for here, after in zip(ids[:-1], ids[1:], strict=True):
                assert loaded.lanes[here].successors == (after,)
                assert loaded.lanes[after].predecessors == (here,)
            assert sorted(loaded.lanes[ids[-1]].successors) == sorted(
                str(segments[s][0]) for s in lane.successors
            )
            assert sorted(loaded.lanes[ids[0]].predecessors) == sorted(
                str(segments[p][-1]) for p in lane.predecessors
            )
            for side in ("left_neighbours", "right_neighbours"):
                for s, segment_id in enumerate(ids):
                    expected = tuple(str(segments[n][s]) for n in getattr(lane, side))
                    assert getattr(loaded.lanes[segment_id], side) == expected


def test_track_categories_on_hand_built_tracks():
    """Focal at the origin moving along x; a track 29 m beside it is scored, one that is 31 m
    away at one step unscored, one missing a step a fragment."""
    steps = 110
    focal = np.stack([np.linspace(0, 50, steps), np.zeros(steps)], axis=1)
    near = focal + [0.0, 29.0]
    far = near.copy()
    far[80, 1] = 31.0
    position = np.stack([focal, near, far, near])
    valid = np.ones((4, steps), bool)
    valid[3, 109] = False
    categories = track_categories(position, valid, focal=0)
    assert categories == [
        TrackCategory.FOCAL_TRACK,
        TrackCategory.SCORED_TRACK,
        TrackCategory.UNSCORED_TRACK,
        TrackCategory.TRACK_FRAGMENT,
    ]


def test_assign_logs_fills_each_split_exactly_with_whole_logs_first():
    targets = {"train": 16, "val": 2, "test": 2}
    assert assign_logs([2] * 11, targets) == (
        [("train", 2), ("val", 2), ("test", 2)] + [("train", 2)] * 7 + [("", 0)]
    )
    assert assign_logs([3, 0, 3, 3], {"train": 4, "val": 1, "test": 1}) == [
        ("train", 3),
        ("", 0),
        ("val", 1),
        ("test", 1),
    ]


def test_command_line_splits_twenty_scenarios_by_log(tmp_path, capsys):
    out = tmp_path / "town"
    main([f"out={out}", "scenarios=20", "seed=1", "withhold_test_futures=false", *SMALL_SETTINGS])
    assert "20 scenarios (train 16, val 2, test 2)" in capsys.readouterr().out
    assert not (out / "test_full").exists()
    logs_of = {}
    for split in ("train", "val", "test"):
        parquets = sorted((out / split).glob("*/scenario_*.parquet"))
        assert len(parquets) == {"train": 16, "val": 2, "test": 2}[split]
        scenarios = [load_argoverse_scenario_parquet(p) for p in parquets]
        assert all(len(s.timestamps_ns) == 110 for s in scenarios)
        logs_of[split] = {s.slice_id for s in scenarios}
    assert not logs_of["train"] & logs_of["val"]
    assert not logs_of["train"] & logs_of["test"]
    assert not logs_of["val"] & logs_of["test"]


def test_settings_parse_town_fields_and_name_bad_ones():
    options, config = parse_settings(
        ["out=x", "scenarios=5", "val=0.2", "withhold_test_futures=false", "block_size=50,70"]
    )
    assert options == {"out": "x", "num_scenarios": 5, "val": 0.2, "withhold_test_futures": False}
    options, _ = parse_settings(["out=x", "scenarios=5", "workers=2", "chunk_logs=4"])
    assert options["workers"] == 2 and options["chunk_logs"] == 4
    assert config.block_size == (50.0, 70.0) and config.window_stride == 11.0
    with pytest.raises(ValueError, match="did you mean vehicles_per_log"):
        parse_settings(["out=x", "scenarios=5", "vehicle_per_log=3"])
    with pytest.raises(ValueError, match="history_steps: set by the exporter"):
        parse_settings(["out=x", "scenarios=5", "history_steps=20"])
    with pytest.raises(ValueError, match="missing setting"):
        parse_settings(["out=x"])
    with pytest.raises(ValueError, match="grid_x=two: expected int"):
        parse_settings(["out=x", "scenarios=5", "grid_x=two"])


def test_export_refuses_a_folder_that_is_not_empty(tmp_path):
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        export_town(tmp_path, 2, config=SMALL_TOWN)


def test_export_refuses_fewer_than_one_worker_or_log_per_chunk(tmp_path):
    with pytest.raises(ValueError, match="workers must be a worker count >= 1"):
        export_town(tmp_path, 2, config=SMALL_TOWN, workers=0)
    with pytest.raises(ValueError, match="chunk_logs must be a log count >= 1"):
        export_town(tmp_path, 2, config=SMALL_TOWN, chunk_logs=0)


def _same_scenarios(chunked: list[Scenario], whole: list[Scenario]) -> None:
    assert [s.id for s in chunked] == [s.id for s in whole]
    for part, all_at_once in zip(chunked, whole, strict=True):
        assert part.log_id == all_at_once.log_id
        assert list(part.lanes) == list(all_at_once.lanes)
        for lane_id, lane in part.lanes.items():
            np.testing.assert_array_equal(lane.centerline, all_at_once.lanes[lane_id].centerline)
        assert [t.id for t in part.tracks] == [t.id for t in all_at_once.tracks]
        for track, other in zip(part.tracks, all_at_once.tracks, strict=True):
            for name in ("position", "heading", "velocity", "valid"):
                np.testing.assert_array_equal(getattr(track, name), getattr(other, name))


def test_logs_generated_in_chunks_equal_the_logs_generated_at_once():
    config = replace(SMALL_TOWN, num_logs=5)
    whole = generate_scenarios(config, SEED)
    chunks = [range(0, 2), range(2, 3), range(3, 5)]
    _same_scenarios([s for logs in chunks for s in generate_scenarios(config, SEED, logs)], whole)
    _same_scenarios(generate_scenarios(config, SEED, [4]), whole[-2:])
    with pytest.raises(ValueError, match=r"logs \[5\] are outside range\(5\)"):
        generate_scenarios(config, SEED, [3, 5])
    with pytest.raises(ValueError, match="distinct"):
        generate_scenarios(config, SEED, [1, 1])


def _all_at_once(config: SyntheticTownConfig, seed: int, num_scenarios: int):
    """``num_logs`` and the ``(scenario id, split, focal track id)`` of each window as the
    exporter chose them before it went chunk by chunk: all logs generated at once, their number
    doubled until :func:`assign_logs` fills the splits."""
    targets = split_targets(num_scenarios, 0.1, 0.1)
    num_logs = -(-num_scenarios // len(av2_town_config(config, 1).window_starts)) + 3
    while True:
        town_config = av2_town_config(config, num_logs)
        starts = town_config.window_starts.tolist()
        usable: list[list] = [[] for _ in range(num_logs)]
        for i, scenario in enumerate(generate_scenarios(town_config, seed)):
            log, window = divmod(i, len(starts))
            tracks = scenario.tracks
            candidates = np.flatnonzero(
                focal_candidates(
                    np.stack([t.position for t in tracks]),
                    np.stack([t.valid for t in tracks]),
                    np.array([t.type == "vehicle" for t in tracks]),
                    scenario.current_index,
                )
            )
            if len(candidates):
                rng = np.random.default_rng([seed, log, starts[window]])
                focal = tracks[int(rng.choice(candidates))].id
                usable[log].append((starts[window], focal))
        taken = assign_logs([len(windows) for windows in usable], targets)
        if sum(count for _, count in taken) == num_scenarios:
            break
        num_logs *= 2
    chosen = [
        (f"town{log % config.towns}-s{seed}-log{log:04d}-step{start:03d}", split, focal)
        for log, (split, count) in enumerate(taken)
        for start, focal in usable[log][:count]
    ]
    return num_logs, chosen


def _files(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` by its relative path."""
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_export_in_chunks_of_two_logs_chooses_as_all_logs_at_once(exported, tmp_path):
    """Chunks of two logs write the windows, splits and focal tracks the exporter chose with
    all logs in memory, and the same files as one chunk (the fixture's: its first chunk holds
    the 8 logs the splits need)."""
    written = export_town(tmp_path, 10, seed=SEED, config=SMALL_TOWN, chunk_logs=2)
    num_logs, chosen = _all_at_once(SMALL_TOWN, SEED, 10)
    assert [(e.scenario_id, e.split, e.focal_track_id) for e in written] == chosen
    assert {e.split for e in written} == {"train", "val", "test"}
    manifest = json.loads((tmp_path / MANIFEST).read_text())
    assert manifest["town_config"]["num_logs"] == num_logs
    assert written == exported["written"]
    assert _files(tmp_path) == _files(exported["root"])


def test_two_workers_write_the_files_of_one(exported, tmp_path):
    written = export_town(tmp_path, 10, seed=SEED, config=SMALL_TOWN, workers=2, chunk_logs=2)
    assert written == exported["written"]
    assert _files(tmp_path) == _files(exported["root"])


def test_a_failing_worker_fails_the_export_with_its_error(tmp_path):
    """Turns too tight for the town fail while the workers build it (the configuration itself
    is valid)."""
    tight = replace(SMALL_TOWN, right_turn_radius=(1.0, 1.0))
    with pytest.raises(ValueError, match=r"turn radius 1\.00 m") as caught:
        export_town(tmp_path, 4, config=tight, workers=2, chunk_logs=1)
    assert "in export worker" in str(caught.value.__cause__)


def test_log_assignment_streams_assign_logs_and_doubles_num_logs():
    targets = {"train": 8, "val": 1, "test": 1}
    assignment = LogAssignment(targets, first_logs=3)
    taken = assignment.take(range(0, 4), [2, 2, 2, 2]) + assignment.take(range(4, 8), [2] * 4)
    assert taken == assign_logs([2] * 8, targets)
    assert assignment.full and assignment.num_logs == 6  # log 5 fills the splits: 3 -> 6
    empty = LogAssignment(targets, first_logs=3)
    empty.take(range(0, 2), [0, 0])
    with pytest.raises(ValueError, match="no window of 3 logs"):
        empty.take(range(2, 4), [0, 2])


def test_parquets_are_the_schema_values_and_bytes_av2s_serializer_writes(exported, tmp_path):
    """Each parquet read with av2's loader and written again with av2's serializer has the same
    Arrow schema (names, order, types, nullability, and the pandas metadata too: both tables are
    written by the same pandas from a range index over the same rows), values and bytes; the
    timestamps are the float64 nanoseconds of the window's steps."""
    starts = {e.scenario_id: e.start for e in exported["written"]}
    for path in sorted(exported["root"].glob("*/*/scenario_*.parquet")):
        again = tmp_path / path.name
        serialize_argoverse_scenario_parquet(again, load_argoverse_scenario_parquet(path))
        assert pq.read_schema(path).equals(pq.read_schema(again), check_metadata=True), path
        table = pq.read_table(path)
        assert table.equals(pq.read_table(again)), path
        assert again.read_bytes() == path.read_bytes(), path
        start, steps = starts[path.parent.name], table["num_timestamps"][0].as_py()
        assert table.schema.field("start_timestamp").type == pa.float64()
        assert set(table["start_timestamp"].to_pylist()) == {start * 1e8}
        assert set(table["end_timestamp"].to_pylist()) == {(start + steps - 1) * 1e8}


def _string_as_narrow(field: pa.Field) -> tuple[str, pa.DataType]:
    """A field's name and type, ``large_string`` as ``string`` (pandas 3 writes ``str`` columns
    as ``large_string``; the real sample, by fastparquet under pandas 1.3, as ``string``)."""
    return field.name, pa.string() if field.type == pa.large_string() else field.type


def test_parquet_schema_is_the_one_av2s_serializer_writes_for_real_av2(
    exported, samples_root, tmp_path
):
    """The exported schema is the one av2's serializer writes for the real AV2 sample read with
    av2's loader (``map_id`` uint64, timestamps float64), less the pandas metadata (its range
    index counts the rows), and has the real file's names, order and types."""
    real = samples_root / "motion_forecasting/val" / MOTION_ID / f"scenario_{MOTION_ID}.parquet"
    again = tmp_path / real.name
    serialize_argoverse_scenario_parquet(again, load_argoverse_scenario_parquet(real))
    expected = pq.read_schema(again)
    real_fields = [_string_as_narrow(field) for field in pq.read_schema(real)]
    for path in sorted(exported["root"].glob("*/*/scenario_*.parquet")):
        schema = pq.read_schema(path)
        assert schema.equals(expected), (path, schema, expected)
        assert [_string_as_narrow(field) for field in schema] == real_fields, path


def _archive_fields(archive: dict) -> dict[str, set[str]]:
    """The JSON type names at each field path of a map archive, e.g.
    ``lane_segments.*.centerline[].x`` (``*`` any entry of a collection, ``[]`` any list item)."""
    found: dict[str, set[str]] = {}

    def walk(value: object, path: str) -> None:
        found.setdefault(path, set()).add(type(value).__name__)
        if isinstance(value, dict):
            for key, item in value.items():
                walk(item, f"{path}.{key}")
        elif isinstance(value, list):
            for item in value:
                walk(item, f"{path}[]")

    for name, collection in archive.items():
        found[name] = {type(collection).__name__}
        for entry in collection.values():
            walk(entry, f"{name}.*")
    return found


def test_map_archives_have_every_field_of_a_real_av2_archive_with_its_json_types(
    exported, samples_root
):
    """Every field path of the real motion-forecasting archive, at every level, is in each
    exported archive with types among the real ones (``left_neighbor_id``: int or null), except
    inside ``pedestrian_crossings``: the town has none, so the collection is empty."""
    real = samples_root / "motion_forecasting/val" / MOTION_ID / f"log_map_archive_{MOTION_ID}.json"
    expected = _archive_fields(json.loads(real.read_text()))
    crossing_fields = {path for path in expected if path.startswith("pedestrian_crossings.")}
    assert {"lane_segments.*.centerline[].z", "lane_segments.*.left_neighbor_id"} <= set(expected)
    for path in sorted(exported["root"].glob("*/*/log_map_archive_*.json")):
        archive = json.loads(path.read_text())
        assert archive["pedestrian_crossings"] == {}, path
        fields = _archive_fields(archive)
        assert set(fields) == set(expected) - crossing_fields, path
        for field, types in fields.items():
            assert types <= expected[field], (path, field, types, expected[field])
        assert ArgoverseStaticMap.from_json(path).vector_lane_segments, path
