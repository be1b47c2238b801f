"""Argoverse 2 converters, checked on hand-made inputs and on the real AV2 samples in shared/."""

from __future__ import annotations

import os
import pickle
import re
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ptnet.data.cache.folder import file_listing
from ptnet.data.geometry import project_onto_polylines, wrap_angle
from ptnet.data.samples.builder import SampleBuilder
from ptnet.data.samples.config import SampleConfig
from ptnet.data.scenario import Scenario
from ptnet.data.sources.av2.centerline import ladder_centerlines
from ptnet.data.sources.av2.common import import_av2
from ptnet.data.sources.av2.lane_graph import boundary_width, lanes_from_map
from ptnet.data.sources.av2.lane_width import boundary_widths
from ptnet.data.sources.av2.motion import Av2MotionSource
from ptnet.data.sources.av2.sensor import Av2SensorSource, sensor_type, smoothed_velocity
from ptnet.data.sources.base import install_hint
from ptnet.metrics.feasibility import VIOLATION_KEYS, feasibility_violations

SAMPLES = Path(
    os.environ.get(
        "PTNET_AV2_SAMPLES", Path(__file__).resolve().parents[1].parent / "shared/data/av2"
    )
)
MOTION_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
SENSOR_LOGS = ("7fab2350-7eaf-3b7e-a39d-6937a4c1bede", "adcf7d18-0510-35b0-a2fa-b4cea13a6d76")
ALL_VAL = {"train": "val", "val": "val", "test": "val"}
"""The samples hold only a val folder: every split reads it."""
HISTORY, FUTURE, DT = 20, 60, 0.1


@pytest.fixture(scope="module")
def samples_root() -> Path:
    """The AV2 sample folder; skips when it or a working av2 package is missing."""
    if not SAMPLES.is_dir():
        pytest.skip(f"AV2 sample folder {SAMPLES} is absent (set PTNET_AV2_SAMPLES)")
    try:
        import_av2("map.map_api")
        import_av2("datasets.motion_forecasting.scenario_serialization")
    except ImportError as error:
        pytest.skip(str(error))
    return SAMPLES


@pytest.fixture(scope="module")
def motion(samples_root) -> Av2MotionSource:
    return Av2MotionSource(samples_root / "motion_forecasting", splits=ALL_VAL)


@pytest.fixture(scope="module")
def sensor(samples_root) -> Av2SensorSource:
    return Av2SensorSource(samples_root / "sensor", HISTORY, FUTURE, DT, splits=ALL_VAL)


@pytest.fixture(scope="module")
def motion_scenario(motion) -> Scenario:
    (scenario,) = motion.load(f"val/{MOTION_ID}")
    assert isinstance(scenario, Scenario), scenario
    return scenario


@pytest.fixture(scope="module")
def sensor_scenarios(sensor) -> dict[str, list[Scenario]]:
    loaded = {log: list(sensor.load(f"val/{log}")) for log in SENSOR_LOGS}
    for items in loaded.values():
        assert all(isinstance(item, Scenario) for item in items), items
    return loaded


def _copy_tree(source: Path, target: Path) -> Path:
    """A writable copy of the (read-only) files under ``source``."""
    for path in source.rglob("*"):
        if path.is_file():
            destination = target / path.relative_to(source)
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, destination)
    return target


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _build(scenarios: list[Scenario]) -> list[dict[str, np.ndarray]]:
    builder = SampleBuilder(SampleConfig(), HISTORY, FUTURE, DT)
    return [built[0] for scenario in scenarios if (built := builder.build(scenario))]


def _violation_rates(arrays: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """Share of ground-truth futures violating each feasibility limit (actor frame)."""
    future = torch.from_numpy(np.concatenate([a["future"] for a in arrays]))
    heading = torch.from_numpy(np.concatenate([a["future_heading"] for a in arrays]))
    violations = feasibility_violations(
        future,
        heading,
        torch.zeros(len(future), 2, dtype=future.dtype),
        torch.zeros(len(future), dtype=future.dtype),
        DT,
    )
    rates = {key: float(violations[key].double().mean()) for key in VIOLATION_KEYS}
    rates["any"] = float(torch.stack(list(violations.values())).any(0).double().mean())
    return rates


# --- hand-made inputs -------------------------------------------------------------------------


def _boundary(points) -> SimpleNamespace:
    """An av2 ``Polyline`` stand-in: ``waypoints``, av2 ``Point`` s with z = 0."""
    points = np.asarray(points, float).reshape(-1, 2)
    return SimpleNamespace(waypoints=[SimpleNamespace(x=x, y=y, z=0.0) for x, y in points])


def _segment(
    lane_type,
    successors=(),
    predecessors=(),
    left=None,
    right=None,
    is_intersection=False,
    boundaries=(((0.0, 1.75), (10.0, 1.75)), ((0.0, -1.75), (10.0, -1.75))),
):
    return SimpleNamespace(
        lane_type=SimpleNamespace(value=lane_type),
        is_intersection=is_intersection,
        successors=list(successors),
        predecessors=list(predecessors),
        left_neighbor_id=left,
        right_neighbor_id=right,
        left_lane_boundary=_boundary(boundaries[0]),
        right_lane_boundary=_boundary(boundaries[1]),
    )


def _along(centerline: np.ndarray, half_width: float = 1.75):
    """The left and right boundaries of a straight lane of ``centerline`` ``[2, 3]``."""
    chord = centerline[-1, :2] - centerline[0, :2]
    left = np.array([-chord[1], chord[0]]) / max(np.linalg.norm(chord), 1e-9) * half_width
    return centerline[:, :2] + left, centerline[:, :2] - left


def test_lane_graph_keeps_known_same_direction_links_only():
    east = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    centerlines = {
        1: east,
        2: east + [10.0, 0.0, 0.0],
        3: east[::-1] + [0.0, 3.5, 0.0],  # opposite direction, left of lane 1
        4: east + [0.0, -3.5, 0.0],  # same direction, right of lane 1
        5: np.array([[0.0, -7.0, 0.0], [0.0, -7.0, 0.0]]),  # degenerate
        6: east + [0.0, -5.0, 0.0],  # bike lane
    }
    links = {
        1: ("VEHICLE", dict(successors=[2, 99], predecessors=[5], left=3, right=4)),
        2: ("VEHICLE", dict(predecessors=[1], is_intersection=True)),
        3: ("VEHICLE", dict(left=1)),
        4: ("BUS", dict(left=1, right=6)),
        5: ("VEHICLE", dict(successors=[1])),
        6: ("BIKE", dict(left=4)),
    }
    segments = {
        sid: _segment(kind, **fields, boundaries=_along(centerlines[sid]))
        for sid, (kind, fields) in links.items()
    }
    static_map = SimpleNamespace(
        vector_lane_segments=segments, get_lane_segment_centerline=centerlines.__getitem__
    )
    lanes, repairs = lanes_from_map(static_map, ("VEHICLE", "BUS"), "map.json")
    assert sorted(lanes) == ["1", "2", "3", "4"]
    assert lanes["1"].successors == ("2",)  # 99 is outside the archive
    assert lanes["1"].predecessors == ()  # 5 is degenerate
    assert lanes["1"].left_neighbours == ()  # 3 runs the other way
    assert lanes["1"].right_neighbours == ("4",)
    assert lanes["4"].right_neighbours == ()  # 6 is a bike lane
    assert lanes["3"].right_neighbours == () and lanes["3"].left_neighbours == ()
    # av2's midpoint ladder of the boundaries: 10 points from the start to the end
    assert lanes["2"].centerline.shape == (10, 2)
    np.testing.assert_allclose(lanes["2"].centerline[[0, -1]], [[10.0, 0.0], [20.0, 0.0]])
    assert all(lane.speed_limit is None for lane in lanes.values())
    assert lanes["2"].in_intersection is True and lanes["1"].in_intersection is False
    # dropped and removed elements are reported, links to a bike lane (6) are not
    assert [(r.kind, r.count) for r in repairs] == [
        ("degenerate_lane", 1),
        ("unknown_lane_link", 2),
    ]
    assert repairs[0].detail.startswith("map.json: lane_segments [5]: fields left_lane_boundary")
    assert repairs[1].detail.endswith("removed: 1.successors -> 99, 1.predecessors -> 5")


def _arc(radius: float, count: int = 50) -> np.ndarray:
    angles = np.linspace(0.0, np.pi / 2, count)
    return radius * np.stack([np.cos(angles), np.sin(angles)], -1)


def test_lane_width_is_the_perpendicular_distance_between_the_boundaries():
    right = np.array([[0.0, -2.0, 0.0], [10.0, -2.0, 0.0]])
    assert boundary_width(right + [0.0, 4.0, 0.0], right) == pytest.approx(4.0)
    # the right boundary starts 3 m later: av2's ladder rungs measure 5 m, the lane is 4 m wide
    shifted = right + [3.0, 0.0, 0.0]
    assert boundary_width(right + [0.0, 4.0, 0.0], shifted) == pytest.approx(4.0)
    # a quarter turn of radius 10 (left boundary inside, radius 8; right outside, radius 12)
    assert boundary_width(_arc(8.0), _arc(12.0)) == pytest.approx(4.0, abs=0.01)
    # widening from 3 m to 4 m: the mean
    widening = np.array([[0.0, 1.0], [10.0, 2.0]])
    assert boundary_width(widening, right[:, :2]) == pytest.approx(3.5, abs=0.02)


@pytest.mark.parametrize(
    "left",
    [
        np.array([[5.0, 2.0, 0.0]]),  # a cul-de-sac: one point
        np.array([[5.0, 2.0, 0.0], [5.0, 2.0, 0.0]]),  # two equal points
        np.array([[0.0, 2.0, 0.0], [10.0, np.nan, 0.0]]),
        np.zeros((0, 3)),
    ],
)
def test_degenerate_boundaries_give_no_width(left):
    assert boundary_width(left, np.array([[0.0, -2.0, 0.0], [10.0, -2.0, 0.0]])) is None


def test_lane_graph_reads_the_widths_and_reports_lanes_without_one():
    east = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    wide = (((0.0, 2.5), (10.0, 2.5)), ((0.0, -2.5), (10.0, -2.5)))
    cul_de_sac = (((10.0, 0.0),), ((0.0, -2.0), (10.0, -2.0)))
    segments = {
        1: _segment("VEHICLE"),
        2: _segment("VEHICLE", boundaries=wide),
        3: _segment("VEHICLE", boundaries=cul_de_sac),
    }
    static_map = SimpleNamespace(
        vector_lane_segments=segments, get_lane_segment_centerline=lambda sid: east
    )
    lanes, repairs = lanes_from_map(static_map, ("VEHICLE",), "map.json")
    assert lanes["1"].width == pytest.approx(3.5)
    assert lanes["2"].width == pytest.approx(5.0)
    assert lanes["3"].width is None
    # the cul-de-sac's one-point boundary also leaves lane 3 without boundaries (its area)
    assert lanes["3"].left_boundary is None and lanes["2"].left_boundary is not None
    assert [(r.kind, r.count) for r in repairs] == [
        ("unknown_lane_width", 1),
        ("degenerate_boundary", 1),
    ]
    assert repairs[0].detail.startswith("map.json: lane_segments [3]: fields left_lane_boundary")


def test_smoothed_velocity_fits_lines_within_contiguous_runs():
    times = np.array([0.0, 0.1, 0.205, 0.3, 0.4, 0.5, 0.6, 0.7])  # one late sweep
    x = 3.0 * times  # 3 m/s along x
    x[5:] += 40.0  # a jump after the gap at step 4 must not leak into steps 0..3
    position = np.stack([x, -2.0 * times], axis=-1)[None]  # [1, 8, 2], vy = -2 m/s
    valid = np.array([[True, True, True, True, False, True, True, False]])
    velocity = smoothed_velocity(position, valid, times, window=5)
    np.testing.assert_allclose(velocity[0, [0, 1, 2, 3, 5, 6]], [[3.0, -2.0]] * 6, atol=1e-9)
    np.testing.assert_array_equal(velocity[0, [4, 7]], 0.0)
    single = smoothed_velocity(position, np.array([[False, True] + [False] * 6]), times, 5)
    np.testing.assert_array_equal(single, 0.0)


def test_sensor_categories_become_lowercase_types():
    assert sensor_type("REGULAR_VEHICLE") == "vehicle"
    assert sensor_type("BOX_TRUCK") == "box_truck"
    assert sensor_type("BUS") == "bus"


def test_missing_av2_gives_the_install_hint(monkeypatch, tmp_path):
    for name in [n for n in sys.modules if n == "av2" or n.startswith("av2.")] + ["av2"]:
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ImportError, match=re.escape(install_hint("av2"))):
        Av2MotionSource(tmp_path, splits=ALL_VAL)
    with pytest.raises(ImportError, match="pip install -e"):
        Av2SensorSource(tmp_path, HISTORY, FUTURE, DT, splits=ALL_VAL)


# --- options ----------------------------------------------------------------------------------


def test_missing_root_names_the_parameter(samples_root, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"^root: .*nowhere"):
        Av2MotionSource(tmp_path / "nowhere")


def test_missing_split_folder_lists_the_existing_folders(samples_root):
    with pytest.raises(FileNotFoundError) as raised:
        Av2MotionSource(samples_root / "motion_forecasting")  # default splits need train/
    message = str(raised.value)
    assert "'train'" in message and "splits.train" in message
    assert str(samples_root / "motion_forecasting") in message
    assert "folders there: ['val']" in message


@pytest.mark.parametrize(
    ("options", "key"),
    [
        ({"dt": 0.2}, "dt"),
        ({"window_stride": 0.15}, "window_stride"),
        ({"smoothing_window": 4}, "smoothing_window"),
        ({"history_steps": 0}, "history_steps"),
        ({"splits": {"train": "val", "val": "val"}}, "splits"),
        ({"lane_types": ["CAR"]}, "lane_types"),
    ],
)
def test_bad_sensor_options_name_their_parameter(samples_root, options, key):
    arguments = {
        "history_steps": HISTORY,
        "future_steps": FUTURE,
        "dt": DT,
        "splits": ALL_VAL,
        **options,
    }
    with pytest.raises(ValueError, match=f"^{key} "):
        Av2SensorSource(samples_root / "sensor", **arguments)


# --- the motion-forecasting scenario ----------------------------------------------------------


def test_motion_records_and_splits_come_from_the_folders(motion):
    assert motion.records() == [f"val/{MOTION_ID}"]
    assert motion.splits() == {"train": [MOTION_ID], "val": [MOTION_ID], "test": [MOTION_ID]}


def test_motion_scenario_has_all_tracks_on_the_110_step_grid(motion_scenario):
    s = motion_scenario
    assert (s.id, s.log_id) == (MOTION_ID, MOTION_ID)
    assert (s.dt, s.current_index, s.num_steps) == (0.1, 49, 110)
    assert len(s.tracks) == 58
    vehicles = [t for t in s.tracks if t.type == "vehicle"]
    assert len(vehicles) == 32
    assert sum(int(t.valid.sum()) for t in vehicles) == 1774
    assert {t.type for t in s.tracks} == {
        "vehicle",
        "pedestrian",
        "static",
        "background",
        "riderless_bicycle",
    }
    assert s.traffic_controls == []
    ego = next(t for t in s.tracks if t.id == "AV")
    assert ego.valid.all() and not ego.predict


def test_motion_predicts_only_the_focal_and_scored_tracks(motion_scenario):
    predicted = sorted(t.id for t in motion_scenario.tracks if t.predict)
    assert predicted == ["138951", "139344"]  # FOCAL_TRACK, SCORED_TRACK in the parquet


def test_motion_scored_tracks_are_the_parquets_focal_and_scored_tracks(
    motion, samples_root, tmp_path
):
    listed = {MOTION_ID: {"138951": "focal", "139344": "scored"}}
    assert motion.scored_tracks("test") == listed
    assert motion.scored_tracks(None) == listed
    with pytest.raises(ValueError, match="split must be one of"):
        motion.scored_tracks("dev")
    root = _copy_tree(samples_root / "motion_forecasting", tmp_path / "motion")
    _truncate(next(root.rglob("scenario_*.parquet")))
    with pytest.raises(ValueError, match=f"scored tracks of split val: .*scenario_{MOTION_ID}"):
        Av2MotionSource(root, splits=ALL_VAL).scored_tracks("val")


def test_motion_lanes_are_vehicle_lanes_linked_to_known_ids(motion_scenario):
    lanes = motion_scenario.lanes
    assert len(lanes) == 34  # of 71 segments, 37 are bike lanes
    links = {
        name: [other for lane in lanes.values() for other in getattr(lane, name)]
        for name in ("successors", "predecessors", "left_neighbours", "right_neighbours")
    }
    assert all(other in lanes for others in links.values() for other in others)
    assert len(links["successors"]) >= 20 and len(links["predecessors"]) >= 20
    for lane in lanes.values():
        chord = lane.centerline[-1] - lane.centerline[0]
        for other in lane.left_neighbours + lane.right_neighbours:
            other_chord = lanes[other].centerline[-1] - lanes[other].centerline[0]
            assert chord @ other_chord > 0


# --- the sensor logs --------------------------------------------------------------------------


def test_sensor_tracks_are_continuous_in_the_city_frame(sensor):
    _, lanes, tracks, _ = sensor.log_tracks(f"val/{SENSOR_LOGS[1]}")
    assert len(lanes) == 180
    long_vehicles = [t for t in tracks if t.type == "vehicle" and t.valid.sum() >= 80]
    assert len(long_vehicles) == 26  # the README's count for this log
    moving = max(long_vehicles, key=lambda t: np.ptp(t.position[t.valid], axis=0).sum())
    steps = np.flatnonzero(moving.valid)
    assert np.all(np.diff(steps) == 1)
    position = moving.position[steps]
    step_length = np.linalg.norm(np.diff(position, axis=0), axis=1)
    assert step_length.max() < 3.0  # metres in 0.1 s
    speed = np.linalg.norm(moving.velocity[steps], axis=1)
    displacement_rate = step_length.sum() / (DT * (len(steps) - 1))
    print(f"moving vehicle: mean speed {speed.mean():.2f} m/s, rate {displacement_rate:.2f} m/s")
    assert displacement_rate > 5.0
    assert abs(speed.mean() - displacement_rate) < 0.2
    direction = np.arctan2(moving.velocity[steps, 1], moving.velocity[steps, 0])
    assert np.median(np.abs(wrap_angle(moving.heading[steps] - direction))) < 0.1


def test_sensor_ego_track_is_on_the_log_grid_heading_where_it_drives(sensor):
    for log in SENSOR_LOGS:
        _, _, tracks, _ = sensor.log_tracks(f"val/{log}")
        ego = sensor.ego_track(f"val/{log}")
        assert (ego.id, ego.type) == ("ego", "vehicle")
        # Valid at every sweep, that is wherever some cuboid is.
        np.testing.assert_array_equal(ego.valid, np.any([t.valid for t in tracks], axis=0))
        speed = np.linalg.norm(ego.velocity, axis=1)
        driving = ego.valid & (speed > 2.0)
        assert driving.sum() > 20
        direction = np.arctan2(ego.velocity[driving, 1], ego.velocity[driving, 0])
        assert np.median(np.abs(wrap_angle(ego.heading[driving] - direction))) < 0.05


@pytest.mark.parametrize(("stride", "expected"), [(1.0, 8), (2.5, 4), (0.1, 76)])
def test_sensor_window_count_follows_the_stride(samples_root, stride, expected):
    source = Av2SensorSource(
        samples_root / "sensor", HISTORY, FUTURE, DT, window_stride=stride, splits=ALL_VAL
    )
    windows = list(source.load(f"val/{SENSOR_LOGS[0]}"))
    num_steps = 156  # annotation sweeps of the log, 15.5 s
    assert source.num_windows(num_steps) == (num_steps - 81) // round(stride / DT) + 1
    assert len(windows) == expected == source.num_windows(num_steps)
    step = round(stride / DT)
    assert [w.id for w in windows[:2]] == [
        f"{SENSOR_LOGS[0]}-w0000",
        f"{SENSOR_LOGS[0]}-w{step:04d}",
    ]
    assert {(w.log_id, w.current_index, w.num_steps) for w in windows} == {
        (SENSOR_LOGS[0], HISTORY, 81)
    }


# --- samples and ground truth -----------------------------------------------------------------


@pytest.mark.parametrize(
    "log, mean_width", [(SENSOR_LOGS[0], 4.59), (SENSOR_LOGS[1], 3.58), (MOTION_ID, 3.40)]
)
def test_every_sample_lane_has_the_width_between_its_boundaries(
    samples_root, motion_scenario, sensor_scenarios, log, mean_width
):
    """Checked against the centreline, the midpoint ladder of the boundaries: the width is the
    sum of its (interior points') distances to both boundaries."""
    if log == MOTION_ID:
        archive = next((samples_root / "motion_forecasting" / "val" / log).glob("log_map_*.json"))
        lanes = motion_scenario.lanes
    else:
        archive = next((samples_root / "sensor" / "val" / log / "map").glob("log_map_*.json"))
        lanes = sensor_scenarios[log][0].lanes
    static_map = import_av2("map.map_api").ArgoverseStaticMap.from_json(archive)
    widths = np.array([lane.width for lane in lanes.values()], float)
    assert np.isfinite(widths).all() and widths.min() > 2.4 and widths.max() < 9.0
    assert widths.mean() == pytest.approx(mean_width, abs=0.01)
    across = []
    for lane_id, lane in lanes.items():
        segment = static_map.vector_lane_segments[int(lane_id)]
        sides = (segment.left_lane_boundary.xyz[:, :2], segment.right_lane_boundary.xyz[:, :2])
        cross = [project_onto_polylines(lane.centerline[1:-1], side)[1] for side in sides]
        across.append(np.abs(cross[0]).mean() + np.abs(cross[1]).mean())
    gap = np.abs(np.array(across) - widths)
    assert gap.mean() < 0.05 and gap.max() < 0.4


def test_every_source_yields_samples_with_the_default_config(motion_scenario, sensor_scenarios):
    counts = {"motion": sum(len(a["history"]) for a in _build([motion_scenario]))}
    counts |= {
        log: sum(len(a["history"]) for a in _build(s)) for log, s in sensor_scenarios.items()
    }
    print("samples:", counts)
    assert all(count > 0 for count in counts.values())


def test_motion_futures_match_a_map_based_goal_path(motion_scenario):
    (arrays,) = _build([motion_scenario])
    matched = (arrays["goal_match"] & ~arrays["goal_is_map_free"]).any(-1)
    print(f"motion: {matched.mean():.2f} of {len(matched)} kept vehicles match a map path")
    assert matched.mean() >= 0.5


def test_ground_truth_violation_rates_are_shares(motion_scenario, sensor_scenarios):
    datasets = {"motion": [motion_scenario]} | sensor_scenarios
    for name, scenarios in datasets.items():
        rates = _violation_rates(_build(scenarios))
        print(f"ground-truth violations {name}:", {k: round(v, 3) for k, v in rates.items()})
        assert all(0.0 <= rate <= 1.0 for rate in rates.values())


# --- bad input --------------------------------------------------------------------------------


def test_truncated_parquet_yields_a_reason_naming_the_file(samples_root, tmp_path):
    root = _copy_tree(samples_root / "motion_forecasting", tmp_path / "motion")
    parquet = root / "val" / MOTION_ID / f"scenario_{MOTION_ID}.parquet"
    _truncate(parquet)
    items = list(Av2MotionSource(root, splits=ALL_VAL).load(f"val/{MOTION_ID}"))
    assert len(items) == 1
    name, reason = items[0]
    assert name == f"val/{MOTION_ID}"
    assert str(parquet) in reason and "unreadable" in reason


def test_non_finite_motion_state_yields_a_reason_naming_track_and_field(samples_root, tmp_path):
    import pandas as pd

    root = _copy_tree(samples_root / "motion_forecasting", tmp_path / "motion")
    parquet = root / "val" / MOTION_ID / f"scenario_{MOTION_ID}.parquet"
    table = pd.read_parquet(parquet)
    table.loc[(table["track_id"] == "139344") & (table["timestep"] == 60), "position_y"] = np.nan
    table.to_parquet(parquet)
    [(_, reason)] = Av2MotionSource(root, splits=ALL_VAL).load(f"val/{MOTION_ID}")
    assert reason == f"{parquet}: track '139344': field position: 1 non-finite value(s)"


def test_missing_motion_map_yields_a_reason_naming_the_file(samples_root, tmp_path):
    root = _copy_tree(samples_root / "motion_forecasting", tmp_path / "motion")
    archive = root / "val" / MOTION_ID / f"log_map_archive_{MOTION_ID}.json"
    archive.unlink()
    [(name, reason)] = Av2MotionSource(root, splits=ALL_VAL).load(f"val/{MOTION_ID}")
    assert name == f"val/{MOTION_ID}"
    assert reason == f"{archive}: file is missing"


def test_bad_sensor_files_yield_reasons_naming_them(samples_root, tmp_path):
    root = _copy_tree(samples_root / "sensor", tmp_path / "sensor")
    log = root / "val" / SENSOR_LOGS[0]
    _truncate(log / "annotations.feather")
    for archive in (root / "val" / SENSOR_LOGS[1] / "map").glob("log_map_archive_*.json"):
        archive.unlink()
    source = Av2SensorSource(root, HISTORY, FUTURE, DT, splits=ALL_VAL)
    [(name, reason)] = source.load(f"val/{SENSOR_LOGS[0]}")
    assert name == f"val/{SENSOR_LOGS[0]}"
    assert str(log / "annotations.feather") in reason and "unreadable" in reason
    [(_, reason)] = source.load(f"val/{SENSOR_LOGS[1]}")
    assert "map" in reason and "log_map_archive_*.json, found 0" in reason


def test_cache_key_follows_options_and_the_listing_follows_the_files(samples_root, tmp_path):
    root = _copy_tree(samples_root / "motion_forecasting", tmp_path / "motion")
    key = Av2MotionSource(root, splits=ALL_VAL).cache_key()
    assert Av2MotionSource(root, splits=ALL_VAL).cache_key() == key
    assert Av2MotionSource(root, splits=ALL_VAL, lane_types=["VEHICLE"]).cache_key() != key
    listing = file_listing(Av2MotionSource(root, splits=ALL_VAL))
    archive = root / "val" / MOTION_ID / f"log_map_archive_{MOTION_ID}.json"
    assert str(archive) in listing and len(listing) == 2
    with archive.open("a") as file:
        file.write(" ")
    assert Av2MotionSource(root, splits=ALL_VAL).cache_key() == key
    assert (
        file_listing(Av2MotionSource(root, splits=ALL_VAL))[str(archive)] != listing[str(archive)]
    )


def test_sources_survive_a_pickle_round_trip(motion, sensor):
    for source in (motion, sensor):
        data = pickle.dumps(source)
        assert len(data) < 2048  # sent to every spawn worker
        copy = pickle.loads(data)
        assert copy.cache_key() == source.cache_key()
        assert copy.records() == source.records()
    (scenario,) = pickle.loads(pickle.dumps(motion)).load(f"val/{MOTION_ID}")
    assert len(scenario.tracks) == 58


def test_the_map_at_once_gives_av2s_centerlines_and_the_one_lane_widths_to_the_bit(samples_root):
    map_api = import_av2("map.map_api")
    archives = sorted(samples_root.rglob("log_map_archive_*.json"))
    assert len(archives) == 3
    for archive in archives:
        static_map = map_api.ArgoverseStaticMap.from_json(archive)
        ids = list(static_map.vector_lane_segments)
        pairs = [
            (segment.left_lane_boundary.xyz, segment.right_lane_boundary.xyz)
            for segment in static_map.vector_lane_segments.values()
        ]
        centerlines, left_to_av2 = ladder_centerlines(pairs)
        assert left_to_av2 == [] and len(centerlines) == len(ids) > 30
        for k, sid in enumerate(ids):
            assert np.array_equal(centerlines[k], static_map.get_lane_segment_centerline(sid))
        widths = boundary_widths(pairs)
        assert widths == [boundary_widths([pair])[0] for pair in pairs]
        assert sum(width is not None for width in widths) > 30
