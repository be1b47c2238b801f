"""Tests of the differentiable Pure Pursuit decoder (ptnet.models.decoders.pure_pursuit)."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptnet.metrics.feasibility import feasibility_violations
from ptnet.models.decoders.pure_pursuit import (
    DEFAULT_CURVATURE_MARGIN,
    POSITION_STEPS,
    PurePursuitDecoder,
    RolloutResult,
    lane_lookaheads,
    pure_pursuit_rollout,
)

K = 0.3 - DEFAULT_CURVATURE_MARGIN
"""The default curvature saturation, 1/m."""

BOTH = pytest.mark.parametrize("implementation", ["fused", "reference"])
"""Guarantee tests run on both rollout implementations."""


def polyline(curvatures: torch.Tensor, back: float, lateral: float = 0.0, heading: float = 0.0):
    """``[..., P, 2]`` path at 1 m spacing with the given curvature ``[..., P]`` (1/m) at its
    points, starting ``back`` metres behind the actor and ``lateral`` metres to its left."""
    turn = torch.cumsum(curvatures, dim=-1) - curvatures[..., :1] + heading
    steps = torch.stack([torch.cos(turn), torch.sin(turn)], dim=-1)
    points = torch.cumsum(steps, dim=-2) - steps[..., :1, :]
    start = torch.tensor([-back * math.cos(heading), lateral - back * math.sin(heading)])
    return points + start.to(points.dtype)


def straight_path(back: float = 5.0, length: float = 160.0) -> torch.Tensor:
    xs = torch.arange(-back, length - back + 1.0)
    return torch.stack([xs, torch.zeros_like(xs)], dim=-1)


def circle_path(radius: float, behind: float, length: float, spacing: float = 1.0) -> torch.Tensor:
    """Counter-clockwise circle through the origin with tangent +x, centre (0, radius)."""
    arc = torch.arange(-behind, length, spacing) / radius
    return torch.stack([radius * torch.sin(arc), radius * (1 - torch.cos(arc))], dim=-1)


def violations(result: RolloutResult, dt: float) -> dict[str, torch.Tensor]:
    lead = result.headings.shape[:-1]
    return feasibility_violations(
        result.positions,
        result.headings,
        result.positions.new_zeros(*lead, 2),
        result.headings.new_zeros(lead),
        dt,
    )


def all_finite(*tensors: torch.Tensor) -> bool:
    return all(bool(torch.isfinite(t).all()) for t in tensors)


def expected_straight(
    v0: float, profile: list[float], dt: float, position_step: str
) -> tuple[list, list]:
    """Positions and speeds (float64 reference) of a straight run at sim step dt: each step
    moves at the mean of its start and end speed (``trapezoid``) or at its start speed
    (``euler``)."""
    x, v, xs, vs = 0.0, v0, [], []
    for a in profile:
        new_v = max(v + a * dt, 0.0)
        x += (0.5 * (v + new_v) if position_step == "trapezoid" else v) * dt
        v = new_v
        xs.append(x)
        vs.append(v)
    return xs, vs


@BOTH
@pytest.mark.parametrize("position_step", POSITION_STEPS)
@pytest.mark.parametrize("back", [5.0, 30.0])
@pytest.mark.parametrize("substeps", [1, 3])
def test_straight_path_follows_the_profile(back, substeps, position_step, implementation):
    profile = [2.0] * 10 + [-6.0] * 15 + [1.0] * 5
    dt = 0.1
    result = pure_pursuit_rollout(
        straight_path(back),
        torch.tensor(profile),
        torch.tensor(5.0),
        implementation=implementation,
        output_dt=dt * substeps,
        sim_dt=dt,
        accel_margin=0.0,
        position_step=position_step,
    )
    xs, vs = expected_straight(
        5.0, [a for a in profile for _ in range(substeps)], dt, position_step
    )
    assert torch.equal(result.positions[:, 1], torch.zeros(len(profile)))
    assert torch.equal(result.headings, torch.zeros(len(profile)))
    assert torch.equal(result.curvatures, torch.zeros(len(profile)))
    expected_x = torch.tensor(xs[substeps - 1 :: substeps])
    expected_v = torch.tensor(vs[substeps - 1 :: substeps])
    torch.testing.assert_close(result.positions[:, 0], expected_x, atol=1e-4, rtol=0)
    torch.testing.assert_close(result.speeds, expected_v, atol=1e-5, rtol=0)
    previous = torch.cat([torch.tensor([5.0]), expected_v[:-1]])
    executed = (expected_v - previous) / (dt * substeps)
    torch.testing.assert_close(result.accelerations, executed, atol=1e-4, rtol=0)
    assert result.speeds.min() == 0  # the -6 m/s^2 phase stops the actor


@BOTH
def test_commands_are_clamped_to_the_bounds(implementation):
    result = pure_pursuit_rollout(
        straight_path(),
        torch.tensor([20.0, -20.0, -20.0]),
        torch.tensor(10.0),
        implementation=implementation,
        output_dt=0.1,
    )
    torch.testing.assert_close(
        result.accelerations, torch.tensor([7.95, -7.95, -7.95]), atol=1e-4, rtol=0
    )


@BOTH
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_circular_path_is_followed(side, implementation):
    radius = 20.0
    path = circle_path(radius, behind=5.0, length=120.0) * torch.tensor([1.0, side])
    result = pure_pursuit_rollout(
        path, torch.zeros(80), torch.tensor(10.0), implementation=implementation, output_dt=0.1
    )
    centre = torch.tensor([0.0, side * radius])
    distance = (result.positions - centre).norm(dim=-1)
    assert (distance[30:] - radius).abs().max() < 0.5
    torch.testing.assert_close(
        result.curvatures[30:], torch.full((50,), side / radius), atol=2e-3, rtol=0
    )
    torch.testing.assert_close(result.speeds, torch.full((80,), 10.0))


@BOTH
def test_an_adaptive_lookahead_is_each_lanes_fixed_one_from_its_initial_speed(implementation):
    """Three lanes at 3, 7 and 15 m/s with ``clip(1 s x v0, 5, 10)``: each rollout is the one
    with its own fixed lookahead (5, 7 and 10 m), also batched with the others."""
    path = circle_path(8.0, behind=5.0, length=80.0).double()
    speeds = torch.tensor([3.0, 7.0, 15.0], dtype=torch.float64)
    profile = torch.full((3, 40), -1.0, dtype=torch.float64)
    adaptive = pure_pursuit_rollout(
        path,
        profile,
        speeds,
        output_dt=0.1,
        lookahead=10.0,
        lookahead_time=1.0,
        min_lookahead=5.0,
        implementation=implementation,
    )
    for lane, fixed in enumerate((5.0, 7.0, 10.0)):
        alone = pure_pursuit_rollout(
            path,
            profile[lane],
            speeds[lane],
            output_dt=0.1,
            lookahead=fixed,
            implementation=implementation,
        )
        for got, want in zip(adaptive, alone, strict=True):
            torch.testing.assert_close(got[lane], want, rtol=0, atol=1e-12)
    tight = adaptive.positions[0] - torch.tensor([0.0, 8.0], dtype=torch.float64)
    wide = adaptive.positions[2] - torch.tensor([0.0, 8.0], dtype=torch.float64)
    assert (tight.norm(dim=-1) - 8.0).abs().max() < (wide.norm(dim=-1)[:10] - 8.0).abs().max()


def test_adaptive_lookaheads_do_not_carry_the_speeds_gradient():
    speed = torch.tensor([2.0, 7.5, 30.0], requires_grad=True)
    lookaheads = lane_lookaheads(speed, 10.0, 1.0, 5.0)
    assert lookaheads.tolist() == [5.0, 7.5, 10.0]
    assert not lookaheads.requires_grad
    assert lane_lookaheads(speed, 10.0, None, None).tolist() == [10.0] * 3


@BOTH
def test_sharper_path_is_followed_at_the_curvature_limit(implementation):
    radius = 2.0
    path = circle_path(radius, behind=1.0, length=4 * math.pi * radius, spacing=0.25)
    result = pure_pursuit_rollout(
        path,
        torch.zeros(35),
        torch.tensor(5.0),
        implementation=implementation,
        output_dt=0.1,
        lookahead=1.0,
    )
    assert result.curvatures.max() <= K
    torch.testing.assert_close(result.curvatures[3:], torch.full((32,), K), atol=1e-4, rtol=0)


@BOTH
def test_target_is_the_first_exit_of_a_path_that_comes_back(implementation):
    """A hairpin: out along y = 0 to x = 15, a U-turn of radius 2, back along y = 4. The circle
    of radius 10 is left at (10, 0) first and at (-9.2, 4) later: the first exit is followed."""
    out = torch.stack([torch.arange(-3.0, 15.0, 0.5), torch.zeros(36)], dim=-1)
    arc = torch.arange(0.0, math.pi, 0.25)
    turn = torch.stack([15 + 2 * torch.sin(arc), 2 - 2 * torch.cos(arc)], dim=-1)
    back = torch.stack([torch.arange(15.0, -40.0, -0.5), torch.full((110,), 4.0)], dim=-1)
    path = torch.cat([out, turn, back])
    result = pure_pursuit_rollout(
        path, torch.zeros(5), torch.tensor(5.0), implementation=implementation, output_dt=0.1
    )
    assert result.curvatures.abs().max() < 1e-6
    assert result.positions[:, 1].abs().max() < 1e-6


@BOTH
def test_standing_actor_with_negative_profile_stays(implementation):
    path = straight_path().requires_grad_()
    accelerations = torch.full((30,), -8.0, requires_grad=True)
    speed = torch.tensor(0.0, requires_grad=True)
    result = pure_pursuit_rollout(
        path, accelerations, speed, implementation=implementation, output_dt=0.1
    )
    assert torch.equal(result.positions, torch.zeros(30, 2))
    assert torch.equal(result.speeds, torch.zeros(30))
    assert torch.equal(result.accelerations, torch.zeros(30))
    sum(t.sum() for t in result).backward()
    assert all_finite(path.grad, accelerations.grad, speed.grad)


def braked_to_a_stop(implementation: str) -> tuple[RolloutResult, torch.Tensor]:
    """An actor at 10 m/s braked at -6 m/s^2 for 3 s on a straight path (it stops at 1.7 s),
    and the final along-path position's gradient with respect to the commands ``[30]``."""
    commands = torch.full((30,), -6.0, dtype=torch.float64, requires_grad=True)
    result = pure_pursuit_rollout(
        straight_path().double(),
        commands,
        torch.tensor(10.0, dtype=torch.float64),
        implementation=implementation,
        output_dt=0.1,
    )
    (grad,) = torch.autograd.grad(result.positions[-1, 0], commands)
    return result, grad


def test_a_stop_passes_the_gradient_straight_through_the_clamp():
    """The final position still responds to the commands of the clamped steps (more
    acceleration, farther), the same in both implementations."""
    result, grad = braked_to_a_stop("fused")
    assert bool((result.speeds[20:] == 0).all())
    assert bool((grad[20:-1] > 0).all()), grad
    reference_result, reference_grad = braked_to_a_stop("reference")
    assert bool((reference_result.speeds[20:] == 0).all())
    torch.testing.assert_close(grad, reference_grad, rtol=1e-8, atol=1e-10)


@BOTH
def test_braking_actor_stops_and_stays_stopped(implementation):
    circle = circle_path(30.0, behind=5.0, length=100.0)
    result = pure_pursuit_rollout(
        circle,
        torch.full((60,), -3.0),
        torch.tensor(10.0),
        implementation=implementation,
        output_dt=0.1,
    )
    stopped = result.speeds == 0
    assert stopped[40:].all() and not stopped[:30].any()
    assert (result.speeds.diff() <= 0).all()
    first = int(stopped.float().argmax())
    assert torch.equal(result.positions[first:], result.positions[first].expand(60 - first, 2))
    assert torch.equal(result.headings[first:], result.headings[first].expand(60 - first))
    assert all_finite(*result)


@BOTH
def test_gradcheck(implementation):
    curvature = torch.tensor([[0.02], [-0.03]], dtype=torch.float64).expand(2, 40)
    paths = polyline(curvature, back=3.3, lateral=0.4).requires_grad_()
    steps = torch.arange(6, dtype=torch.float64)
    accelerations = torch.stack([0.5 * torch.sin(steps), -0.3 + 0.1 * steps]).requires_grad_()
    speed = torch.tensor([8.0, 11.0], dtype=torch.float64, requires_grad=True)

    def rollout(p, a, v):
        result = pure_pursuit_rollout(
            p, a, v, implementation=implementation, output_dt=0.2, lookahead=6.0
        )
        return result.positions, result.headings, result.speeds

    assert torch.autograd.gradcheck(rollout, (paths, accelerations, speed))


@BOTH
def test_padded_and_degenerate_paths_stay_finite(implementation):
    padded = torch.zeros(160, 2)
    repeated = straight_path().repeat_interleave(3, dim=0)[:160]  # zero-length segments
    stub = torch.cat([straight_path()[:12], straight_path()[11:12].expand(148, 2)])  # ends early
    paths = torch.stack([padded, repeated, stub, padded]).requires_grad_()
    accelerations = torch.tensor([0.0, 8.0, 8.0, -8.0])[:, None].repeat(1, 40).requires_grad_()
    speed = torch.tensor([0.0, 20.0, 15.0, 10.0], requires_grad=True)
    result = pure_pursuit_rollout(
        paths, accelerations, speed, output_dt=0.1, implementation=implementation
    )
    assert all_finite(*result)
    sum(t.sum() for t in result).backward()
    assert all_finite(paths.grad, accelerations.grad, speed.grad)
    assert torch.equal(result.positions[0], torch.zeros(40, 2))
    found = violations(result, 0.1)
    for key in ("curvature", "traversal_accel_min", "traversal_accel_max"):
        assert not found[key].any(), key


def test_decoder_broadcasts_over_goals_and_modes():
    batch, goals, modes, steps = 2, 3, 2, 12
    generator = torch.Generator().manual_seed(0)
    curvature = 0.1 * torch.randn(batch, goals, 1, generator=generator).expand(-1, -1, 50)
    paths = polyline(curvature, back=4.0).requires_grad_()
    accelerations = 4 * torch.randn(batch, goals, modes, steps, generator=generator)
    speed = torch.tensor([3.0, 12.0])
    decoder = PurePursuitDecoder(output_dt=0.2)
    result = decoder(paths, accelerations, speed)
    assert result.positions.shape == (batch, goals, modes, steps, 2)
    assert all(t.shape == (batch, goals, modes, steps) for t in result[1:])

    flat_paths = paths[:, :, None].expand(-1, -1, modes, -1, -1).reshape(-1, 50, 2)
    flat = pure_pursuit_rollout(
        flat_paths,
        accelerations.reshape(-1, steps),
        speed[:, None].expand(batch, goals * modes).reshape(-1),
        output_dt=0.2,
    )
    for got, want in zip(result, flat, strict=True):
        torch.testing.assert_close(got.reshape(want.shape), want)
    result.positions.sum().backward()
    assert paths.grad.shape == paths.shape and all_finite(paths.grad)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"output_dt": 0.25}, "integer multiple"),
        ({"output_dt": 0.05}, "integer multiple"),
        ({"output_dt": 0.1, "lookahead": 0.0}, "lookahead"),
        ({"output_dt": 0.1, "lookahead_time": 1.0}, "go together"),
        ({"output_dt": 0.1, "lookahead_time": 0.0, "min_lookahead": 5.0}, "lookahead_time"),
        ({"output_dt": 0.1, "lookahead_time": 1.0, "min_lookahead": 12.0}, "min_lookahead"),
        ({"output_dt": 0.1, "curvature_margin": 0.3}, "curvature_margin"),
        ({"output_dt": 0.1, "accel_bounds": (1.0, 8.0)}, "accel_bounds"),
        ({"output_dt": 0.1, "search_window": 1}, "search_window"),
        ({"output_dt": 0.1, "implementation": "cuda"}, "implementation"),
        ({"output_dt": 0.1, "position_step": "rk4"}, "position_step"),
    ],
)
def test_bad_configuration_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        pure_pursuit_rollout(straight_path(), torch.zeros(5), torch.tensor(1.0), **kwargs)
    with pytest.raises(ValueError, match=message):
        PurePursuitDecoder(**kwargs)


def test_bad_inputs_raise():
    path, profile, speed = straight_path(), torch.zeros(5), torch.tensor(1.0)
    with pytest.raises(ValueError, match="paths"):
        pure_pursuit_rollout(path[:, :1], profile, speed, output_dt=0.1)
    with pytest.raises(ValueError, match="paths"):
        pure_pursuit_rollout(path[:1], profile, speed, output_dt=0.1)
    with pytest.raises(ValueError, match="broadcast"):
        pure_pursuit_rollout(path.expand(3, -1, -1), torch.zeros(2, 5), speed, output_dt=0.1)
    with pytest.raises(ValueError, match="initial_speed"):
        pure_pursuit_rollout(path, profile, torch.tensor(-1.0), output_dt=0.1)
    with pytest.raises(ValueError, match="floating"):
        pure_pursuit_rollout(path, torch.zeros(5, dtype=torch.long), speed, output_dt=0.1)
    with pytest.raises(ValueError, match=r"\[B, G, N, T\]"):
        PurePursuitDecoder(output_dt=0.1)(path[None, None], profile, speed[None])


accel_values = st.one_of(st.sampled_from([-8.0, 8.0, 0.0]), st.floats(-8.0, 8.0))
lookaheads = st.sampled_from(
    [
        {"lookahead": 10.0},
        {"lookahead": 4.0},
        {"lookahead": 1.5},
        {"lookahead": 10.0, "lookahead_time": 1.0, "min_lookahead": 5.0},
        {"lookahead": 10.0, "lookahead_time": 0.3, "min_lookahead": 1.5},
    ]
)
"""Fixed lookaheads and speed-adaptive ones (the default's and a short one)."""


@st.composite
def scenes(draw):
    """A smooth-ish random path (curvature knots interpolated over 401 points at 1 m spacing,
    starting behind the actor, sometimes offset sideways), a speed and an acceleration profile.

    The path is longer than the farthest the actor gets in 6 s (40 m/s and 8 m/s^2: 384 m),
    so every rollout stays on the drawn path (past a path's end the target runs along its last
    segment's extension, which tests/test_rollout_stability.py covers)."""
    knots = torch.tensor(draw(st.lists(st.floats(-0.4, 0.4), min_size=6, max_size=6)))
    curvature = torch.nn.functional.interpolate(
        knots[None, None], size=401, mode="linear", align_corners=True
    )[0, 0]
    lateral = draw(st.one_of(st.just(0.0), st.floats(-5.0, 5.0)))
    heading = draw(st.floats(-0.5, 0.5))
    path = polyline(curvature, back=draw(st.floats(0.0, 8.0)), lateral=lateral, heading=heading)
    speed = draw(st.one_of(st.sampled_from([0.0, 40.0]), st.floats(0.0, 40.0)))
    constant = draw(st.booleans())
    if constant:
        profile = [draw(accel_values)] * 60
    else:
        profile = draw(st.lists(accel_values, min_size=60, max_size=60))
    return path, torch.tensor(profile), torch.tensor(speed), draw(lookaheads)


@BOTH
@settings(max_examples=120, deadline=None)
@given(scene=scenes(), position_step=st.sampled_from(POSITION_STEPS))
def test_property_finite_and_feasible(implementation, scene, position_step):
    path, profile, speed, lookahead = scene
    for max_centripetal in (None, 9.0):
        inputs = [t.clone().requires_grad_() for t in (path, profile, speed)]
        result = pure_pursuit_rollout(
            *inputs,
            output_dt=0.1,
            **lookahead,
            max_centripetal_accel=max_centripetal,
            implementation=implementation,
            position_step=position_step,
        )
        assert all_finite(*result)
        sum(t.sum() for t in result).backward()
        assert all_finite(*(t.grad for t in inputs))
        found = violations(result, 0.1)
        keys = ["curvature", "traversal_accel_min", "traversal_accel_max"]
        if max_centripetal is not None:
            keys.append("centripetal_accel")
        assert not any(bool(found[key]) for key in keys), {k: bool(found[k]) for k in keys}


@BOTH
@pytest.mark.parametrize("substeps", [2, 5, 9, 20])
def test_coarse_outputs_keep_the_curvature_limit_within_the_stated_condition(
    substeps, implementation
):
    output_dt = 0.1 * substeps
    speed_cap = 2.5 / (K * output_dt)
    steps = max(60 // substeps, 3)
    generator = torch.Generator().manual_seed(substeps)
    count = 512
    knots = 0.8 * torch.rand(count, 1, 8, generator=generator) - 0.4
    curvature = torch.nn.functional.interpolate(knots, size=241, mode="linear", align_corners=True)[
        :, 0
    ]
    paths = polyline(curvature, back=3.0)
    braking = torch.rand(count, 1, generator=generator) < 0.5
    accelerations = torch.where(
        braking, -8.0, 16 * torch.rand(count, steps, generator=generator) - 8
    )
    speed = speed_cap * torch.rand(count, generator=generator)
    adaptive = {"lookahead": 10.0, "lookahead_time": 1.0, "min_lookahead": 5.0}
    for lookahead in ({"lookahead": 10.0}, {"lookahead": 1.5}, adaptive):
        result = pure_pursuit_rollout(
            paths,
            accelerations,
            speed,
            output_dt=output_dt,
            **lookahead,
            implementation=implementation,
        )
        within = torch.maximum(result.speeds.amax(-1), speed) <= speed_cap
        assert within.float().mean() > 0.3
        found = violations(result, output_dt)["curvature"]
        assert not found[within].any()


def loop_then_straight(radius: float = 3.0, spacing: float = 0.5) -> torch.Tensor:
    """3 m of straight behind the actor, a 270 degree left loop of the given radius, then 150 m
    straight."""
    behind = torch.stack([torch.arange(-3.0, 0.0, spacing), torch.zeros(6)], dim=-1)
    arc = torch.arange(0.0, 1.5 * math.pi * radius, spacing) / radius
    loop = torch.stack([radius * torch.sin(arc), radius * (1 - torch.cos(arc))], dim=-1)
    direction = torch.stack([torch.cos(arc[-1]), torch.sin(arc[-1])])
    straight = loop[-1] + torch.arange(spacing, 150.0, spacing)[:, None] * direction
    return torch.cat([behind, loop, straight])


@BOTH
def test_coarse_outputs_can_violate_beyond_the_condition(implementation):
    path, speed = loop_then_straight(), torch.tensor(8.0)
    rollout = functools.partial(pure_pursuit_rollout, lookahead=2.0, implementation=implementation)
    fine = rollout(path, torch.zeros(100), speed, output_dt=0.1)
    assert not violations(fine, 0.1)["curvature"]
    for output_dt, expected in [(1.0, False), (2.5, True)]:
        assert (8.0 * output_dt * K > 2.5) == expected
        result = rollout(path, torch.zeros(round(10 / output_dt)), speed, output_dt=output_dt)
        torch.testing.assert_close(result.positions[-1], fine.positions[-1])
        assert bool(violations(result, output_dt)["curvature"]) == expected
