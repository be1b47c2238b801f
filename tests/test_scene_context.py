"""Scene context (:mod:`ptnet.data.samples.scene`): neighbours and lane pieces per actor, in its
frame, from the history alone, with gaps, NaNs and empty scenes handled and counted."""

from __future__ import annotations

import numpy as np
import pytest

from ptnet.data.handbuilt import straight, t_junction_lanes, track
from ptnet.data.samples.scene import AGENT_TYPES, SceneConfig, lane_pieces, scene_context
from ptnet.data.scenario import Lane, Scenario, ScenarioError

DT, HISTORY, FUTURE = 0.1, 20, 30


def _line(start, velocity, steps=HISTORY + FUTURE + 1):
    t = DT * np.arange(steps)
    return np.asarray(start, float) + t[:, None] * np.asarray(velocity, float)


def _scenario(tracks, lanes=None) -> Scenario:
    return Scenario(
        id="scene",
        log_id="log0",
        dt=DT,
        current_index=HISTORY,
        lanes=t_junction_lanes() if lanes is None else lanes,
        tracks=tracks,
    )


ENABLED = SceneConfig(enabled=True)


def _context(scenario, actors, config=ENABLED, lane_radius=60.0):
    c = scenario.current_index
    origin = np.stack([a.position[c] for a in actors])
    yaw = np.array([a.heading[c] for a in actors])
    return scene_context(scenario, actors, origin, yaw, HISTORY, lane_radius, config)


def test_a_neighbour_is_seen_in_the_actors_frame_nearest_first_and_never_itself():
    ego = track("ego", _line([0, -80], [0, 8]), DT)  # heading north
    ahead = track("ahead", _line([0, -50], [0, 8]), DT)  # 30 m ahead, same speed
    beside = track("beside", _line([3, -80], [0, 8]), DT, kind="bus")  # 3 m to the east
    far = track("far", _line([200, 0], [1, 0]), DT)
    fields, counts = _context(_scenario([ego, ahead, beside, far]), [ego])
    valid = fields["neighbour_valid"][0]
    assert valid[:2].all() and not valid[2:].any()  # far is out of range, ego is not its own
    now = fields["neighbours"][0, :, -1]
    # nearest first: the bus 3 m to the right (negative y in the actor frame), then the car
    np.testing.assert_allclose(now[0, :2], [0.0, -3.0], atol=1e-4)
    np.testing.assert_allclose(now[1, :2], [30.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(now[1, 2:], [0.0, 8.0, 0.0], atol=1e-4)  # heading 0, vx = 8
    assert fields["neighbour_type"][0, 0] == AGENT_TYPES.index("bus")
    assert counts["neighbours"] == 2 and counts["actors_alone"] == 0
    assert fields["neighbours"].shape == (1, 16, HISTORY + 1, 5)


def test_only_the_history_enters_a_neighbours_future_changes_nothing():
    ego = track("ego", _line([0, -80], [0, 8]), DT)
    other = track("other", _line([0, -50], [0, 8]), DT)
    changed = track("other", other.position.copy(), DT)
    changed.position[HISTORY + 1 :] += 40.0
    changed.valid[HISTORY + 1 :] = False
    before, _ = _context(_scenario([ego, other]), [ego])
    after, _ = _context(_scenario([ego, changed]), [ego])
    for name in before:
        np.testing.assert_array_equal(before[name], after[name], err_msg=name)


def test_a_scenario_refuses_a_nan_in_a_neighbours_state_naming_the_track():
    """The sources skip and count such a record (RecordError); the scene never sees it."""
    ego = track("ego", _line([0, -80], [0, 8]), DT)
    other = track("other", _line([0, -60], [0, 8]), DT)
    other.position[8] = np.nan
    with pytest.raises(ScenarioError, match="track 'other'.position"):
        _scenario([ego, other])


def test_gaps_and_nans_in_a_neighbours_history_are_masked_zeroed_and_counted():
    ego = track("ego", _line([0, -80], [0, 8]), DT)
    other = track("other", _line([0, -60], [0, 8]), DT)
    other.valid[3:6] = False  # a gap of 3 history steps
    scenario = _scenario([ego, other])
    other.position[8] = np.nan  # past the scenario's checks: the scene context guards itself
    other.heading[9] = np.inf
    fields, counts = _context(scenario, [ego])
    valid = fields["neighbour_valid"][0, 0]
    assert not valid[[3, 4, 5, 8, 9]].any() and valid.sum() == HISTORY + 1 - 5
    assert np.isfinite(fields["neighbours"]).all()
    assert (fields["neighbours"][0, 0, [3, 4, 5, 8, 9]] == 0).all()
    assert counts["neighbour_steps_not_finite"] == 2
    assert counts["neighbour_steps_missing"] == 5  # the gap and the two non-finite steps


def test_a_neighbour_seen_only_earlier_is_placed_by_its_last_position():
    ego = track("ego", _line([0, -80], [0, 8]), DT)
    left = track("left", _line([0, -70], [0, 8]), DT)
    left.valid[HISTORY - 4 :] = False  # gone for the last 4 history steps and after
    fields, _ = _context(_scenario([ego, left]), [ego])
    valid = fields["neighbour_valid"][0, 0]
    assert valid[: HISTORY - 4].all() and not valid[HISTORY - 4 :].any()


def test_the_cap_keeps_the_nearest_and_counts_the_rest():
    ego = track("ego", _line([0, -80], [0, 8]), DT)
    others = [track(f"o{k}", _line([5.0 * (k + 1), -80], [0, 8]), DT) for k in range(6)]
    config = SceneConfig(enabled=True, max_agents=4)
    fields, counts = _context(_scenario([ego, *others]), [ego], config)
    lateral = fields["neighbours"][0, :, -1, 1]
    np.testing.assert_allclose(lateral, [-5, -10, -15, -20], atol=1e-4)
    assert counts["neighbours_beyond_cap"] == 2


def test_an_actor_alone_with_no_lane_in_range_gets_empty_masks_and_is_counted():
    ego = track("ego", _line([500, 500], [0, 8]), DT)
    fields, counts = _context(_scenario([ego]), [ego])
    assert not fields["neighbour_valid"].any() and not fields["lane_piece_valid"].any()
    assert counts["actors_alone"] == 1
    assert np.isfinite(fields["lane_pieces"]).all()


def test_lane_pieces_are_at_most_the_piece_length_and_cover_the_whole_lane():
    lane = Lane("long", straight([0, 0], [0, 95]))
    config = SceneConfig(enabled=True, lane_piece_length=20.0, lane_points=5)
    pieces = lane_pieces(_scenario([], {"long": lane}), config)
    assert pieces.shape == (5, 5, 2)  # 95 m in 5 pieces of 19 m
    lengths = np.linalg.norm(np.diff(pieces, axis=1), axis=-1).sum(-1)
    np.testing.assert_allclose(lengths, 19.0, atol=1e-6)
    np.testing.assert_allclose(pieces[0, 0], [0, 0]) and np.testing.assert_allclose(
        pieces[-1, -1], [0, 95]
    )


def test_lanes_are_in_the_actors_frame_nearest_first_within_the_radius():
    ego = track("ego", _line([0, -80], [0, 8]), DT)  # on the stem, heading north
    fields, _ = _context(_scenario([ego]), [ego], lane_radius=15.0)
    lanes, valid = fields["lane_pieces"][0], fields["lane_piece_valid"][0]
    assert valid.any() and not valid.all()
    # the stem runs along the actor's heading: x varies, y stays 0 in its frame
    np.testing.assert_allclose(lanes[valid][..., 1], 0.0, atol=1e-4)
    nearest = np.linalg.norm(lanes[valid], axis=-1).min(-1)
    assert (np.diff(nearest) >= -1e-6).all() and nearest.max() <= 15.0 + 1e-4


@pytest.mark.parametrize(
    "setting, value",
    [("agent_radius", 0.0), ("agent_radius", float("nan")), ("max_agents", 0), ("lane_points", 1)],
)
def test_a_bad_scene_setting_is_refused_naming_it(setting, value):
    with pytest.raises(ValueError, match=f"data.samples.scene.{setting}"):
        SceneConfig(**{setting: value})
