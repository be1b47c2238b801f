"""Fast actors past the end of their goal path: the path's last segment extends as a ray.

AV2 highway actors at 30 m/s drive past the 160 m goal paths (and past the map's edge) within
the 6 s horizon; the Pure Pursuit target then lies on the straight extension of the path's last
segment, and the path generation counts the map paths whose lane graph ends within reach.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ptnet.data.goal_paths import LaneIndex, generate_goal_paths
from ptnet.data.path_config import PathConfig
from ptnet.data.scenario import Scenario
from ptnet.models.decoders.pure_pursuit import (
    DEFAULT_ACCEL_MARGIN,
    MIN_SEGMENT_LENGTH,
    RolloutResult,
    pure_pursuit_rollout,
)
from tests.lane_graphs import two_lane_road_lanes
from tests.test_pure_pursuit import BOTH, polyline, violations
from tests.test_pure_pursuit_fused import assert_same, rollouts

SPEED = 30.0
"""m/s, an AV2 highway actor."""

STEPS = 60
"""Output steps of 0.1 s: the 6 s horizon."""

LARGEST = 8.0 - DEFAULT_ACCEL_MARGIN
"""m/s^2, the largest command the decoder executes (``accel_bounds`` shrunk by the margin)."""

FAST = [
    pytest.param(10.0, 7.0, id="L10-a7"),
    pytest.param(10.0, LARGEST, id="L10-largest"),
    pytest.param(4.0, 1.5, id="L4-a1.5"),  # 39 m/s at 6 s
    pytest.param(4.0, 7.0, id="L4-a7"),  # 72 m/s at 6 s: the lookahead floor keeps it stable
    pytest.param(4.0, LARGEST, id="L4-largest"),
]
"""``(lookahead, commanded acceleration)`` of an actor at 30 m/s. Above 40 m/s the actor travels
more than a 4 m lookahead per 0.1 s sim step, where Pure Pursuit without the lookahead floor is
unstable on any path (ptnet.models.decoders.pure_pursuit, Lookahead floor)."""


def nearly_straight_path(points: int = 166, curved: int | None = None) -> torch.Tensor:
    """``[points, 2]`` float64 path at 1 m spacing from 5 m behind the actor (166 points: to
    160 m ahead, PathConfig's), 0.5 m to its left, curving 1e-4 1/m to the left; with
    ``curved``, only its first ``curved`` points curve and the rest is straight."""
    curvature = torch.full((points,), 1e-4, dtype=torch.float64)
    if curved is not None:
        curvature[curved:] = 0.0
    return polyline(curvature, back=5.0, lateral=0.5)


def rollout(
    path: torch.Tensor, accel: float, lookahead: float, implementation: str
) -> tuple[RolloutResult, torch.Tensor]:
    """The actor at :data:`SPEED` holding ``accel`` for :data:`STEPS` steps along ``path``
    ``[P, 2]``; returns the rollout and the commands ``[T]`` (a leaf that requires grad)."""
    commands = torch.full((STEPS,), accel, dtype=torch.float64, requires_grad=True)
    result = pure_pursuit_rollout(
        path,
        commands,
        torch.tensor(SPEED, dtype=torch.float64),
        output_dt=0.1,
        lookahead=lookahead,
        implementation=implementation,
    )
    return result, commands


def past_the_end(positions: torch.Tensor, path: torch.Tensor) -> torch.Tensor:
    """Distances (metres) from the ray that extends the last segment of ``path`` ``[P, 2]``
    (the last one at least MIN_SEGMENT_LENGTH long) of the positions ``[T, 2]`` beyond its
    end point."""
    steps = path.diff(dim=0)
    last = int(torch.nonzero(steps.norm(dim=-1) >= MIN_SEGMENT_LENGTH)[-1])
    end = path[last + 1]
    direction = steps[last] / steps[last].norm()
    relative = positions - end
    beyond = relative @ direction > 0
    lateral = relative[:, 0] * direction[1] - relative[:, 1] * direction[0]
    return lateral[beyond].abs()


@BOTH
@pytest.mark.parametrize(("lookahead", "accel"), FAST)
def test_past_the_path_end_a_fast_actor_stays_on_the_paths_extension(
    lookahead, accel, implementation
):
    path = nearly_straight_path()
    result, _ = rollout(path, accel, lookahead, implementation)
    distances = past_the_end(result.positions.detach(), path)
    assert len(distances) >= 10  # it drives on for at least 1 s past the end, 47 m and more
    assert float(distances.max()) < 1.0


@BOTH
@pytest.mark.parametrize(("lookahead", "accel"), FAST)
def test_past_the_path_end_gradients_stay_bounded(lookahead, accel, implementation):
    """Gradients of the sum of the positions, headings and speeds: with respect to a command
    at most 100 (the tracking is stable); with respect to a path point at most 1e4, the lever
    of the last segment's direction over the 150 m driven on its ray."""
    path = nearly_straight_path().requires_grad_()
    result, commands = rollout(path, accel, lookahead, implementation)
    (result.positions.sum() + result.headings.sum() + result.speeds.sum()).backward()
    assert bool(torch.isfinite(commands.grad).all() and torch.isfinite(path.grad).all())
    assert float(commands.grad.abs().max()) < 100.0
    assert float(path.grad.abs().max()) < 1e4


@BOTH
@pytest.mark.parametrize(("lookahead", "accel"), [(4.0, 7.0), (4.0, LARGEST), (10.0, LARGEST)])
def test_past_the_path_end_the_rollout_stays_feasible(lookahead, accel, implementation):
    result, _ = rollout(nearly_straight_path(), accel, lookahead, implementation)
    found = violations(result, 0.1)
    for key in ("curvature", "traversal_accel_min", "traversal_accel_max"):
        assert not found[key].any(), key


@BOTH
@pytest.mark.parametrize(("lookahead", "accel"), [(10.0, 7.0), (10.0, LARGEST), (4.0, 1.5)])
@pytest.mark.parametrize("cut_behind", [0.0, 60.0])
def test_a_path_cut_short_gives_the_same_trajectory_as_its_straight_extension(
    lookahead, accel, cut_behind, implementation
):
    """A 400 m path, curved for 40 m and then straight, against the same path cut at its first
    point ``cut_behind`` metres before the actor's final position or beyond and padded with
    that point (zero-length segments): the ray is the path's straight extension."""
    long = nearly_straight_path(points=400, curved=40)
    full, _ = rollout(long, accel, lookahead, implementation)
    final = full.positions[-1].detach()
    cut = int(torch.nonzero(long[:, 0] > final[0] - cut_behind)[0])
    assert 40 < cut < 399
    short = torch.cat([long[: cut + 1], long[cut].expand(len(long) - cut - 1, 2)])
    result, _ = rollout(short, accel, lookahead, implementation)
    for name, got, want in zip(result._fields, result, full, strict=True):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-9, msg=name)


def straight_road(length: float) -> LaneIndex:
    """Two same-direction lanes along +x from x = 0 to ``length`` metres, no successors."""
    lanes = two_lane_road_lanes(length)
    return LaneIndex(
        Scenario(id="road", log_id="log0", dt=0.1, current_index=0, lanes=lanes, tracks=[])
    )


@pytest.mark.parametrize(
    ("road_length", "speed", "decoder_max_accel", "expected"),
    [
        (300.0, 30.0, 8.0, 2),  # 250 m of lane ahead, 324 m of reach
        (300.0, 30.0, 2.0, 0),  # reach 216 m
        (300.0, 10.0, 8.0, 0),  # reach 204 m
        (1000.0, 30.0, 8.0, 0),  # the lane goes on past the 160 m path
    ],
)
def test_map_paths_whose_lane_graph_ends_within_reach_are_counted(
    road_length, speed, decoder_max_accel, expected
):
    """An actor at x = 50 m on the right lane: its lane path and its lane change into the left
    lane reach the map's edge within ``v0 T + decoder_max_accel T^2 / 2`` (T = 6 s) or not."""
    config = PathConfig(decoder_max_accel=decoder_max_accel)
    paths, counts = generate_goal_paths(
        straight_road(road_length), np.array([50.0, 0.0]), 0.0, 0.0, speed, 6.0, config
    )
    assert counts.map_paths == 2 and counts.lane_change_paths == 1
    assert counts.map_edge_paths == expected
    assert all(p.points.shape == (config.num_points, 2) for p in paths)


def test_decoder_max_accel_must_not_be_negative():
    with pytest.raises(ValueError, match="decoder_max_accel"):
        PathConfig(decoder_max_accel=-1.0)


def short_paths() -> torch.Tensor:
    """``[3, 40, 2]`` float64 paths that end 12 to 20 m ahead of the actor: two curved ones
    padded with their last point (zero-length segments), one whose last segment turns 10 m to
    the right."""
    curvature = torch.tensor([[0.03], [-0.05], [0.0]], dtype=torch.float64).expand(3, 40)
    paths = polyline(curvature, back=3.0, lateral=0.4).clone()
    paths[0, 18:] = paths[0, 17]
    paths[1, 20:] = paths[1, 19]
    paths[2, 17:] = paths[2, 16] + torch.tensor([0.0, -10.0], dtype=torch.float64)
    return paths


@pytest.mark.parametrize("lookahead", [10.0, 4.0])
def test_on_the_ray_the_fused_adjoint_matches_the_reference(lookahead):
    """Three lanes whose target spends most of the 3 s on the ray: outputs to 1e-10 and
    gradients to 1e-8 relative, as the property test holds them over random paths."""
    paths = short_paths()
    accelerations = torch.tensor([[2.0], [1.0], [4.0]], dtype=torch.float64).expand(3, 30)
    speed = torch.tensor([12.0, 9.0, 15.0], dtype=torch.float64)
    results = rollouts(paths, accelerations, speed, output_dt=0.1, lookahead=lookahead)
    for name in ("fused", "reference"):
        positions = results[name][0].positions.detach()
        assert min(len(past_the_end(p, q)) for p, q in zip(positions, paths, strict=True)) >= 10
    assert_same(results, paths)


@BOTH
def test_gradcheck_on_the_ray(implementation):
    paths = short_paths()[:2].requires_grad_()
    accelerations = torch.tensor([[1.0], [-0.5]], dtype=torch.float64).expand(2, 8).clone()
    speed = torch.tensor([14.0, 10.0], dtype=torch.float64, requires_grad=True)

    def rollout_of(p, a, v):
        result = pure_pursuit_rollout(
            p, a, v, implementation=implementation, output_dt=0.2, lookahead=6.0
        )
        return result.positions, result.headings, result.speeds

    assert torch.autograd.gradcheck(rollout_of, (paths, accelerations.requires_grad_(), speed))
