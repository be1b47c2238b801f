import numpy as np
import pytest

from ptnet.data.handbuilt import track
from ptnet.data.samples.builder import SampleBuilder, build_samples, zero_jerk_rollout
from ptnet.data.samples.config import SampleConfig
from ptnet.data.scenario import Scenario, Track
from tests.lane_graphs import stem_scenario, t_junction_scenario


def build(scenario):
    builder = SampleBuilder(SampleConfig(), history_steps=20, future_steps=60, dt=0.1)
    return builder.build(scenario), builder.summary


@pytest.mark.parametrize("turn,expected_goal", [("left", 0), ("right", 1)])
def test_label_is_the_path_the_future_follows(turn, expected_goal):
    (arrays, _), summary = build(t_junction_scenario(turn))
    match = arrays["goal_match"][0]
    assert np.flatnonzero(match).tolist() == [expected_goal]
    assert summary.map_free_labels == 0


def test_future_off_every_lane_is_labelled_with_the_map_free_path():
    scenario = t_junction_scenario("right")
    car = scenario.tracks[0]
    position = car.position.copy()
    position[21:, 0] -= np.linspace(0, 6, 60)  # drifts 6 m left of every lane
    drifted = track("car", position, 0.1)
    scenario = Scenario(
        scenario.id, scenario.log_id, 0.1, 20, scenario.lanes, [drifted], scenario.traffic_controls
    )
    (arrays, _), summary = build(scenario)
    is_map_free = arrays["goal_is_map_free"][0]
    assert arrays["goal_match"][0].tolist() == is_map_free.tolist()
    assert summary.map_free_labels == 1


def test_samples_are_in_the_actor_frame():
    (arrays, _), _ = build(t_junction_scenario("right", speed=8.0))
    np.testing.assert_allclose(arrays["history"][0, -1], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(arrays["history"][0, 0], [-16.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(arrays["future"][0, 0], [0.8, 0.0], atol=1e-6)
    assert arrays["current_speed"][0] == pytest.approx(8.0)
    # the stop sign 30 m ahead on both map paths (feature scaled by 1/10), none on map-free
    stop_feature = arrays["goal_features"][0, :3, -6]
    np.testing.assert_allclose(stop_feature, [3.0, 3.0, -0.1], atol=1e-6)


def test_parked_other_type_and_incomplete_tracks_are_dropped_and_counted():
    scenario = t_junction_scenario()
    car = scenario.tracks[0]
    parked = track("parked", np.tile([[5.0, -50.0]], (81, 1)) + 0.01, 0.1)
    walker = track("walker", car.position + 3.0, 0.1, kind="pedestrian")
    valid = np.ones(81, bool)
    valid[70] = False
    gap = Track("gap", "vehicle", car.position, car.heading, car.velocity, valid)
    scenario = Scenario(
        scenario.id,
        "log0",
        0.1,
        20,
        scenario.lanes,
        [car, parked, walker, gap],
        scenario.traffic_controls,
    )
    (arrays, _), summary = build(scenario)
    assert summary.actors_dropped == {"parked": 1, "other_type": 1, "incomplete_track": 1}
    # the track lost in the future is evaluated (chosen from its history), not trained on
    assert arrays["track_id"] == ["car", "gap"]
    assert arrays["trainable"].tolist() == [True, False]
    assert arrays["population"].tolist() == [1, 1]
    assert arrays["has_future"].tolist() == [True, False]
    assert summary.not_evaluated == {"standing": 1, "other_type": 1}


def test_zero_jerk_rollout_stops_a_decelerating_actor():
    rollout = zero_jerk_rollout(np.array([10.0]), np.array([-5.0]), np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(rollout[0, :, 0], [7.5, 10.0, 10.0])
    np.testing.assert_allclose(rollout[0, :, 1], 0.0)


def test_bad_records_are_skipped_counted_and_named():
    good = t_junction_scenario()
    short = Scenario("short", "log1", 0.1, 5, good.lanes, good.tracks)
    wrong_dt = Scenario("coarse", "log2", 0.5, 20, good.lanes, good.tracks)
    items = [good, ("scenario_broken.parquet", "unreadable parquet"), short, wrong_dt]
    samples = build_samples(items, SampleConfig(), 20, 60, 0.1)
    assert len(samples) == 1
    summary = samples.summary
    assert summary.scenarios_read == 4
    assert sum(summary.scenarios_skipped.values()) == 3
    names = "\n".join(summary.skipped_names)
    assert "scenario_broken.parquet: unreadable parquet" in names
    assert "short: window exceeds" in names and "coarse: dt 0.5" in names


def test_no_usable_sample_is_an_error_that_says_why():
    with pytest.raises(ValueError, match="kept no sample"):
        build_samples([("a.parquet", "unreadable")], SampleConfig(), 20, 60, 0.1)


@pytest.mark.parametrize("drop", [False, True])
def test_infeasible_ground_truth_is_counted_and_dropped_on_request(drop):
    steady, harsh = stem_scenario(8.0, 0.0), stem_scenario(8.0, 10.0)  # 10 > 8 m/s^2
    samples = build_samples(
        [steady, harsh], SampleConfig(drop_infeasible_ground_truth=drop), 20, 60, 0.1
    )
    summary = samples.summary
    assert summary.ground_truth_checked == 2
    assert summary.ground_truth_violations["traversal_accel_max"] == 1
    assert summary.ground_truth_violations["curvature"] == 0
    assert summary.ground_truth_violation_rate("any") == 0.5
    assert "traversal_accel_max 50.00%" in "\n".join(summary.lines())
    assert int(samples.tensors["trainable"].sum()) == (1 if drop else 2)
    assert summary.actors_dropped["infeasible_ground_truth"] == (1 if drop else 0)
    assert len(samples) == 2  # both are evaluated: who is scored never depends on the future


@pytest.mark.parametrize(("limit", "kept"), [(70.0, 0), (90.0, 1)])
def test_a_teleport_jump_drops_the_actor_and_is_counted(limit, kept):
    scenario = t_junction_scenario()  # 8 m/s, 0.1 s steps
    car = scenario.tracks[0]
    position = car.position.copy()
    position[50:, 0] += 7.2  # one step of 0.8 m + 7.2 m sideways: about 72 m/s
    jumped = Track("car", "vehicle", position, car.heading, car.velocity, car.valid)
    scenario = Scenario(scenario.id, "log0", 0.1, 20, scenario.lanes, [jumped])
    builder = SampleBuilder(SampleConfig(max_step_speed=limit), 20, 60, 0.1)
    (arrays, _) = builder.build(scenario)
    assert arrays["trainable"].tolist() == [bool(kept)]
    assert builder.summary.actors_dropped["teleport"] == 1 - kept
    assert arrays["population"].tolist() == [1]  # the jump is in the future: still evaluated


def test_max_step_speed_must_be_positive():
    with pytest.raises(ValueError, match=r"^max_step_speed must be > 0"):
        SampleConfig(max_step_speed=0.0)
