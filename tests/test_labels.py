"""Labels that fit real lane keeping, lane-change goal paths and the turning map-free path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ptnet.data.geometry import polyline_curvature, to_frame
from ptnet.data.goal_paths import LaneIndex, generate_goal_paths, map_free_path
from ptnet.data.handbuilt import arc, straight, track
from ptnet.data.path_config import PathConfig
from ptnet.data.samples.builder import SampleBuilder
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.labels import LABEL_KINDS
from ptnet.data.scenario import Lane, Scenario
from tests.lane_graphs import (
    LANE_WIDTH,
    t_junction_scenario,
    two_lane_road_lanes,
    two_lane_scenario,
)


def build(scenario: Scenario, config: SampleConfig | None = None):
    builder = SampleBuilder(config or SampleConfig(), history_steps=20, future_steps=60, dt=0.1)
    arrays, _ = builder.build(scenario)
    return arrays, builder.summary


def smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 + u * (-15.0 + 6.0 * u))


def labelled(arrays) -> list[tuple[str, ...]]:
    """Kinds of the labelled goals of the first actor: lane, lane_change or map_free."""
    kinds = []
    for j in np.flatnonzero(arrays["goal_match"][0]):
        if arrays["goal_is_map_free"][0, j]:
            kinds.append("map_free")
        else:
            kinds.append("lane_change" if arrays["goal_is_lane_change"][0, j] else "lane")
    return kinds


def test_lane_change_path_blends_smoothly_into_the_neighbour_lane():
    scenario = two_lane_scenario(lambda t: np.zeros_like(t))
    position = np.array([50.0, 0.0])
    paths, counts = generate_goal_paths(
        LaneIndex(scenario), position, 0.0, 0.0, 10.0, 6.0, PathConfig()
    )
    (change,) = [p for p in paths if p.is_lane_change]
    assert change.lane_ids == ("left",) and counts.lane_change_paths == 1
    local = to_frame(change.points, position, 0.0)
    stations = PathConfig().stations
    assert np.abs(local[stations <= 0, 1]).max() < 1e-9  # on the own lane up to the actor
    np.testing.assert_allclose(local[stations >= 40.0, 1], LANE_WIDTH, atol=1e-9)  # 4 s at 10 m/s
    assert np.abs(polyline_curvature(change.points)).max() < 0.02
    without, _ = generate_goal_paths(
        LaneIndex(scenario), position, 0.0, 0.0, 10.0, 6.0, PathConfig(lane_changes=False)
    )
    assert not any(p.is_lane_change for p in without)


def test_a_lane_change_blends_from_the_own_path_that_runs_beside_the_target_lane():
    """The right lane splits 10 m ahead into a right turn (listed first) and a lane straight
    on; the change into the left lane, which runs straight on, starts from the straight own
    path, not from the turn, so it never swings right of the own lane on its way."""
    lanes = two_lane_road_lanes()
    lanes["right"] = replace(
        lanes["right"], centerline=straight((0, 0), (60, 0)), successors=("turn", "on")
    )
    lanes["turn"] = Lane("turn", arc((60, -10), 10.0, np.pi / 2, 0.0), predecessors=("right",))
    lanes["on"] = Lane("on", straight((60, 0), (300, 0)), predecessors=("right",))
    scenario = Scenario("split", "log0", 0.1, 0, lanes, [])
    position = np.array([50.0, 0.0])
    paths, _ = generate_goal_paths(LaneIndex(scenario), position, 0.0, 0.0, 12.0, 6.0, PathConfig())
    (change,) = [p for p in paths if p.is_lane_change and p.lane_ids == ("left",)]
    local = to_frame(change.points, position, 0.0)
    assert local[:, 1].min() > -1e-6  # never right of the own lane
    np.testing.assert_allclose(local[PathConfig().stations >= 48.0, 1], LANE_WIDTH, atol=1e-9)
    assert np.abs(polyline_curvature(change.points)).max() < 0.02


def test_a_vehicle_that_changes_lanes_is_labelled_with_the_lane_it_enters():
    arrays, summary = build(two_lane_scenario(lambda t: LANE_WIDTH * smoothstep(t / 3.5)))
    assert labelled(arrays) == ["lane_change"]
    assert LABEL_KINDS[arrays["label_kind"][0]] == "lane_change"
    assert summary.label_kinds["lane_change"] == 1


@pytest.mark.parametrize("drift", [0.0, 1.2, 1.6])
def test_drifting_within_the_lane_keeps_the_lane_label(drift):
    arrays, _ = build(two_lane_scenario(lambda t: drift * smoothstep(t / 6.0)))
    assert labelled(arrays) == ["lane"]
    assert LABEL_KINDS[arrays["label_kind"][0]] == "lane"


def test_cutting_a_right_turn_by_2_m_keeps_the_turn_label():
    scenario = t_junction_scenario("right")
    car = scenario.tracks[0]
    heading = car.heading
    inside = np.stack([np.sin(heading), -np.cos(heading)], -1)  # right of the direction
    turning = np.abs(np.gradient(np.unwrap(heading))) > 1e-3
    cut = 2.0 * np.convolve(turning.astype(float), np.ones(9) / 9, mode="same")
    cut[: scenario.current_index + 1] = 0.0
    position = car.position + cut[:, None] * inside
    assert cut.max() == pytest.approx(2.0)
    scenario = Scenario(
        scenario.id, scenario.log_id, 0.1, 20, scenario.lanes, [track("car", position, 0.1)]
    )
    arrays, _ = build(scenario)
    assert labelled(arrays) == ["lane"]
    assert np.flatnonzero(arrays["goal_match"][0]).tolist() == [
        1
    ]  # the right-turn path, not the left one


@pytest.mark.parametrize(
    "lateral, reason",
    [
        (lambda t: -3.0 * smoothstep(t / 2.0), "lateral"),
        (lambda t: -8.0 * smoothstep(t / 4.0), "off_map"),
    ],
)
def test_an_actor_without_a_lane_label_is_counted_under_its_reason(lateral, reason):
    arrays, summary = build(two_lane_scenario(lateral))
    assert labelled(arrays) == ["map_free"]
    assert LABEL_KINDS[arrays["label_kind"][0]] == reason
    assert summary.map_free_labels == 1 and summary.label_kinds[reason] == 1
    assert f"{reason} 100.0%" in summary.label_line()


def test_an_actor_far_from_lanes_is_counted_as_no_lane():
    scenario = two_lane_scenario(lambda t: np.zeros_like(t) - 20.0)
    arrays, summary = build(scenario, SampleConfig(off_map_margin=50.0))
    assert LABEL_KINDS[arrays["label_kind"][0]] == "no_lane"


def test_the_map_free_path_turns_on_the_arc_of_the_current_curvature():
    config = PathConfig()
    position = np.array([3.0, -2.0])
    straight = map_free_path(position, 0.5, config)
    turning = map_free_path(position, 0.5, config, curvature=0.05)
    capped = map_free_path(position, 0.5, config, curvature=1.0)
    stations = config.stations
    for path in (straight, turning, capped):
        np.testing.assert_allclose(path.points[stations == 0][0], position, atol=1e-9)
        steps = np.linalg.norm(np.diff(path.points, axis=0), axis=1)
        np.testing.assert_allclose(steps, config.spacing, atol=1e-3)  # chords of 1 m arcs
    local = to_frame(turning.points, position, 0.5)
    end = turning.points[-1] - turning.points[-2]
    assert np.arctan2(end[1], end[0]) == pytest.approx(0.5 + config.map_free_max_turn)
    # on the arc of radius 20 m up to the quarter turn (31.4 m), straight on from there
    on_arc = (stations >= 0) & (stations <= 20.0 * np.pi / 2)
    angle = 0.05 * stations[on_arc]
    expected = np.stack([np.sin(angle), 1.0 - np.cos(angle)], -1) / 0.05
    np.testing.assert_allclose(local[on_arc], expected, atol=1e-9)
    assert np.abs(polyline_curvature(capped.points)).max() <= config.map_free_max_curvature + 1e-3
    assert np.abs(to_frame(straight.points, position, 0.5)[:, 1]).max() < 1e-9
