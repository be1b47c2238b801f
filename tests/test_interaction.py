"""Interaction features: the nearest actor ahead on each goal path, from the present only."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ptnet.data.batch import Batch
from ptnet.data.features import FEATURE_SCALE, LEADER_FEATURES, feature_dims
from ptnet.data.samples.builder import SampleBuilder, build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.scenario import Scenario, Track
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.heads.temporal_profile import TemporalProfileHead
from ptnet.models.nets.ptnet import PTNet
from tests.lane_graphs import TURN_RADIUS, t_junction_lanes, track

CONFIG = SampleConfig(interaction=True)
HISTORY, FUTURE, DT = 20, 60, 0.1


def _stopped_car_scene(parked_on: str = "right", future_shift: float = 0.0) -> Scenario:
    """An actor driving north up the stem at 8 m/s, 5 m before the T-junction, and a car
    stopped 10 m into the ``parked_on`` connector (15 m ahead along that branch). The parked
    car's positions after the current step are moved by ``future_shift`` metres."""
    lanes = t_junction_lanes()
    steps = HISTORY + FUTURE + 1
    t = DT * np.arange(-HISTORY, FUTURE + 1)
    actor = np.stack([np.zeros_like(t), -TURN_RADIUS - 5.0 + 8.0 * t], axis=-1)
    sign = 1.0 if parked_on == "right" else -1.0  # the connector arcs' centres: x = +-10
    angle = np.pi - 1.0 if parked_on == "right" else 1.0  # 10 m (1 rad) into the arc
    centre = np.array([sign * TURN_RADIUS, -TURN_RADIUS])
    position = np.repeat(
        (centre + TURN_RADIUS * np.array([np.cos(angle), np.sin(angle)]))[None], steps, 0
    )
    position[HISTORY + 1 :] += future_shift
    heading = np.full(steps, np.pi / 2 - sign * 1.0)
    still = np.zeros((steps, 2))
    parked = Track("parked", "vehicle", position, heading, still, np.ones(steps, bool))
    return Scenario("stopped-car", "log0", DT, HISTORY, lanes, [track("car", actor, DT), parked])


def _leader_columns(samples, actor: int = 0) -> np.ndarray:
    """``[G, 4]`` the interaction columns (gap m, speed m/s, accel m/s^2, has) of one actor."""
    goal = samples.tensors["goal_features"][actor, :, -LEADER_FEATURES:].numpy()
    return goal * np.array([FEATURE_SCALE, FEATURE_SCALE, 1.0, 1.0])


def _branch(samples, actor: int, turn: str) -> int:
    """The goal index of the left or right branch (end point west or east of the stem)."""
    ends = samples.tensors["goal_paths"][actor, :, -1].numpy()  # actor frame: x north, y west
    mask = (
        samples.tensors["goal_mask"][actor].numpy()
        & ~samples.tensors["goal_is_map_free"][actor].numpy()
    )
    lateral = np.where(mask, ends[:, 1], np.nan)
    return int(np.nanargmax(lateral) if turn == "left" else np.nanargmin(lateral))


def test_a_stopped_car_on_one_branch_is_the_leader_of_that_branch_only():
    samples = build_samples([_stopped_car_scene("right")], CONFIG, HISTORY, FUTURE, DT)
    leaders = _leader_columns(samples)
    right, left = _branch(samples, 0, "right"), _branch(samples, 0, "left")
    assert leaders[right, 3] == 1.0
    assert abs(leaders[right, 0] - 15.0) < 0.5  # 5 m of stem + 10 m of the arc
    assert abs(leaders[right, 1]) < 1e-6 and abs(leaders[right, 2]) < 1e-6
    assert leaders[left, 3] == 0.0 and leaders[left, 0] == CONFIG.leader_reach
    mirrored = build_samples([_stopped_car_scene("left")], CONFIG, HISTORY, FUTURE, DT)
    assert _leader_columns(mirrored)[_branch(mirrored, 0, "left"), 3] == 1.0
    assert _leader_columns(mirrored)[_branch(mirrored, 0, "right"), 3] == 0.0


def test_the_switch_adds_exactly_the_interaction_columns():
    plain = build_samples([_stopped_car_scene()], SampleConfig(), HISTORY, FUTURE, DT)
    with_leaders = build_samples([_stopped_car_scene()], CONFIG, HISTORY, FUTURE, DT)
    extra = with_leaders.tensors["goal_features"]
    assert extra.shape[-1] == feature_dims(CONFIG, HISTORY, FUTURE).goal
    assert extra.shape[-1] == plain.tensors["goal_features"].shape[-1] + LEADER_FEATURES
    torch.testing.assert_close(extra[..., :-LEADER_FEATURES], plain.tensors["goal_features"])


def test_the_summary_counts_the_goal_paths_with_an_actor_ahead():
    builder = SampleBuilder(CONFIG, HISTORY, FUTURE, DT)
    builder.build(_stopped_car_scene())
    assert builder.summary.paths_with_leader == 1
    assert builder.summary.interaction_paths >= 2
    assert any("goal paths with an actor ahead" in line for line in builder.summary.lines())


def _tiny_ptnet(config: SampleConfig) -> PTNet:
    torch.manual_seed(0)
    return PTNet(
        GoalGraphEncoder(feature_dims(config, HISTORY, FUTURE), hidden_dim=16, num_layers=2),
        TemporalProfileHead(16, FUTURE, temporal_modes=1),
        PurePursuitDecoder(output_dt=DT, implementation="reference"),
    ).eval()


def test_no_future_information_leaks_into_the_features_or_the_predictions():
    """Moving every other actor's future leaves the features, and so the predictions, as they
    were; the leader's present does change them (the test can fail)."""
    scenes = [_stopped_car_scene(future_shift=shift) for shift in (0.0, 7.0)]
    built = [build_samples([scene], CONFIG, HISTORY, FUTURE, DT) for scene in scenes]
    for key in ("goal_features", "actor_features", "edge_features", "goal_paths"):
        torch.testing.assert_close(built[0].tensors[key], built[1].tensors[key], rtol=0, atol=0)
    net = _tiny_ptnet(CONFIG)
    with torch.no_grad():
        first, second = (net(Batch.from_tensors(b.tensors, slice(None))) for b in built)
    torch.testing.assert_close(first.trajectories, second.trajectories, rtol=0, atol=0)
    moved_now = _stopped_car_scene()
    parked = moved_now.tracks[1]
    shifted = dataclasses.replace(parked, position=parked.position + np.array([0.0, 3.0]))
    present = dataclasses.replace(moved_now, tracks=[moved_now.tracks[0], shifted])
    changed = build_samples([present], CONFIG, HISTORY, FUTURE, DT)
    assert not torch.equal(changed.tensors["goal_features"], built[0].tensors["goal_features"])
