"""The nuScenes converter, end to end on a tiny dataset in the real formats (no devkit mocks)."""

from __future__ import annotations

import json
import math
import pickle
import sys

import numpy as np
import pytest

pytest.importorskip("nuscenes")

from ptnet.data.cache.folder import file_listing
from ptnet.data.geometry import from_frame, wrap_angle  # noqa: E402
from ptnet.data.samples.builder import SampleBuilder  # noqa: E402
from ptnet.data.samples.config import SampleConfig  # noqa: E402
from ptnet.data.scenario import STOP_LINE, STOP_SIGN, Scenario  # noqa: E402
from ptnet.data.sources.nuscenes.challenge import challenge_index  # noqa: E402
from ptnet.data.sources.nuscenes.devkit import open_dataset  # noqa: E402
from ptnet.data.sources.nuscenes.map_graph import load_map_graph  # noqa: E402
from ptnet.data.sources.nuscenes.source import NuScenesSource  # noqa: E402
from tests.nuscenes_fixture import (  # noqa: E402
    AGENTS,
    CHALLENGE_AGENTS,
    CHALLENGE_KEYFRAMES,
    LANE_HALF_WIDTH,
    _keyframe_time,
    write_nuscenes_fixture,
)

TRAIN, VAL, TEST = "scene-0301", "scene-0001", "scene-0003"
BOSTON = "boston-seaport"
POSES = {agent.name: agent.pose for agent in AGENTS}
ARC_MIDDLE = (160.0 + 10.0 * math.sin(math.pi / 4), 90.0 + 10.0 * math.cos(math.pi / 4))
"""Middle of the right-turn connector (radius 10 m about (160, 90))."""


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_nuscenes_fixture(tmp_path_factory.mktemp("nuscenes"))


@pytest.fixture(scope="module")
def source(dataset):
    return NuScenesSource(dataset["root"], dataset["version"])


def scenario_at(source: NuScenesSource, dataset: dict, scene: str, keyframe: int) -> Scenario:
    """The scenario of ``scene`` whose current step is keyframe ``keyframe``."""
    wanted = f"{scene}-{dataset['samples'][scene][keyframe]}"
    return next(s for s in source.load(scene) if s.id == wanted)


def track_of(scenario: Scenario, dataset: dict, agent: str):
    instance = dataset["instances"][scenario.log_id][agent]
    return next(t for t in scenario.tracks if t.id == instance)


def lane_name(dataset: dict, token: str, location: str = BOSTON) -> str:
    return {v: k for k, v in dataset["lanes"][location].items()}[token]


# -- the fixture ----------------------------------------------------------------------------------


def test_fixture_loads_through_the_real_devkit(dataset):
    from nuscenes.eval.prediction.splits import get_prediction_challenge_split
    from nuscenes.map_expansion.arcline_path_utils import discretize_lane
    from nuscenes.map_expansion.map_api import NuScenesMap
    from nuscenes.nuscenes import NuScenes
    from nuscenes.prediction import PredictHelper

    root = str(dataset["root"])
    nusc = NuScenes(dataset["version"], root, verbose=False)
    assert [s["name"] for s in nusc.scene] == [TRAIN, VAL, TEST]
    assert len(nusc.sample) == 60
    helper = PredictHelper(nusc)
    car = dataset["instances"][TRAIN]["turning_car"]
    now = dataset["samples"][TRAIN][4]
    future = helper.get_future_for_agent(car, now, 6.0, in_agent_frame=False)
    assert future.shape == (12, 2)
    np.testing.assert_allclose(future[-1], POSES["turning_car"](_keyframe_time(16))[:2])
    assert helper.get_velocity_for_agent(car, now) == pytest.approx(6.0)

    lanes = dataset["lanes"][BOSTON]
    nmap = NuScenesMap(root, BOSTON)
    assert set(nmap.get_outgoing_lane_ids(lanes["approach"])) == {
        lanes["straight_connector"],
        lanes["right_connector"],
    }
    turn = np.array(discretize_lane(nmap.arcline_path_3[lanes["right_connector"]], 1.0))
    np.testing.assert_allclose(turn[[0, -1]], [[160, 100, 0], [170, 90, -math.pi / 2]], atol=1e-9)
    assert [r["stop_line_type"] for r in nmap.stop_line] == ["STOP_SIGN", "PED_CROSSING"]

    for split, scene in (("train", TRAIN), ("train_val", VAL), ("val", TEST)):
        assert get_prediction_challenge_split(split, root) == dataset["challenge"][scene]
    assert get_prediction_challenge_split("mini_train", root) == []


def test_fixture_is_deterministic(tmp_path):
    a = write_nuscenes_fixture(tmp_path / "a")["root"]
    b = write_nuscenes_fixture(tmp_path / "b")["root"]
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) == 13 + 2 + 2 + 1  # tables, masks, map expansions, split file
    assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


# -- scenarios ------------------------------------------------------------------------------------


def test_one_scenario_per_challenge_sample_on_the_2hz_grid(source, dataset):
    scenarios = list(source.load(TRAIN))
    samples = dataset["samples"][TRAIN]
    assert [s.id for s in scenarios] == [f"{TRAIN}-{samples[k]}" for k in CHALLENGE_KEYFRAMES]
    for scenario in scenarios:
        assert (scenario.dt, scenario.current_index, scenario.num_steps) == (0.5, 4, 17)
        assert scenario.log_id == TRAIN


def test_only_challenge_instances_are_to_predict_and_categories_map_to_types(source, dataset):
    scenario = scenario_at(source, dataset, TRAIN, 4)
    instances = dataset["instances"][TRAIN]
    kinds = {next(k for k, v in instances.items() if v == t.id): t.type for t in scenario.tracks}
    assert kinds == {
        "turning_car": "vehicle",
        "straight_car": "vehicle",
        "parked_car": "vehicle",
        "bus": "bus",
        "pedestrian": "pedestrian",
    }  # the barrier is no agent
    predicted = {t.id for t in scenario.tracks if t.predict}
    assert predicted == {instances[name] for name in CHALLENGE_AGENTS}


def test_tracks_hold_the_annotated_positions_and_yaw(source, dataset):
    scenario = scenario_at(source, dataset, TRAIN, 7)  # its future runs through the turn
    car = track_of(scenario, dataset, "turning_car")
    expected = np.array([POSES["turning_car"](_keyframe_time(k)) for k in range(3, 20)])
    np.testing.assert_allclose(car.position, expected[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(car.heading - expected[:, 2]), 0.0, atol=1e-9)
    assert car.heading[-1] == pytest.approx(-math.pi / 2)


def test_missing_annotations_are_invalid_steps_holding_zeros(source, dataset):
    scenario = scenario_at(source, dataset, TRAIN, 4)
    bus = track_of(scenario, dataset, "bus")  # not annotated at keyframe 5
    pedestrian = track_of(scenario, dataset, "pedestrian")  # first annotated at keyframe 4
    assert np.flatnonzero(~bus.valid).tolist() == [5]
    assert np.flatnonzero(~pedestrian.valid).tolist() == [0, 1, 2, 3]
    assert not np.any(pedestrian.position[:4]) and not np.any(pedestrian.velocity[:4])


def test_velocity_is_the_helper_speed_now_and_finite_differences_elsewhere(source, dataset):
    scenario = scenario_at(source, dataset, TRAIN, 4)
    turning = track_of(scenario, dataset, "turning_car")
    np.testing.assert_allclose(turning.velocity[: 4 + 8], [[6.0, 0.0]] * 12, atol=1e-4)
    bus = track_of(scenario, dataset, "bus")  # one-sided differences next to its gap
    np.testing.assert_allclose(bus.velocity[bus.valid], -7.0 * np.eye(2)[[0] * 16], atol=1e-4)
    pedestrian = track_of(scenario, dataset, "pedestrian")
    # no earlier annotation: the helper has no speed (NaN) and the future is not used
    np.testing.assert_array_equal(pedestrian.velocity[4], [0.0, 0.0])
    np.testing.assert_allclose(pedestrian.velocity[5:], [[1.4, 0.0]] * 12, atol=1e-4)
    later = track_of(scenario_at(source, dataset, TRAIN, 7), dataset, "turning_car")
    speed = np.linalg.norm(later.velocity, axis=1)  # central differences across the turn
    np.testing.assert_allclose(speed, 6.0, rtol=0.02)
    assert all(np.isfinite(t.velocity).all() for t in scenario.tracks)


def test_lanes_include_the_connectors_with_their_successors(source, dataset):
    scenario = scenario_at(source, dataset, TRAIN, 4)
    lanes = {lane_name(dataset, lane_id): lane for lane_id, lane in scenario.lanes.items()}
    assert set(lanes) == set(dataset["lanes"][BOSTON])  # all within 80 m of an agent

    def names(ids):
        return {lane_name(dataset, i) for i in ids}

    assert names(lanes["approach"].successors) == {"straight_connector", "right_connector"}
    assert names(lanes["right_connector"].successors) == {"south_exit"}
    assert names(lanes["right_connector"].predecessors) == {"approach"}
    assert names(lanes["south_exit"].predecessors) == {"right_connector"}
    assert {name for name, lane in lanes.items() if lane.in_intersection} == {
        "straight_connector",
        "right_connector",
        "west_connector",
    }
    turn = lanes["right_connector"].centerline
    np.testing.assert_allclose(turn[[0, -1]], [[160.0, 100.0], [170.0, 90.0]], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(turn - [160.0, 90.0], axis=1), 10.0, atol=1e-9)
    spacing = np.linalg.norm(np.diff(lanes["approach"].centerline, axis=0), axis=1)
    assert spacing.min() > 0.9 and spacing.max() <= 1.0 + 1e-9  # no duplicate where paths join
    assert all(not lane.left_neighbours and not lane.right_neighbours for lane in lanes.values())


def test_lane_widths_are_the_polygon_area_over_the_centreline_length(source, dataset):
    scenario = scenario_at(source, dataset, TRAIN, 4)
    widths = {lane_name(dataset, lane_id): lane.width for lane_id, lane in scenario.lanes.items()}
    turn = widths.pop("right_connector")
    assert widths == pytest.approx(dict.fromkeys(widths, 2 * LANE_HALF_WIDTH), abs=1e-9)
    # the fixture's polygon follows 9 points of the turn: its chords cut 0.5 % of the area
    assert turn == pytest.approx(2 * LANE_HALF_WIDTH, abs=0.03)
    assert scenario.repairs == ()


def test_a_lane_whose_polygon_has_no_area_has_no_width_and_is_reported(tmp_path):
    dataset = write_nuscenes_fixture(tmp_path)
    map_file = dataset["map_files"][BOSTON]
    records = json.loads(map_file.read_text())
    west_exit = dataset["lanes"][BOSTON]["west_exit"]
    (lane,) = [record for record in records["lane"] if record["token"] == west_exit]
    (polygon,) = [p for p in records["polygon"] if p["token"] == lane["polygon_token"]]
    for node in records["node"]:
        if node["token"] in polygon["exterior_node_tokens"]:
            node["y"] = 104.0  # the polygon collapses onto the centreline
    map_file.write_text(json.dumps(records))
    scenario = scenario_at(NuScenesSource(tmp_path, dataset["version"]), dataset, TRAIN, 4)
    assert scenario.lanes[west_exit].width is None
    assert scenario.lanes[dataset["lanes"][BOSTON]["approach"]].width == pytest.approx(4.0)
    (repair,) = scenario.repairs
    assert (repair.kind, repair.count) == ("unknown_lane_width", 1)
    assert f"lane/lane_connector [{west_exit}]: field polygon_token" in repair.detail


def test_lane_radius_keeps_only_near_lanes_and_consistent_connections(dataset):
    near = NuScenesSource(dataset["root"], dataset["version"], lane_radius=10.0)
    scenario = scenario_at(near, dataset, TRAIN, 4)
    lanes = {lane_name(dataset, lane_id): lane for lane_id, lane in scenario.lanes.items()}
    # the agents are at x 132 (turning), 146 (straight), 130 (parked), 140 (walker), 221 (bus)
    assert set(lanes) == {"approach", "west_exit", "east_exit", "west_entry"}
    assert lanes["approach"].successors == ()  # the connectors are 14 m from every agent


def test_the_stop_sign_line_becomes_a_stop_control_on_the_incoming_lane(source, dataset):
    scenario = scenario_at(source, dataset, TRAIN, 4)
    [control] = scenario.traffic_controls  # the PED_CROSSING stop line is left out by default
    assert control.kind == STOP_SIGN
    assert lane_name(dataset, control.lane_id) == "approach"
    np.testing.assert_allclose(control.position, [155.0, 100.0], atol=1e-9)  # polygon x 154..156


def test_chosen_stop_line_types_become_stop_lines(dataset):
    every = NuScenesSource(
        dataset["root"], dataset["version"], stop_line_types=("STOP_SIGN", "PED_CROSSING")
    )
    controls = scenario_at(every, dataset, TRAIN, 4).traffic_controls
    found = {(c.kind, lane_name(dataset, c.lane_id), tuple(c.position)) for c in controls}
    assert found == {
        (STOP_SIGN, "approach", (155.0, 100.0)),
        (STOP_LINE, "east_exit", (183.0, 100.0)),
    }


# -- samples --------------------------------------------------------------------------------------


def built_samples(source, dataset, keyframe: int = 4):
    """Samples of the train scene at ``keyframe``, the rows of the two moving cars, summary."""
    builder = SampleBuilder(SampleConfig(), history_steps=4, future_steps=12, dt=0.5)
    arrays, _ = builder.build(scenario_at(source, dataset, TRAIN, keyframe))
    row = {}
    for name in ("turning_car", "straight_car"):
        position = POSES[name](_keyframe_time(keyframe))[:2]
        row[name] = int(np.argmin(np.linalg.norm(arrays["origin"] - position, axis=1)))
        np.testing.assert_allclose(arrays["origin"][row[name]], position, atol=1e-9)
    return arrays, row, builder.summary


def matched_paths(arrays, row: int) -> np.ndarray:
    """World-frame points ``[M, P, 2]`` of the goal paths labelled as matching the future."""
    local = arrays["goal_paths"][row][arrays["goal_match"][row]]
    return from_frame(local, arrays["origin"][row], arrays["yaw"][row])


def test_sample_builder_keeps_the_moving_challenge_vehicles(source, dataset):
    arrays, _, summary = built_samples(source, dataset)
    assert len(arrays["history"]) == 2
    assert dict(summary.actors_dropped) == {"parked": 1, "other_type": 2}  # bus, pedestrian


def test_the_turning_future_matches_the_goal_path_through_the_connector(source, dataset):
    arrays, row, _ = built_samples(source, dataset)
    turning = row["turning_car"]
    assert not arrays["goal_is_map_free"][turning][arrays["goal_match"][turning]].any()
    [path] = matched_paths(arrays, turning)
    assert np.linalg.norm(path - ARC_MIDDLE, axis=1).min() < 0.5
    [straight] = matched_paths(arrays, row["straight_car"])
    assert np.linalg.norm(straight - ARC_MIDDLE, axis=1).min() > 2.0
    assert np.linalg.norm(straight - [200.0, 100.0], axis=1).min() < 0.5


def test_the_stop_distance_feature_is_the_distance_to_the_stop_line(source, dataset):
    arrays, row, _ = built_samples(source, dataset)
    turning = row["turning_car"]
    features = arrays["goal_features"][turning][arrays["goal_mask"][turning]]
    on_map = ~arrays["goal_is_map_free"][turning][arrays["goal_mask"][turning]]
    stop_distance, has_stop = 10.0 * features[:, -6], features[:, -5]
    ahead = 155.0 - arrays["origin"][turning][0]  # 23 m to the middle of the stop line
    np.testing.assert_allclose(stop_distance[on_map], ahead, atol=0.5)
    assert has_stop[on_map].tolist() == [1.0] * on_map.sum() and on_map.sum() == 2
    assert has_stop[~on_map].tolist() == [0.0]


# -- splits, records, cache key -------------------------------------------------------------------


def test_splits_are_the_challenge_splits_by_scene(source):
    assert source.records() == [VAL, TEST, TRAIN]
    assert source.splits() == {"train": [TRAIN], "val": [VAL], "test": [TEST]}


def test_scored_tracks_are_the_challenge_instances_of_each_sample(source, dataset):
    samples, instances = dataset["samples"][TRAIN], dataset["instances"][TRAIN]
    expected = {
        f"{TRAIN}-{samples[k]}": dict.fromkeys(
            sorted(instances[name] for name in CHALLENGE_AGENTS), "scored"
        )
        for k in CHALLENGE_KEYFRAMES
    }
    assert source.scored_tracks("train") == expected
    assert len(source.scored_tracks(None)) == 3 * len(CHALLENGE_KEYFRAMES)
    with pytest.raises(ValueError, match="split must be one of"):
        source.scored_tracks("dev")


def test_only_scenes_of_the_configured_splits_are_records(dataset):
    only = NuScenesSource(dataset["root"], dataset["version"], splits={"train": "train_val"})
    assert only.records() == [VAL]
    assert only.splits() == {"train": [VAL]}
    assert list(only.load(TRAIN)) == [
        (TRAIN, "not a scene with challenge samples in the configured splits")
    ]


def test_cache_key_changes_with_options_and_the_listing_with_files(tmp_path):
    dataset = write_nuscenes_fixture(tmp_path)
    key = NuScenesSource(tmp_path, dataset["version"]).cache_key()
    assert NuScenesSource(str(tmp_path), dataset["version"]).cache_key() == key
    assert NuScenesSource(tmp_path, dataset["version"], lane_radius=50.0).cache_key() != key
    listing = file_listing(NuScenesSource(tmp_path, dataset["version"]))
    table = tmp_path / dataset["version"] / "sample_annotation.json"
    table.write_text(table.read_text() + "\n")
    dataset["map_files"][BOSTON].write_text(dataset["map_files"][BOSTON].read_text() + " ")
    changed = file_listing(NuScenesSource(tmp_path, dataset["version"]))
    assert NuScenesSource(tmp_path, dataset["version"]).cache_key() == key
    differing = {path for path in listing if listing[path] != changed[path]}
    assert differing == {str(table), str(dataset["map_files"][BOSTON])}


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "options, key",
    [
        ({"root": "missing"}, "root:"),
        ({"version": "v1.0-test"}, "version:"),
        ({"splits": {"train": "test"}}, "splits:"),
        ({"splits": {"dev": "train"}}, "splits:"),
        ({"history_steps": 1.5}, "history_steps must"),
        ({"future_steps": 0}, "future_steps must"),
        ({"dt": 0.1}, "dt must"),
        ({"lane_radius": -1.0}, "lane_radius must"),
        ({"lane_resolution": 0.0}, "lane_resolution must"),
        ({"stop_line_types": ["STOP"]}, "stop_line_types:"),
    ],
)
def test_bad_options_name_their_parameter(dataset, tmp_path, options, key):
    arguments = {"root": dataset["root"], "version": dataset["version"], **options}
    if options.get("root") == "missing":
        arguments["root"] = tmp_path / "missing"
    with pytest.raises(ValueError, match=f"^{key}"):
        NuScenesSource(**arguments)


def test_a_scene_without_its_map_file_is_skipped_naming_the_file(tmp_path):
    dataset = write_nuscenes_fixture(tmp_path)
    dataset["map_files"]["singapore-onenorth"].unlink()
    source = NuScenesSource(tmp_path, dataset["version"])
    [(name, reason)] = list(source.load(TEST))
    assert name == TEST
    assert "maps/expansion/singapore-onenorth.json missing" in reason
    assert len(list(source.load(TRAIN))) == len(CHALLENGE_KEYFRAMES)  # boston still loads


def test_a_malformed_annotation_skips_only_the_samples_that_read_it(tmp_path):
    dataset = write_nuscenes_fixture(tmp_path)
    table = tmp_path / dataset["version"] / "sample_annotation.json"
    records = json.loads(table.read_text())
    bus, last = dataset["instances"][TRAIN]["bus"], dataset["samples"][TRAIN][19]
    broken = next(r for r in records if r["instance_token"] == bus and r["sample_token"] == last)
    del broken["rotation"]
    table.write_text(json.dumps(records))
    items = list(NuScenesSource(tmp_path, dataset["version"]).load(TRAIN))
    # only the window of keyframe 7 (keyframes 3 to 19) reaches the broken annotation
    assert [isinstance(item, Scenario) for item in items] == [True, True, True, False]
    name, reason = items[-1]
    assert name == f"{TRAIN}-{dataset['samples'][TRAIN][7]}"
    assert reason.startswith("sample_annotation:") and "'rotation'" in reason


def test_a_missing_devkit_gives_the_install_hint(dataset, monkeypatch):
    for module in [m for m in sys.modules if m == "nuscenes" or m.startswith("nuscenes.")]:
        monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ImportError, match=r'install the extra: pip install -e "\.\[nuscenes\]"'):
        NuScenesSource(dataset["root"], dataset["version"])


def test_the_source_pickles_small_and_reopens_the_devkit_lazily(source, dataset):
    before = [s.id for s in source.load(VAL)]
    data = pickle.dumps(source)
    assert len(data) < 2000 and b"NuScenesMap" not in data and b"PredictHelper" not in data
    for cached in (open_dataset, challenge_index, load_map_graph):
        cached.cache_clear()  # as in a fresh worker process
    clone = pickle.loads(data)
    assert clone.cache_key() == source.cache_key()
    after = list(clone.load(VAL))
    assert [s.id for s in after] == before
    assert open_dataset.cache_info().currsize == 1
