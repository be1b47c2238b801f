"""The leader cap: PTNet's profiles capped so that every mode can stop behind the actor ahead on
its goal path, executed by Pure Pursuit and still feasible."""

from __future__ import annotations

import pytest
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate

from ptnet.contracts.leader import LeaderState
from ptnet.data.batch import Batch
from ptnet.data.features import feature_dims
from ptnet.data.handbuilt import branch_goals, stopped_car_scene
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.metrics.feasibility import feasibility_violations
from ptnet.models.decoders.leader_cap import LeaderCap, leader_cap, leader_travel
from ptnet.models.decoders.pure_pursuit import (
    POSITION_STEPS,
    PurePursuitDecoder,
    pure_pursuit_rollout,
)
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.heads.temporal_profile import TemporalProfileHead
from ptnet.models.nets.ptnet import PTNet
from ptnet.tools.interaction_check import progress

DT, STEPS = 0.1, 60
STANDOFF, BRAKING = 6.0, 4.0
CAP = LeaderCap(STANDOFF, BRAKING, DT, (-8.0, 8.0))


def _leader(gap, speed=0.0, accel=0.0, present=True) -> LeaderState:
    def row(value):
        return torch.tensor([[value]], dtype=torch.float64)

    return LeaderState(row(gap), row(speed), row(accel), torch.tensor([[present]]))


def _straight_rollout(
    commands: torch.Tensor, speed: float, implementation: str, position_step: str = "trapezoid"
):
    """Pure Pursuit of ``commands [1, 1, N, T]`` along the actor frame's x axis."""
    path = torch.stack([torch.linspace(0, 200, 201), torch.zeros(201)], -1).double()
    return pure_pursuit_rollout(
        path[None, None, None],
        commands,
        torch.tensor([[[speed]]], dtype=torch.float64),
        output_dt=DT,
        implementation=implementation,
        position_step=position_step,
    )


@pytest.mark.parametrize("position_step", POSITION_STEPS)
@pytest.mark.parametrize("implementation", ["reference", "fused"])
@pytest.mark.parametrize(
    "speed, leader, stop_at",
    [
        (8.0, _leader(15.0), 15.0),  # standing 15 m ahead
        (12.0, _leader(25.0, 10.0, -4.0), 25.0 + 12.5),  # braking to a stop after 12.5 m
        (3.0, _leader(7.0), 7.0),  # queued 7 m behind a standing car
    ],
)
def test_every_mode_stops_behind_the_leader_and_stays_feasible(
    implementation, position_step, speed, leader, stop_at
):
    """Profiles that would drive on (accelerating, holding, mildly braking) stop at least
    ``standoff`` behind where the leader stops, with either decoder step; the rollout's
    traversal acceleration stays within the feasibility limits and the curvature too."""
    commands = torch.tensor([2.0, 0.0, -0.5], dtype=torch.float64)[None, None, :, None]
    commands = commands.expand(1, 1, 3, STEPS)
    cap = LeaderCap(STANDOFF, BRAKING, DT, (-8.0, 8.0), position_step=position_step)
    capped = cap(commands, torch.tensor([speed], dtype=torch.float64), leader)
    rollout = _straight_rollout(capped, speed, implementation, position_step)
    travelled = rollout.positions[..., 0]
    assert torch.all(travelled[..., -1] <= stop_at - STANDOFF + 0.05), travelled[..., -1]
    assert torch.all(rollout.speeds[..., -1] < 1e-6)
    assert torch.all(rollout.accelerations >= -8.0)
    violations = feasibility_violations(
        rollout.positions,
        rollout.headings,
        torch.zeros(1, 1, 3, 2, dtype=torch.float64),
        torch.zeros(1, 1, 3, dtype=torch.float64),
        DT,
    )
    for key in ("curvature", "traversal_accel_min", "traversal_accel_max"):
        assert not violations[key].any(), key


def test_profiles_that_keep_their_distance_are_unchanged():
    commands = torch.linspace(-1.0, 1.0, STEPS, dtype=torch.float64).expand(1, 1, 2, STEPS)
    initial = torch.tensor([8.0], dtype=torch.float64)
    following = CAP(commands, initial, _leader(30.0, speed=10.0))
    assert torch.equal(following, commands)
    no_leader = CAP(commands, initial, _leader(15.0, present=False))
    assert torch.equal(no_leader, commands)
    blocked = CAP(commands, initial, _leader(15.0))
    assert not torch.equal(blocked, commands)


def test_the_cap_brakes_at_its_rate_as_late_as_it_can():
    """Holding 8 m/s 15 m behind a standing car: the command stays until the braking distance
    at 4 m/s^2 reaches the room left, then brakes at 4 m/s^2 to a stop."""
    commands = torch.zeros(1, 1, 1, STEPS, dtype=torch.float64)
    capped = CAP(commands, torch.tensor([8.0], dtype=torch.float64), _leader(15.0))[0, 0, 0]
    braking = capped[capped < 0]
    assert braking.min() >= -BRAKING - 1e-9
    torch.testing.assert_close(braking[1:-1], torch.full_like(braking[1:-1], -BRAKING))
    assert torch.all(capped[len(braking) + 5 :] == 0.0)  # standing, nothing to do


def test_gradients_pass_to_the_commands_before_the_cap_binds():
    commands = torch.zeros(1, 1, 1, STEPS, dtype=torch.float64, requires_grad=True)
    capped = CAP(commands, torch.tensor([8.0], dtype=torch.float64), _leader(40.0))
    _straight_rollout(capped, 8.0, "reference").positions[..., 0].sum().backward()
    assert torch.isfinite(commands.grad).all()
    assert commands.grad[..., 0].abs() > 0


def test_a_braking_leader_is_followed_to_its_stop():
    time = torch.tensor([1.0, 2.0, 5.0])
    travel = leader_travel(torch.tensor(10.0), torch.tensor(-5.0), time)
    torch.testing.assert_close(travel, torch.tensor([7.5, 10.0, 10.0]))
    cruising = leader_travel(torch.tensor(10.0), torch.tensor(1.0), time)
    torch.testing.assert_close(cruising, 10.0 * time)


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="data.samples.interaction=true"):
        leader_cap(True, False, STANDOFF, BRAKING, DT, (-8.0, 8.0))
    with pytest.raises(ValueError, match="model.leader_cap.braking"):
        leader_cap(True, True, STANDOFF, 9.0, DT, (-8.0, 8.0))
    with pytest.raises(ValueError, match="model.leader_cap.standoff"):
        leader_cap(True, True, -1.0, BRAKING, DT, (-8.0, 8.0))
    with pytest.raises(ValueError, match="positive command step dt"):
        LeaderCap(STANDOFF, BRAKING, 0.0, (-8.0, 8.0))
    with pytest.raises(ValueError, match="model.decoder.position_step"):
        leader_cap(True, True, STANDOFF, BRAKING, DT, (-8.0, 8.0), position_step="midpoint")
    assert leader_cap(False, False, STANDOFF, BRAKING, DT, (-8.0, 8.0)) is None


def _tiny_ptnet(config: SampleConfig, cap: LeaderCap | None) -> PTNet:
    torch.manual_seed(0)
    return PTNet(
        GoalGraphEncoder(feature_dims(config, 20, STEPS), hidden_dim=16, num_layers=2),
        TemporalProfileHead(16, STEPS, temporal_modes=2),
        PurePursuitDecoder(output_dt=DT, implementation="reference"),
        leader_cap=cap,
    ).eval()


def test_ptnet_with_the_cap_stops_short_of_the_standing_car_on_that_branch_only():
    """The T-junction with a car standing 15 m ahead on the left branch: every mode on the left
    stops at least the standoff behind it; the right branch's modes are those of the net
    without the cap, bit for bit."""
    config = SampleConfig(interaction=True)
    samples = build_samples([stopped_car_scene("left", 8.0)], config, 20, STEPS, DT)
    batch = Batch.from_tensors(samples.tensors, slice(0, 1)).trim_goals()
    goals = branch_goals(samples)
    leader = batch.leader
    assert leader.present[0, goals["left"]] and not leader.present[0, goals["right"]]
    with torch.no_grad():
        capped = _tiny_ptnet(config, CAP)(batch)
        free = _tiny_ptnet(config, None)(batch)
    travelled = progress(capped.trajectories[0])[:, -1]
    on_left = capped.goal_index[0] == goals["left"]
    on_right = capped.goal_index[0] == goals["right"]
    gap = float(leader.gap[0, goals["left"]])
    assert torch.all(travelled[on_left] <= gap - STANDOFF + 0.05)
    assert torch.all(progress(free.trajectories[0])[on_left, -1] > gap)  # it would drive on
    assert torch.equal(capped.trajectories[0, on_right], free.trajectories[0, on_right])
    torch.testing.assert_close(capped.log_probs, free.log_probs, rtol=0, atol=0)


def test_the_model_config_switches_the_cap_on(make_config):
    def net(*overrides: str) -> PTNet:
        return instantiate(make_config("model=ptnet", *overrides).model.module.net)

    capped = net("data.samples.interaction=true", "model.leader_cap.enabled=true")
    assert isinstance(capped.leader_cap, LeaderCap) and capped.leader_cap.braking == BRAKING
    assert net("data.samples.interaction=true").leader_cap is None
    with pytest.raises(InstantiationException, match="data.samples.interaction=true"):
        net("model.leader_cap.enabled=true")


def test_the_cap_reads_no_future():
    """Moving the standing car's future leaves the capped predictions bit-identical."""
    config = SampleConfig(interaction=True)
    net = _tiny_ptnet(config, CAP)
    predictions = []
    for shift in (0.0, 7.0):
        scene = stopped_car_scene("left", 8.0, future_shift=shift)
        samples = build_samples([scene], config, 20, STEPS, DT)
        with torch.no_grad():
            predictions.append(net(Batch.from_tensors(samples.tensors, slice(0, 1))))
    first, second = predictions
    torch.testing.assert_close(first.trajectories, second.trajectories, rtol=0, atol=0)
