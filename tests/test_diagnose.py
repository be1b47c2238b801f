"""Decoder floor (ptnet.tools.diagnosis.decoder_floor), manoeuvre classes
(ptnet.tools.diagnosis.manoeuvres) and the diagnostic command
(ptnet.tools.diagnosis.floor_report)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, open_dict

from ptnet.contracts.goal_frame import goal_frame
from ptnet.data.batch import Batch
from ptnet.data.samples.labels import LABEL_KINDS
from ptnet.models.decoders.lateral_offset import OffsetProfile
from ptnet.models.decoders.map_free_path import CurvatureProfile
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.tasks.diagnose import run
from ptnet.tools.diagnosis.decoder_floor import (
    decoder_floor,
    fitted_offset_floor,
    ground_truth_accelerations,
    ground_truth_knot_curvatures,
)
from ptnet.tools.diagnosis.floor_report import (
    FLOOR_FIELDS,
    LABEL_GROUPS,
    LANE_MISS_KINDS,
    floor_rows,
    format_table,
    label_groups,
)
from ptnet.tools.diagnosis.manoeuvres import MANOEUVRES, classify_manoeuvres
from tests.conftest import CONF_DIR
from tests.test_av2 import samples_root  # noqa: F401 (fixture: skips without the recordings)
from tests.test_real_data import real_data_overrides

# ruff: noqa: F811 (the imported fixture is a parameter of the tests)

DT = 0.1
STEPS = 60


def drive(speeds: torch.Tensor, curvatures: torch.Tensor):
    """Future ``(positions [T, 2], headings [T])`` of a point starting at the origin along +x,
    integrating ``speeds [T]`` (m/s) and ``curvatures [T]`` (1/m) step by step."""
    headings = torch.cumsum(speeds * curvatures * DT, 0, dtype=torch.float64)
    previous = torch.cat([torch.zeros(1, dtype=torch.float64), headings[:-1]])
    steps = torch.stack([torch.cos(previous), torch.sin(previous)], -1) * speeds[:, None] * DT
    return torch.cumsum(steps, 0), headings


def classify_one(speeds, curvatures=None, positions=None, headings=None, map_free=False) -> str:
    speeds = torch.as_tensor(speeds, dtype=torch.float64)
    if positions is None:
        curvatures = torch.zeros(STEPS) if curvatures is None else curvatures
        positions, headings = drive(speeds, curvatures)
    classes = classify_manoeuvres(
        positions[None], headings[None], speeds[None], speeds[:1], torch.tensor([map_free])
    )
    return MANOEUVRES[int(classes[0])]


CRUISE = torch.full((STEPS,), 10.0)


def test_straight_cruise_is_straight():
    assert classify_one(CRUISE) == "straight"


def test_arc_of_90_degrees_is_a_left_or_right_turn_by_its_sign():
    # 60 m at 10 m/s on a 1/38 m arc: 1.58 rad
    assert classify_one(CRUISE, torch.full((STEPS,), 1 / 38)) == "left_turn"
    assert classify_one(CRUISE, torch.full((STEPS,), -1 / 38)) == "right_turn"


def test_gentle_curve_with_5_m_of_lateral_offset_is_straight_not_a_lane_change():
    # 60 m on a 320 m radius: 0.19 rad (a lane change's heading) and 5.5 m to the left, all of
    # it explained by the arc
    positions, headings = drive(CRUISE.double(), torch.full((STEPS,), 1 / 320))
    assert positions[-1, 1] > 5.4
    assert classify_one(CRUISE, positions=positions, headings=headings) == "straight"


def test_cosine_lane_change_of_3_5_m_is_a_lane_change():
    x = torch.arange(1, STEPS + 1, dtype=torch.float64)  # 10 m/s, 1 m per step
    y = 1.75 * (1 - torch.cos(math.pi * torch.clamp(x / 40, max=1)))
    headings = torch.atan(1.75 * math.pi / 40 * torch.sin(math.pi * torch.clamp(x / 40, max=1)))
    positions = torch.stack([x, y], -1)
    assert classify_one(CRUISE, positions=positions, headings=headings) == "lane_change"


def test_braking_to_a_stop_and_pulling_away_is_stop_and_go():
    speeds = torch.cat([torch.linspace(8, 0, 20), torch.zeros(10), torch.linspace(0, 6, 30)])
    assert classify_one(speeds) == "stop_and_go"
    assert classify_one(torch.full((STEPS,), 0.3)) == "straight", "never moving is no stop-and-go"


def test_map_free_label_wins_over_the_shape_of_the_future():
    assert classify_one(CRUISE, torch.full((STEPS,), 1 / 38), map_free=True) == "map_free"


def test_heading_change_is_unwrapped_past_pi():
    # a U-turn whose relative headings are wrapped to (-pi, pi]: still a left turn
    positions, headings = drive(
        torch.full((STEPS,), 5.0, dtype=torch.float64), torch.full((STEPS,), 0.12)
    )
    wrapped = torch.remainder(headings + math.pi, 2 * math.pi) - math.pi
    assert headings[-1] > math.pi and wrapped[-1] < 0
    assert (
        classify_one(torch.full((STEPS,), 5.0), positions=positions, headings=wrapped)
        == "left_turn"
    )


def test_ground_truth_profile_moves_the_speed_through_the_future_speeds():
    profile = ground_truth_accelerations(
        torch.tensor([[11.0, 11.0, 10.5]]), torch.tensor([10.0]), 0.1
    )
    torch.testing.assert_close(profile, torch.tensor([[10.0, 0.0, -5.0]]))


def test_label_groups_gather_the_map_free_reasons():
    kinds = torch.tensor([LABEL_KINDS.index(k) for k in LABEL_KINDS])
    groups = [LABEL_GROUPS[g] for g in label_groups(kinds)]
    assert groups == ["lane", "lane_change", *["map_free"] * 5, "none"]  # off_lane among them


def arc_path(curvature: float, lateral: float = 0.0) -> torch.Tensor:
    """``[P, 2]`` path at 1 m spacing from 5 m behind the actor, bending at ``curvature`` (1/m)
    from the actor on, ``lateral`` metres to its left."""
    length = torch.arange(0.0, 156.0, dtype=torch.float64)
    heading = curvature * length
    ahead = torch.stack(
        [torch.cumsum(torch.cos(heading), 0), torch.cumsum(torch.sin(heading), 0)], -1
    )
    ahead = ahead - ahead[:1]
    behind = torch.stack(
        [torch.arange(-5.0, 0.0, dtype=torch.float64), torch.zeros(5, dtype=torch.float64)], -1
    )
    return torch.cat([behind, ahead]) + torch.tensor([0.0, lateral], dtype=torch.float64)


FRAME_FIELDS = ("goal_normals", "goal_stations", "goal_start_offset")


def batch_of(paths, match, future, future_heading, future_speed, current_speed) -> Batch:
    """A :class:`Batch` with the fields the floor reads, zeros elsewhere."""
    size, goals = match.shape
    zeros = torch.zeros(size, dtype=torch.float64)
    return Batch(
        history=torch.zeros(size, 2, 2, dtype=torch.float64),
        actor_features=torch.zeros(size, 1),
        current_speed=current_speed,
        current_accel=zeros,
        future=future,
        future_exact=future.double(),
        future_heading=future_heading,
        future_speed=future_speed,
        goal_paths=paths,
        goal_features=torch.zeros(size, goals, 1),
        goal_mask=torch.ones(size, goals, dtype=torch.bool),
        goal_match=match,
        goal_is_map_free=torch.zeros(size, goals, dtype=torch.bool),
        goal_lane_width=torch.full((size, goals), 3.5),
        **dict(zip(FRAME_FIELDS, goal_frame(paths), strict=True)),
        leader_gap=torch.full((size, goals), 60.0),
        leader_speed=torch.zeros(size, goals),
        leader_accel=torch.zeros(size, goals),
        leader_present=torch.zeros(size, goals, dtype=torch.bool),
        edge_features=torch.zeros(size, goals, STEPS, 2),
        origin=torch.zeros(size, 2),
        yaw=zeros,
        scene=torch.zeros(size, dtype=torch.long),
        population=torch.ones(size, dtype=torch.int8),
        fallback=torch.zeros(size, dtype=torch.int8),
        has_future=torch.ones(size, dtype=torch.bool),
    )


@pytest.fixture(scope="module")
def decoder() -> PurePursuitDecoder:
    return PurePursuitDecoder(output_dt=DT, sim_dt=DT, lookahead=10.0, max_curvature=0.3).eval()


@pytest.mark.parametrize("curvature, tolerance", [(0.0, 1e-9), (1 / 60, 1e-3), (1 / 20, 5e-3)])
def test_floor_is_zero_for_a_future_the_decoder_drove_itself(decoder, curvature, tolerance):
    """Actor 0's future is the decoder's rollout of a known profile along its path 0; its path
    1, 3.5 m to the left, is labelled too and must not be the best; actor 1 has no label."""
    path = arc_path(curvature)
    paths = torch.stack([path, arc_path(curvature, lateral=3.5)])[None].expand(2, -1, -1, -1)
    profile = torch.cat([torch.full((20,), 1.0), torch.zeros(20), torch.full((20,), -1.5)])
    speed = torch.tensor([8.0, 8.0], dtype=torch.float64)
    with torch.no_grad():
        truth = decoder(paths[:, :1], profile.expand(2, 1, 1, -1).double(), speed)
    match = torch.tensor([[True, True], [False, False]])
    batch = batch_of(
        paths,
        match,
        truth.positions[:, 0, 0],
        truth.headings[:, 0, 0],
        truth.speeds[:, 0, 0],
        speed,
    )
    floor = decoder_floor(decoder, batch)
    assert floor.ade[0] < tolerance and floor.fde[0] < 2 * tolerance
    assert floor.ade[1].isnan() and floor.fde[1].isnan()


@pytest.mark.parametrize("curvature", [0.0, 1 / 30])
def test_fitted_offsets_take_the_floor_of_a_driver_who_keeps_left_in_the_lane(decoder, curvature):
    """Actor 0 drives 1.2 m left of its path's centreline, then drifts back to 0.3 m from
    40 m on: the goal path's own floor keeps the cross-track error the fitted offsets remove."""
    path = arc_path(curvature)
    shifted = OffsetProfile()(
        path[None, None],
        OffsetProfile().raw_values(
            torch.zeros(1, 1, dtype=torch.float64),
            torch.tensor([[[[1.2, 1.2, 1.0, 0.3, 0.3]]]], dtype=torch.float64),
            torch.full((1, 1), 3.5, dtype=torch.float64),
        ),
        torch.full((1, 1), 3.5, dtype=torch.float64),
    )[0, 0]
    profile = torch.full((1, 1, 1, STEPS), 0.5, dtype=torch.float64)
    speed = torch.tensor([8.0], dtype=torch.float64)
    with torch.no_grad():
        truth = decoder(shifted[None], profile, speed)
    batch = batch_of(
        path[None, None],
        torch.tensor([[True]]),
        truth.positions[:, 0, 0],
        truth.headings[:, 0, 0],
        truth.speeds[:, 0, 0],
        speed,
    )
    plain = decoder_floor(decoder, batch)
    fitted = fitted_offset_floor(decoder, OffsetProfile(), batch)
    assert plain.ade[0] > 0.5 and plain.cte_share[0] > 0.4
    assert fitted.ade[0] < 0.1 * plain.ade[0]
    assert fitted.cte[0] < plain.cte[0]


def test_ground_truth_knot_curvatures_measure_the_drive_and_hold_past_its_end():
    speeds = torch.full((STEPS,), 8.0, dtype=torch.float64)
    curvatures = torch.where(torch.arange(STEPS) < 30, 0.0, 0.1).double()  # from 24 m on
    positions, _ = drive(speeds, curvatures)
    measured = ground_truth_knot_curvatures(positions[None], torch.tensor([0.0, 10, 35, 80]))
    # windows 5-22.5 m (straight), 22.5-48 m (travelled: 48 m, mostly the 0.1 1/m arc), past
    assert measured[0, 0].abs() < 1e-6
    assert 0.08 < measured[0, 1] < 0.1 and measured[0, 2] == measured[0, 1]


@pytest.mark.parametrize("turn", [0.12, -0.08])
def test_the_learned_map_free_family_takes_the_floor_of_a_turn_off_the_arc(decoder, turn):
    """A map-free-labelled actor drives straight for 15 m, then turns at ``turn`` 1/m: the fixed
    (straight) arc leaves metres of error, the fitted curvature profile a fraction."""
    path = arc_path(0.0)
    speeds = torch.linspace(6.0, 8.0, STEPS, dtype=torch.float64)
    curvatures = torch.where(torch.cumsum(speeds * DT, 0) < 15.0, 0.0, turn).double()
    future, headings = drive(speeds, curvatures)

    def labelled(map_free: bool):
        batch = batch_of(
            path[None, None],
            torch.tensor([[True]]),
            future[None],
            headings[None],
            speeds[None],
            speeds[:1],
        )
        batch.goal_is_map_free[:] = map_free
        return batch

    batch = labelled(map_free=True)
    fixed = decoder_floor(decoder, batch)
    learned = decoder_floor(decoder, batch, CurvatureProfile())
    offsets = fitted_offset_floor(decoder, OffsetProfile(), batch, map_free=CurvatureProfile())
    assert fixed.ade[0] > 3.0
    assert learned.ade[0] < 0.1 * fixed.ade[0]
    torch.testing.assert_close(offsets.ade, learned.ade)
    lane = labelled(map_free=False)  # a lane label: the learned map-free family leaves it
    torch.testing.assert_close(decoder_floor(decoder, lane, CurvatureProfile()).ade, fixed.ade)


def test_summary_of_actors_without_labels_has_no_floor_but_counts_them():
    none = LABEL_GROUPS.index("none")
    actors = {
        "manoeuvre": torch.tensor([0, 0, 1]),
        "label": torch.tensor([none, none, none]),
        "label_kind": torch.full((3,), LABEL_KINDS.index("no_future")),
        **{name: torch.full((3,), torch.nan) for name in FLOOR_FIELDS},
    }
    rows = floor_rows(actors)
    assert rows["all"]["labelled"] == 0 and rows["all"]["ade_mean"] is None
    assert rows["straight"]["share"] == pytest.approx(2 / 3)
    assert rows["all"]["label_share"]["none"] == 1.0
    assert (
        rows["lane_labelled"]["actors"] == 0 and rows["lane_labelled"]["label_share"]["lane"] == 0
    )


def test_speed_rows_split_the_actors_by_current_speed():
    lane = LABEL_GROUPS.index("lane")
    actors = {
        "manoeuvre": torch.zeros(4, dtype=torch.long),
        "speed": torch.tensor([0.0, 4.0, 5.0, 12.0]),
        "label": torch.full((4,), lane),
        "label_kind": torch.full((4,), LABEL_KINDS.index("lane")),
        **{name: torch.tensor([1.0, 2.0, 4.0, 8.0]) for name in FLOOR_FIELDS},
    }
    rows = floor_rows(actors, (3.0, 6.0))
    assert [rows[f"speed {band}"]["actors"] for band in ("0-3", "3-6", "6-inf")] == [1, 2, 1]
    assert rows["speed 3-6"]["ade_mean"] == pytest.approx(3.0)
    assert rows["speed 6-inf"]["fde_mean"] == pytest.approx(8.0)
    table = format_table(rows)
    rules = [line for line in table.splitlines() if set(line) == {"-"}]
    assert "speed 3-6" in table and len(rules) == 3  # under the header, above all, above speeds
    with pytest.raises(ValueError, match="model.module.speed_bands"):
        floor_rows(actors, (6.0, 3.0))


QUICK_TOWN = [
    "data=synthetic_quick",
    "data.source.config.num_logs=4",
    "data.source.config.log_duration=14",
    "data.source.config.vehicles_per_log=10",
    "data.preprocess_workers=0",
]
"""The quick town cut to 4 short logs (seconds to build)."""


@pytest.fixture(scope="module")
def diagnose_config(tmp_path_factory):
    """Composes the diagnose config (on the ``data`` overrides, the quick town's by default)
    with outputs and a shared sample cache in a temporary folder; each call gets its own
    output dir."""
    root = tmp_path_factory.mktemp("diagnose")
    runs = iter(range(1000))

    def make(*overrides: str, data: list[str] = QUICK_TOWN) -> DictConfig:
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            cfg = compose(config_name="diagnose", overrides=[*data, *overrides])
        with open_dict(cfg):
            cfg.paths.root_dir = str(root)
            cfg.paths.output_dir = str(root / f"run{next(runs)}")
            cfg.paths.cache_dir = str(root / "cache")
        return cfg

    yield make
    GlobalHydra.instance().clear()


def test_command_on_the_quick_town_writes_every_class_and_the_table(diagnose_config):
    cfg = diagnose_config()
    report = run(cfg)
    written = json.loads((Path(cfg.paths.output_dir) / "diagnose.json").read_text())
    assert written == report
    speeds = [f"speed {band}" for band in ("0-0.5", "0.5-3", "3-6", "6-20", "20-inf")]
    assert list(written["rows"]) == [*MANOEUVRES, "all", "lane_labelled", *speeds]
    assert (
        sum(written["rows"][name]["actors"] for name in speeds) == written["rows"]["all"]["actors"]
    )
    assert set(written) == {
        "split",
        "profile",
        "decoder",
        "lateral_offset",
        "map_free_path",
        "thresholds",
        "rows",
        "logs",
        "lane_misses",
    }
    assert_lane_misses_match_the_log_shares(written, Path(cfg.paths.output_dir))
    fitted = written["rows"]["lane_labelled"]["fitted_offsets"]
    assert fitted["ade_mean"] <= written["rows"]["lane_labelled"]["ade_mean"]
    assert 0 <= fitted["cte_share"] <= 1
    assert (Path(cfg.paths.output_dir) / "label_audit.png").stat().st_size > 0
    assert written["decoder"]["lookahead"] == 10.0
    rows = written["rows"]
    assert sum(rows[name]["share"] for name in MANOEUVRES) == pytest.approx(1.0)
    assert sum(rows[name]["actors"] for name in MANOEUVRES) == rows["all"]["actors"] > 0
    assert set(rows["all"]["label_share"]) == set(LABEL_GROUPS)
    assert set(rows["all"]["label_kind_share"]) == set(LABEL_KINDS)
    assert 0 <= rows["lane_labelled"]["ade_mean"] <= rows["lane_labelled"]["ade_p90"]
    table = (Path(cfg.paths.output_dir) / "diagnose.txt").read_text()
    assert "lane_labelled" in table and "map_free" in table
    assert written["map_free_path"]["family"] == "learned" and "(learned)" in table
    assert written["map_free_path"]["settings"]["max_curvature"] == 0.2


def assert_lane_misses_match_the_log_shares(report: dict, output_dir: Path) -> None:
    """The listed lane misses are the futures on the lanes without a lane label that the
    per-log shares count, and they are drawn where there are any."""
    misses = report["lane_misses"]
    for log_id, row in report["logs"].items():
        mine = [miss for miss in misses if miss["log"] == log_id]
        shares = row["label_kind_share"]
        for reason in LANE_MISS_KINDS:
            listed = sum(miss["reason"] == reason for miss in mine)
            assert listed == round(shares[reason] * row["actors"])
        on_lanes = 1 - shares["off_map"] - shares["off_lane"] - shares["no_future"]
        lane = shares["lane"] + shares["lane_change"]
        assert len(mine) == round((on_lanes - lane) * row["actors"])
    assert all(miss["speed"] >= 0 and miss["scene"] and miss["track"] for miss in misses)
    assert (output_dir / "lane_misses.png").exists() == bool(misses)


def test_on_the_shared_sensor_logs_the_lane_labels_hold_and_the_misses_are_listed(
    diagnose_config, samples_root
):
    """The shared AV2 sensor logs (issue 36's acceptance: at least 95 % of each log's futures
    on the lanes lane-labelled, measured 100 % and 97.3 % on 2026-12-24, and the map-free floor
    at most 0.87 m, measured 0.187 m): guards against a change that labels fewer real futures
    or loses the learned map-free fit."""
    cfg = diagnose_config(data=real_data_overrides("av2_sensor", samples_root))
    report = run(cfg)
    assert_lane_misses_match_the_log_shares(report, Path(cfg.paths.output_dir))
    assert len(report["logs"]) == 2
    for row in report["logs"].values():
        assert row["lane_label_share_on_lanes"] >= 0.95
    assert report["rows"]["map_free"]["ade_mean"] <= 0.87
    assert {miss["reason"] for miss in report["lane_misses"]} <= set(LANE_MISS_KINDS)


def test_without_the_learned_map_free_path_the_floor_is_the_fixed_arcs(diagnose_config):
    cfg = diagnose_config("model.map_free_path.enabled=false")
    report = run(cfg)
    assert report["map_free_path"] == {
        "family": "fixed_arc",
        "description": "the sample's fixed map-free arc",
        "settings": None,
    }
    assert "(fixed_arc)" in (Path(cfg.paths.output_dir) / "diagnose.txt").read_text()


def test_decoder_settings_and_split_are_overridable(diagnose_config):
    everything = run(diagnose_config())["rows"]["all"]
    short = run(diagnose_config("split=test", "model.decoder.lookahead=5"))
    assert short["decoder"]["lookahead"] == 5.0
    assert 0 < short["rows"]["all"]["actors"] < everything["actors"]


def test_empty_split_stops_with_a_message_naming_it(diagnose_config):
    with pytest.raises(ValueError, match="no actor sample in the test split"):
        run(diagnose_config("split=test", "data.test_fraction=0"))


def test_model_without_a_decoder_stops_with_a_message(diagnose_config):
    with pytest.raises(ValueError, match="model=cv has no model.decoder"):
        run(diagnose_config("model=cv"))
