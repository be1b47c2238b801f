"""Goal-classification diagnostics and the jerk metric, by hand-worked cases."""

from __future__ import annotations

import math

import pytest
import torch

from ptnet.metrics.accumulators import JERK_COMFORT_LIMIT, GoalMetrics, JerkMetrics
from ptnet.metrics.trajectory import longitudinal_jerk, nearest_goal

F64 = torch.float64
DT = 0.1


def straight_paths() -> torch.Tensor:
    """``[1, 3, 21, 2]``: goal 0 along +x, goal 1 along +x 4 m to the left, goal 2 along +y."""
    s = torch.arange(21, dtype=F64)
    zeros = torch.zeros_like(s)
    return torch.stack(
        [
            torch.stack([s, zeros], -1),
            torch.stack([s, zeros + 4.0], -1),
            torch.stack([zeros, s], -1),
        ]
    )[None]


def test_nearest_goal_picks_the_closest_valid_path():
    points = torch.tensor([[[10.0, 0.5], [10.0, 3.0], [0.5, 12.0], [10.0, 3.0]]], dtype=F64)
    mask = torch.tensor([[True, True, True]])
    assert nearest_goal(points, straight_paths(), mask).tolist() == [[0, 1, 2, 1]]
    without_left = torch.tensor([[True, False, True]])
    assert nearest_goal(points, straight_paths(), without_left).tolist() == [[0, 0, 2, 0]]
    with pytest.raises(ValueError, match="at least one valid goal"):
        nearest_goal(points, straight_paths(), torch.zeros(1, 3, dtype=torch.bool))


def test_goal_metrics_hand_made():
    # Two actors, 3 modes each, T = 2. Actor 0: the top mode (1) belongs to an unlabelled goal;
    # among the labelled goal's modes (0, 2) the more probable is 2. Actor 1: its only labelled
    # goal owns no valid mode, so the oracle falls back to the top mode.
    gt = torch.tensor([[[1.0, 0.0], [2.0, 0.0]], [[1.0, 0.0], [2.0, 0.0]]], dtype=F64)
    trajectories = torch.zeros(2, 3, 2, 2, dtype=F64)
    trajectories[0, 0] = gt[0] + torch.tensor([0.0, 3.0], dtype=F64)  # error 3 everywhere
    trajectories[0, 1] = gt[0] + torch.tensor([0.0, 1.0], dtype=F64)
    trajectories[0, 2] = gt[0] + torch.tensor([[0.0, 1.0], [0.0, 2.0]], dtype=F64)  # 1, 2
    trajectories[1, 0] = gt[1] + torch.tensor([0.0, 0.5], dtype=F64)
    log_probs = torch.log(torch.tensor([[0.2, 0.5, 0.3], [0.6, 0.4, 1.0]], dtype=F64))
    log_probs[1, 2] = -math.inf
    mode_mask = torch.tensor([[True, True, True], [True, True, False]])
    mode_goal = torch.tensor([[0, 1, 0], [0, 0, 1]])
    goal_match = torch.tensor([[True, False], [False, True]])
    metric = GoalMetrics()
    metric.update(trajectories, log_probs, mode_mask, mode_goal, goal_match, gt)
    values = metric.compute()
    assert values["goal_accuracy"].item() == 0.0
    assert values["oracle_goal_ade"].item() == pytest.approx((1.5 + 0.5) / 2)
    assert values["oracle_goal_fde"].item() == pytest.approx((2.0 + 0.5) / 2)
    metric.update(
        trajectories[:1],
        log_probs[:1],
        mode_mask[:1],
        torch.tensor([[0, 0, 0]]),
        goal_match[:1],
        gt[:1],
    )  # every mode labelled: the top mode (1) is right
    assert metric.compute()["goal_accuracy"].item() == pytest.approx(1 / 3)


def constant_jerk_track(jerk: float, v0: float, a0: float, steps: int) -> torch.Tensor:
    """``[1, 1, steps, 2]`` positions along +x with constant jerk from speed ``v0``."""
    t = DT * torch.arange(steps + 1, dtype=F64)
    x = v0 * t + a0 * t**2 / 2 + jerk * t**3 / 6
    return torch.stack([x[1:], torch.zeros(steps, dtype=F64)], -1)[None, None]


def test_longitudinal_jerk_of_a_constant_jerk_track():
    track = constant_jerk_track(jerk=1.5, v0=10.0, a0=-1.0, steps=30)
    jerk = longitudinal_jerk(track, torch.zeros(1, 2, dtype=F64), DT)
    assert jerk.shape == (1, 1, 28)
    assert torch.allclose(jerk, torch.full_like(jerk, 1.5), atol=1e-8)


def test_jerk_metrics_use_the_most_probable_mode_and_the_comfort_limit():
    calm = constant_jerk_track(jerk=1.0, v0=10.0, a0=0.0, steps=20)
    harsh = constant_jerk_track(jerk=-6.0, v0=20.0, a0=0.0, steps=20)
    trajectories = torch.cat([torch.cat([calm, harsh], 1), torch.cat([harsh, calm], 1)])
    log_probs = torch.log(torch.tensor([[0.9, 0.1], [0.9, 0.1]], dtype=F64))
    metric = JerkMetrics(dt=DT)
    metric.update(trajectories, log_probs, torch.ones(2, 2, dtype=torch.bool), torch.zeros(2, 2))
    values = metric.compute()
    assert values["jerk"].item() == pytest.approx((1.0 + 6.0) / 2, abs=1e-6)
    assert values["jerk_over_limit"].item() == 0.5
    assert 1.0 < JERK_COMFORT_LIMIT < 6.0
    with pytest.raises(ValueError, match="dt > 0"):
        JerkMetrics(dt=0.0)
