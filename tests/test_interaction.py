"""Interaction features: the nearest actor ahead on each goal path and the actors about to
enter its junction conflict area, from the present only."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ptnet.contracts.leader import LeaderState
from ptnet.data.batch import Batch
from ptnet.data.features import (
    CONFLICT_FEATURES,
    FEATURE_SCALE,
    INTERACTION_FEATURES,
    LEADER_FEATURES,
    feature_dims,
)
from ptnet.data.handbuilt import branch_goals, stopped_car_scene, track
from ptnet.data.samples.builder import SampleBuilder, build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.scenario import Scenario
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.heads.temporal_profile import TemporalProfileHead
from ptnet.models.nets.ptnet import PTNet

CONFIG = SampleConfig(interaction=True)
HISTORY, FUTURE, DT = 20, 60, 0.1


def _crossing_car_scene(
    eastward: bool = True, future_shift: float = 0.0, marks_intersection: bool = True
) -> Scenario:
    """The actor of :func:`stopped_car_scene` (no parked car) and a car on the east-west
    road's centerline (y = 0), at x = -34 m now, driving east at 10 m/s towards the junction
    (or west, away from it), context only; its positions after the current step moved by
    ``future_shift``."""
    scene = stopped_car_scene(None, marks_intersection=marks_intersection)
    t = DT * np.arange(-HISTORY, FUTURE + 1)
    x = -34.0 + (10.0 if eastward else -10.0) * t
    crossing = track("crossing", np.stack([x, np.zeros_like(t)], axis=-1), DT)
    moved = crossing.position.copy()
    moved[HISTORY + 1 :, 0] += future_shift  # velocities stay those of the unmoved track
    crossing = dataclasses.replace(crossing, position=moved, predict=False)
    return dataclasses.replace(scene, tracks=[*scene.tracks, crossing])


def _conflict_columns(samples, actor: int = 0) -> np.ndarray:
    """``[G, 4]`` the conflict columns (distance to the area m, has-area, time until another
    actor is in it s, has-conflicting-actor) of one actor."""
    goal = samples.tensors["goal_features"][actor, :, -CONFLICT_FEATURES:].numpy()
    return goal * np.array([FEATURE_SCALE, 1.0, 1.0, 1.0])


LEADER_FIELDS = ("leader_gap", "leader_speed", "leader_accel", "leader_present")


def _leaders(samples, actor: int = 0) -> LeaderState:
    """``[G]`` each: the leader fields (gap m, speed m/s, accel m/s^2, present) of one actor."""
    return LeaderState(*(samples.tensors[name][actor].numpy() for name in LEADER_FIELDS))


def test_a_stopped_car_on_one_branch_is_the_leader_of_that_branch_only():
    samples = build_samples([stopped_car_scene("right")], CONFIG, HISTORY, FUTURE, DT)
    leaders = _leaders(samples)
    right, left = branch_goals(samples)["right"], branch_goals(samples)["left"]
    assert leaders.present[right]
    assert abs(leaders.gap[right] - 15.0) < 0.5  # 5 m of stem + 10 m of the arc
    assert abs(leaders.speed[right]) < 1e-6 and abs(leaders.accel[right]) < 1e-6
    assert not leaders.present[left] and leaders.gap[left] == CONFIG.leader_reach
    mirrored = build_samples([stopped_car_scene("left")], CONFIG, HISTORY, FUTURE, DT)
    assert _leaders(mirrored).present[branch_goals(mirrored)["left"]]
    assert not _leaders(mirrored).present[branch_goals(mirrored)["right"]]


def test_the_goal_features_carry_the_leader_fields_scaled():
    """The leader columns of the goal features are the leader fields in the features' scales;
    padded slots have zero features and no leader."""
    scenes = [stopped_car_scene("right"), _crossing_car_scene()]
    samples = build_samples(scenes, CONFIG, HISTORY, FUTURE, DT)
    columns = samples.tensors["goal_features"][..., -INTERACTION_FEATURES:-CONFLICT_FEATURES]
    fields = torch.stack([samples.tensors[name].float() for name in LEADER_FIELDS], -1)
    mask = samples.tensors["goal_mask"]
    assert len(LEADER_FIELDS) == LEADER_FEATURES and samples.tensors["leader_present"].any()
    scale = torch.tensor([1 / FEATURE_SCALE, 1 / FEATURE_SCALE, 1.0, 1.0])
    torch.testing.assert_close(columns[mask], fields[mask] * scale)
    assert not columns[~mask].any() and not samples.tensors["leader_present"][~mask].any()
    assert torch.all(samples.tensors["leader_gap"][~mask] == CONFIG.leader_reach)


def test_without_the_features_no_goal_path_has_a_leader():
    samples = build_samples([stopped_car_scene("right")], SampleConfig(), HISTORY, FUTURE, DT)
    tensors = samples.tensors
    assert tensors["leader_gap"].shape == tensors["goal_mask"].shape
    assert tensors["leader_gap"].dtype == torch.float32 and tensors["leader_present"].dtype == (
        torch.bool
    )
    assert torch.all(tensors["leader_gap"] == SampleConfig().leader_reach)
    assert not tensors["leader_speed"].any() and not tensors["leader_accel"].any()
    assert not tensors["leader_present"].any()


def test_a_car_crossing_towards_the_junction_conflicts_with_the_branch_it_reaches_in_time():
    """Driving east along y = 0 from x = -34 m at 10 m/s, the crossing car comes within 2 m of
    the left connector after 2.5 s and of the right one only after 3.7 s, beyond the 3 s
    horizon; driving west, it enters neither."""
    samples = build_samples([_crossing_car_scene()], CONFIG, HISTORY, FUTURE, DT)
    conflicts = _conflict_columns(samples)
    right, left = branch_goals(samples)["right"], branch_goals(samples)["left"]
    np.testing.assert_allclose(conflicts[[left, right], 0], 5.0, atol=0.5)  # the stem's 5 m
    assert conflicts[left, 1] == 1.0 and conflicts[right, 1] == 1.0
    assert conflicts[left, 3] == 1.0 and conflicts[left, 2] == 2.5
    assert conflicts[right, 3] == 0.0 and conflicts[right, 2] == CONFIG.conflict_horizon
    away = build_samples([_crossing_car_scene(eastward=False)], CONFIG, HISTORY, FUTURE, DT)
    assert not _conflict_columns(away)[:, 3].any()


def test_an_actor_standing_on_the_path_is_its_leader_not_a_conflict():
    scene = stopped_car_scene("right", marks_intersection=True)
    samples = build_samples([scene], CONFIG, HISTORY, FUTURE, DT)
    right = branch_goals(samples)["right"]
    assert _leaders(samples).present[right]
    assert _conflict_columns(samples)[right, 1] == 1.0
    assert not _conflict_columns(samples)[:, 3].any()


def test_a_map_that_marks_no_intersections_gives_no_conflict_area_and_says_so():
    builder = SampleBuilder(CONFIG, HISTORY, FUTURE, DT)
    arrays, _ = builder.build(_crossing_car_scene(marks_intersection=False))
    conflicts = arrays["goal_features"][0, :, -CONFLICT_FEATURES:]
    assert not conflicts[:, 1].any() and not conflicts[:, 3].any()
    assert builder.summary.paths_with_conflict_area == 0
    assert builder.summary.scenarios_without_intersections == 1
    assert any("marks no intersection lanes" in line for line in builder.summary.lines())


def test_the_switch_adds_exactly_the_interaction_columns():
    plain = build_samples([stopped_car_scene()], SampleConfig(), HISTORY, FUTURE, DT)
    with_leaders = build_samples([stopped_car_scene()], CONFIG, HISTORY, FUTURE, DT)
    extra = with_leaders.tensors["goal_features"]
    assert extra.shape[-1] == feature_dims(CONFIG, HISTORY, FUTURE).goal
    assert extra.shape[-1] == plain.tensors["goal_features"].shape[-1] + INTERACTION_FEATURES
    torch.testing.assert_close(extra[..., :-INTERACTION_FEATURES], plain.tensors["goal_features"])


def test_the_summary_counts_the_goal_paths_with_an_actor_ahead():
    builder = SampleBuilder(CONFIG, HISTORY, FUTURE, DT)
    builder.build(stopped_car_scene())
    builder.build(_crossing_car_scene())
    assert builder.summary.paths_with_leader == 2  # the crossing car drives on the left path
    assert builder.summary.interaction_paths >= 4
    assert builder.summary.paths_with_conflict_area == 2  # both connectors of the second scene
    assert builder.summary.paths_with_conflict == 1
    lines = builder.summary.lines()
    assert any("goal paths with an actor ahead" in line for line in lines)
    assert any("junction conflict area: 2 of" in line for line in lines)


def _tiny_ptnet(config: SampleConfig) -> PTNet:
    torch.manual_seed(0)
    return PTNet(
        GoalGraphEncoder(feature_dims(config, HISTORY, FUTURE), hidden_dim=16, num_layers=2),
        TemporalProfileHead(16, FUTURE, temporal_modes=1),
        PurePursuitDecoder(output_dt=DT, implementation="reference"),
    ).eval()


def test_no_future_information_leaks_into_the_features_or_the_predictions():
    """Moving every other actor's future (the stopped leader's and the crossing car's) leaves
    the features, and so the predictions, as they were; the leader's present does change them
    (the test can fail)."""

    def scene(shift: float) -> Scenario:
        stopped = stopped_car_scene(future_shift=shift, marks_intersection=True)
        crossing = _crossing_car_scene(future_shift=shift).tracks[1]
        return dataclasses.replace(stopped, tracks=[*stopped.tracks, crossing])

    built = [build_samples([scene(shift)], CONFIG, HISTORY, FUTURE, DT) for shift in (0.0, 7.0)]
    assert _conflict_columns(built[0])[:, 3].any() and _leaders(built[0]).present.any()
    for key in ("goal_features", "actor_features", "edge_features", "goal_paths", *LEADER_FIELDS):
        torch.testing.assert_close(built[0].tensors[key], built[1].tensors[key], rtol=0, atol=0)
    net = _tiny_ptnet(CONFIG)
    with torch.no_grad():
        first, second = (net(Batch.from_tensors(b.tensors, slice(None))) for b in built)
    torch.testing.assert_close(first.trajectories, second.trajectories, rtol=0, atol=0)
    moved_now = scene(0.0)
    parked = moved_now.tracks[1]
    shifted = dataclasses.replace(parked, position=parked.position + np.array([0.0, 3.0]))
    present = dataclasses.replace(
        moved_now, tracks=[moved_now.tracks[0], shifted, *moved_now.tracks[2:]]
    )
    changed = build_samples([present], CONFIG, HISTORY, FUTURE, DT)
    assert not torch.equal(changed.tensors["goal_features"], built[0].tensors["goal_features"])


def test_the_standing_car_scene_has_the_requested_speed_past_braking_and_gap():
    scene = stopped_car_scene("left", speed=6.0, past_accel=-1.5, gap=30.0)
    actor, parked = scene.tracks
    c = scene.current_index
    speed = np.linalg.norm(np.diff(actor.position[: c + 1], axis=0), axis=1) / DT
    assert abs(speed[-1] - 6.0) < 0.1 and abs(speed[c - 20] - 9.0) < 0.1  # 2 s earlier
    samples = build_samples([scene], CONFIG, HISTORY, FUTURE, DT)
    left = branch_goals(samples)["left"]
    assert abs(_leaders(samples).gap[left] - 30.0) < 0.5
    assert np.all(parked.velocity == 0.0)
