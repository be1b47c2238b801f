"""Specification of the trajectory-error and feasibility metrics, by hand-worked cases.

ATE, CTE, the error-versus-horizon keys, the best-matching mode and the feasibility metrics are
this project's own definitions (the paper's), with no official code to compare with: the cases
below are worked by hand. The benchmark suites' top-k keys are also checked against the official
av2 and nuScenes code in ``tests/test_benchmarks.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptnet.metrics.accumulators import FeasibilityMetrics, TrajectoryErrorMetrics
from ptnet.metrics.feasibility import (
    VIOLATION_KEYS,
    FeasibilityLimits,
    feasibility_profile,
    feasibility_violations,
)
from ptnet.metrics.leaderboards import Av2Suite, NuScenesSuite
from ptnet.metrics.trajectory import (
    along_cross_track,
    along_cross_track_errors,
    displacement_errors,
    most_probable_mode,
    rank_modes,
)

F64 = torch.float64
DT = 0.1  # 10 Hz


def scalar(value: float, dtype: torch.dtype = F64) -> torch.Tensor:
    return torch.tensor(value, dtype=dtype)


def origin(dtype: torch.dtype = F64) -> torch.Tensor:
    return torch.zeros(2, dtype=dtype)


def circle(radius: float, speed: float, steps: int = 20, dtype: torch.dtype = F64):
    """Counter-clockwise circle through the origin with heading 0 there, centre (0, radius).

    Returns positions [T, 2] at t = dt .. T dt and the tangent headings [T].
    """
    angle = torch.arange(1, steps + 1, dtype=F64) * speed * DT / radius
    positions = torch.stack([radius * angle.sin(), radius * (1 - angle.cos())], dim=-1)
    return positions.to(dtype), angle.to(dtype)


def straight(v0: float, accel: float, steps: int = 10, dtype: torch.dtype = F64):
    """Along +x from the origin with x(t) = v0 t + accel t^2 / 2; positions [T, 2], headings [T]."""
    t = torch.arange(1, steps + 1, dtype=F64) * DT
    x = v0 * t + 0.5 * accel * t**2
    return torch.stack([x, torch.zeros_like(x)], dim=-1).to(dtype), torch.zeros(steps, dtype=dtype)


def violated(violations: dict[str, torch.Tensor]) -> set[str]:
    return {key for key, value in violations.items() if bool(value)}


# --------------------------------------------------------------------------------------------
# feasibility: curvature


@pytest.mark.parametrize(("radius", "expected"), [(2.0, {"curvature"}), (5.0, set())])
def test_circle_curvature_is_one_over_radius_with_box_headings(radius, expected):
    # 2 m/s, so the centripetal acceleration v^2 / R stays at 2 and 0.8 m/s^2 (well within).
    positions, headings = circle(radius, speed=2.0)
    profile = feasibility_profile(positions, headings, origin(), scalar(0.0), DT)
    assert profile["curvature_valid"].all()
    torch.testing.assert_close(profile["curvature"], torch.full((20,), 1 / radius, dtype=F64))
    violations = feasibility_violations(positions, headings, origin(), scalar(0.0), DT)
    assert violated(violations) == expected


def test_circle_curvature_with_motion_heading():
    # The motion heading of step i is its chord, which turns by the step angle phi = 0.1 rad
    # from chord to chord, so kappa_i = 2 sin(phi / 2) / (2 R sin(phi / 2)) = 1 / R for i >= 2.
    # Step 1 compares the tangent start heading with the first chord (turned by phi / 2):
    # kappa_1 = sin(phi / 4) / (R sin(phi / 2)) = 0.250078 for R = 2 m.
    positions, _ = circle(2.0, speed=2.0)
    profile = feasibility_profile(positions, None, origin(), scalar(0.0), DT)
    assert profile["curvature"][0].item() == pytest.approx(0.250078, abs=1e-6)
    torch.testing.assert_close(profile["curvature"][1:], torch.full((19,), 0.5, dtype=F64))
    assert violated(feasibility_violations(positions, None, origin(), scalar(0.0), DT)) == {
        "curvature"
    }


def test_motion_heading_is_carried_over_short_steps():
    # 1 m along +x, two 1 cm steps along +y (shorter than min_step: skipped, heading stays 0),
    # then 1 m along +y: the last step turns by pi/2, kappa = 2 sin(pi/4) / 1 m = sqrt(2).
    positions = torch.tensor([[1.0, 0.0], [1.0, 0.01], [1.0, 0.02], [1.0, 1.02]], dtype=F64)
    profile = feasibility_profile(positions, None, origin(), scalar(0.0), DT)
    assert profile["curvature_valid"].tolist() == [True, False, False, True]
    torch.testing.assert_close(
        profile["curvature"], torch.tensor([0.0, 0.0, 0.0, math.sqrt(2)], dtype=F64)
    )


def test_curvature_wraps_heading_change_across_pi():
    # Driving along -x in 1 m steps with headings alternating pi - 0.01 and -pi + 0.01: each
    # change is 0.02 rad once wrapped (not 2 pi - 0.02), kappa = 2 sin(0.01) / 1 m = 0.0199997.
    positions = torch.tensor([[-1.0, 0.0], [-2.0, 0.0], [-3.0, 0.0]], dtype=F64)
    headings = torch.tensor([-math.pi + 0.01, math.pi - 0.01, -math.pi + 0.01], dtype=F64)
    profile = feasibility_profile(positions, headings, origin(), scalar(math.pi - 0.01), DT)
    torch.testing.assert_close(profile["curvature"], torch.full((3,), 0.0199997, dtype=F64))


# --------------------------------------------------------------------------------------------
# feasibility: acceleration and lateral speed


@pytest.mark.parametrize(
    ("v0", "accel", "expected"),
    [
        (10.0, 9.0, {"traversal_accel_max"}),
        (10.0, 5.0, set()),
        (20.0, -13.0, {"traversal_accel_min"}),
        (20.0, -11.0, set()),
    ],
)
def test_constant_acceleration_on_a_straight_line(v0, accel, expected):
    positions, headings = straight(v0, accel)
    profile = feasibility_profile(positions, headings, origin(), scalar(0.0), DT)
    torch.testing.assert_close(
        profile["traversal_accel"], torch.full((9,), accel, dtype=F64), atol=1e-4, rtol=0
    )
    torch.testing.assert_close(
        profile["centripetal_accel"], torch.zeros(9, dtype=F64), atol=1e-9, rtol=0
    )
    torch.testing.assert_close(profile["curvature"], torch.zeros(10, dtype=F64))
    assert violated(feasibility_violations(positions, headings, origin(), scalar(0.0), DT)) == (
        expected
    )


@pytest.mark.parametrize(("speed", "expected"), [(16.0, {"centripetal_accel"}), (12.0, set())])
def test_centripetal_acceleration_on_a_circle(speed, expected):
    # R = 20 m: v^2 / R = 12.8 m/s^2 at 16 m/s (violation) and 7.2 m/s^2 at 12 m/s; the chord
    # from p_{i-1} to p_{i+1} is tangent at p_i, so the traversal part is zero.
    positions, headings = circle(20.0, speed)
    profile = feasibility_profile(positions, headings, origin(), scalar(0.0), DT)
    torch.testing.assert_close(
        profile["centripetal_accel"],
        torch.full((19,), speed**2 / 20.0, dtype=F64),
        rtol=0.01,
        atol=0,
    )
    torch.testing.assert_close(
        profile["traversal_accel"], torch.zeros(19, dtype=F64), atol=1e-9, rtol=0
    )
    torch.testing.assert_close(profile["lateral_speed"], torch.zeros(19, dtype=F64))
    assert violated(feasibility_violations(positions, headings, origin(), scalar(0.0), DT)) == (
        expected
    )


def test_sideways_motion_has_lateral_speed():
    # Moving +y at 2 m/s while the box points along +x: lateral speed 2 m/s, a violation;
    # the heading never changes, so no curvature violation.
    positions = torch.stack([torch.zeros(10, dtype=F64), 0.2 * torch.arange(1, 11, dtype=F64)], -1)
    headings = torch.zeros(10, dtype=F64)
    profile = feasibility_profile(positions, headings, origin(), scalar(0.0), DT)
    torch.testing.assert_close(profile["lateral_speed"], torch.full((9,), 2.0, dtype=F64))
    assert violated(feasibility_violations(positions, headings, origin(), scalar(0.0), DT)) == {
        "lateral_speed"
    }


@pytest.mark.parametrize(("box_heading", "expected"), [(0.1, set()), (0.2, {"lateral_speed"})])
def test_lateral_speed_is_across_the_box_heading(box_heading, expected):
    # 10 m/s along +x with the box turned by 0.1 rad: 10 sin(0.1) = 0.998 m/s (just within);
    # by 0.2 rad: 10 sin(0.2) = 1.987 m/s.
    positions, _ = straight(10.0, 0.0)
    headings = torch.full((10,), box_heading, dtype=F64)
    profile = feasibility_profile(positions, headings, origin(), scalar(box_heading), DT)
    expected_speed = 10 * math.sin(box_heading)
    torch.testing.assert_close(
        profile["lateral_speed"], torch.full((9,), expected_speed, dtype=F64)
    )
    violations = feasibility_violations(positions, headings, origin(), scalar(box_heading), DT)
    assert violated(violations) == expected


@pytest.mark.parametrize("headings_given", [True, False])
def test_stationary_trajectory_is_feasible_and_has_finite_gradients(headings_given):
    start = torch.tensor([3.0, -4.0], dtype=F64)
    positions = start.expand(10, 2).clone().requires_grad_(True)
    headings = torch.full((10,), 0.7, dtype=F64) if headings_given else None
    profile = feasibility_profile(positions, headings, start, scalar(0.7), DT)
    assert not profile["curvature_valid"].any()
    for key in ("curvature", "lateral_speed", "centripetal_accel", "traversal_accel"):
        assert torch.isfinite(profile[key]).all()
        assert (profile[key] == 0).all()
    total = sum(profile[key].sum() for key in ("curvature", "lateral_speed", "centripetal_accel"))
    (total + profile["traversal_accel"].sum()).backward()
    assert torch.isfinite(positions.grad).all()
    assert violated(feasibility_violations(positions, headings, start, scalar(0.7), DT)) == set()


def test_custom_limits_and_float32_batch():
    # A batch [2, 3] of float32 trajectories: the R = 5 m circle at 2 m/s (kappa 0.2) passes the
    # default limits and fails a max_curvature of 0.15; the other entries are straight lines.
    circ, circ_h = circle(5.0, 2.0, steps=10, dtype=torch.float32)
    line, line_h = straight(10.0, 0.0, dtype=torch.float32)
    positions = torch.stack([circ, line, line, line, circ, line]).reshape(2, 3, 10, 2)
    headings = torch.stack([circ_h, line_h, line_h, line_h, circ_h, line_h]).reshape(2, 3, 10)
    start, start_h = torch.zeros(2, 3, 2), torch.zeros(2, 3)
    default = feasibility_violations(positions, headings, start, start_h, DT)
    strict = feasibility_violations(
        positions, headings, start, start_h, DT, FeasibilityLimits(max_curvature=0.15)
    )
    assert set(default) == set(VIOLATION_KEYS)
    assert all(value.shape == (2, 3) and not value.any() for value in default.values())
    assert strict["curvature"].tolist() == [[True, False, False], [False, True, False]]
    profile = feasibility_profile(positions, headings, start, start_h, DT)
    assert profile["curvature"].dtype == torch.float32
    torch.testing.assert_close(
        profile["curvature"][0, 0], torch.full((10,), 0.2), atol=1e-4, rtol=0
    )


def _rotate(points: torch.Tensor, angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.stack(
        [c * points[..., 0] - s * points[..., 1], s * points[..., 0] + c * points[..., 1]], -1
    )


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    angle=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-100, 100), st.floats(-100, 100)),
)
def test_feasibility_profile_is_invariant_to_rigid_motion(seed, angle, shift):
    generator = torch.Generator().manual_seed(seed)
    steps = torch.randn(3, 8, 2, generator=generator, dtype=F64)
    positions = steps.cumsum(-2)
    headings = torch.randn(3, 8, generator=generator, dtype=F64)
    start, start_h = torch.zeros(3, 2, dtype=F64), torch.zeros(3, dtype=F64)
    offset = torch.tensor(shift, dtype=F64)
    moved = feasibility_profile(
        _rotate(positions, angle) + offset, headings + angle, start + offset, start_h + angle, DT
    )
    for key, value in feasibility_profile(positions, headings, start, start_h, DT).items():
        torch.testing.assert_close(moved[key], value, atol=1e-7, rtol=1e-7)


def test_feasibility_bad_shapes_raise():
    positions, headings = straight(10.0, 0.0)
    with pytest.raises(ValueError, match=r"positions must have shape \[\.\.\., T, 2\]"):
        feasibility_profile(positions[:, 0], None, origin(), scalar(0.0), DT)
    with pytest.raises(ValueError, match="headings must have shape"):
        feasibility_profile(positions, headings[:-1], origin(), scalar(0.0), DT)
    with pytest.raises(ValueError, match=r"start_position .* \(expand it first\)"):
        feasibility_profile(positions[None], None, origin(), scalar(0.0)[None], DT)
    with pytest.raises(ValueError, match="start_heading must have shape"):
        feasibility_profile(positions, None, origin(), scalar(0.0)[None], DT)
    with pytest.raises(ValueError, match="dt must be positive"):
        feasibility_profile(positions, None, origin(), scalar(0.0), 0.0)


# --------------------------------------------------------------------------------------------
# trajectory errors


def straight_gt(steps: int = 5, step_length: float = 1.0) -> torch.Tensor:
    """[1, T, 2]: along +x from the origin."""
    x = step_length * torch.arange(1, steps + 1, dtype=F64)
    return torch.stack([x, torch.zeros_like(x)], dim=-1)[None]


def test_displacement_errors():
    gt = straight_gt(2)  # (1, 0), (2, 0)
    pred = torch.tensor([[[[1.0, 0.0], [2.0, 0.0]], [[4.0, 4.0], [2.0, -1.5]]]], dtype=F64)
    torch.testing.assert_close(
        displacement_errors(pred, gt), torch.tensor([[[0.0, 0.0], [5.0, 1.5]]], dtype=F64)
    )


def test_lateral_offset_is_pure_cross_track():
    gt = straight_gt()
    pred = torch.stack([gt[0] + torch.tensor([0.0, 1.5]), gt[0] - torch.tensor([0.0, 1.5])])[None]
    start, heading = torch.zeros(1, 2, dtype=F64), torch.zeros(1, dtype=F64)
    ate, cte = along_cross_track_errors(pred, gt, start, heading)
    torch.testing.assert_close(ate, torch.zeros(1, 2, 5, dtype=F64))
    torch.testing.assert_close(cte, torch.full((1, 2, 5), 1.5, dtype=F64))
    _, cross = along_cross_track(pred, gt, start, heading)
    torch.testing.assert_close(cross[0, :, 0], torch.tensor([1.5, -1.5], dtype=F64))  # left +


def test_prediction_ahead_is_pure_along_track_even_beyond_the_gt_end():
    # GT ends at x = 5; the prediction is 3 m ahead (x = 4 .. 8), so x = 6, 7, 8 overshoot and
    # are projected onto the forward ray of the last segment.
    gt = straight_gt()
    pred = (gt[0] + torch.tensor([3.0, 0.0]))[None, None]
    start, heading = torch.zeros(1, 2, dtype=F64), torch.zeros(1, dtype=F64)
    ate, cte = along_cross_track_errors(pred, gt, start, heading)
    torch.testing.assert_close(ate, torch.full((1, 1, 5), 3.0, dtype=F64))
    torch.testing.assert_close(cte, torch.zeros(1, 1, 5, dtype=F64))


def test_points_behind_the_start_get_negative_along_track():
    gt = straight_gt()
    points = torch.tensor([[[-2.0, 0.5], [2.5, -0.25]]], dtype=F64)
    along, cross = along_cross_track(points, gt, torch.zeros(1, 2, dtype=F64), torch.zeros(1))
    torch.testing.assert_close(along, torch.tensor([[-2.0, 2.5]], dtype=F64))
    torch.testing.assert_close(cross, torch.tensor([[0.5, -0.25]], dtype=F64))


def test_projection_onto_a_right_turn():
    # Path (0,0) -> (1,0) -> (2,0) -> (2,-1) -> (2,-2): a right turn at (2, 0).
    gt = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [2.0, -1.0], [2.0, -2.0]]], dtype=F64)
    points = torch.tensor([[[1.5, 0.5], [2.5, -1.5], [1.5, -1.5], [2.0, -3.0]]], dtype=F64)
    along, cross = along_cross_track(points, gt, torch.zeros(1, 2, dtype=F64), torch.zeros(1))
    # (1.5, 0.5): 1.5 along the first leg, 0.5 left of it. (2.5, -1.5): 2 + 1.5 along, 0.5 to
    # the +x side of a leg heading -y, which is its left. (1.5, -1.5): inside the turn, the
    # right. (2, -3): 1 m past the end, on the forward ray.
    torch.testing.assert_close(along, torch.tensor([[1.5, 3.5, 3.5, 5.0]], dtype=F64))
    torch.testing.assert_close(cross, torch.tensor([[0.5, 0.5, -0.5, 0.0]], dtype=F64))


def test_a_vehicle_that_stops_keeps_the_forward_ray():
    # 1 m steps for 3 steps, then stopped at (3, 0): the zero-length segments give no NaN and
    # a point at (5, 1) projects onto the ray of the last moving segment: along 5, cross 1.
    gt = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [3.0, 0.0], [3.0, 0.0]]], dtype=F64)
    points = torch.tensor([[[5.0, 1.0], [3.0, 0.0]]], dtype=F64)
    along, cross = along_cross_track(points, gt, torch.zeros(1, 2, dtype=F64), torch.zeros(1))
    torch.testing.assert_close(along, torch.tensor([[5.0, 3.0]], dtype=F64))
    torch.testing.assert_close(cross, torch.tensor([[1.0, 0.0]], dtype=F64))
    along_gt, cross_gt = along_cross_track(gt, gt, torch.zeros(1, 2, dtype=F64), torch.zeros(1))
    torch.testing.assert_close(along_gt, torch.tensor([[1.0, 2.0, 3.0, 3.0, 3.0]], dtype=F64))
    torch.testing.assert_close(cross_gt, torch.zeros(1, 5, dtype=F64))


def test_jitter_at_a_stop_does_not_turn_the_end_ray_backwards():
    # A real track braking to a stop along +x: 0.5 m steps, then a 2 cm step back (tracker
    # jitter). A ray along that last step would run back over the path and catch a point at
    # x = 0.7, whose along track must stay 0.7 (found on AV2 data: 3.3 m instead).
    x = [0.5, 1.0, 1.5, 2.0, 1.98]
    gt = torch.tensor([[[v, 0.0] for v in x]], dtype=F64)
    points = torch.tensor([[[0.7, 0.0], [2.5, 0.3]]], dtype=F64)
    along, cross = along_cross_track(points, gt, torch.zeros(1, 2, dtype=F64), torch.zeros(1))
    torch.testing.assert_close(along, torch.tensor([[0.7, 2.5]], dtype=F64))
    torch.testing.assert_close(cross, torch.tensor([[0.0, 0.3]], dtype=F64))


def test_stationary_gt_uses_the_actor_heading():
    # The GT jitters 0.3 m in total (< 0.5 m), so the path is the line from the start along
    # the heading, +y. (1, 2) is 2 m along it and 1 m to its right.
    gt = torch.tensor([[[0.1, 0.0], [0.2, 0.0], [0.3, 0.0]]], dtype=F64)
    start, heading = torch.zeros(1, 2, dtype=F64), torch.tensor([math.pi / 2], dtype=F64)
    along, cross = along_cross_track(torch.tensor([[[1.0, 2.0]]], dtype=F64), gt, start, heading)
    torch.testing.assert_close(along, torch.tensor([[2.0]], dtype=F64))
    torch.testing.assert_close(cross, torch.tensor([[-1.0]], dtype=F64))
    pred = torch.tensor([[[[0.0, 1.0], [0.0, 2.0], [0.0, 3.0]]]], dtype=F64)
    ate, cte = along_cross_track_errors(pred, gt, start, heading)
    # the GT points project to along 0 (they lie across the heading, at cross -0.1 .. -0.3)
    torch.testing.assert_close(ate, torch.tensor([[[1.0, 2.0, 3.0]]], dtype=F64))
    torch.testing.assert_close(cte, torch.zeros(1, 1, 3, dtype=F64), atol=1e-12, rtol=0)


def _resample(path: np.ndarray, spacing: float) -> np.ndarray:
    """[P, 2] polyline -> points every `spacing` metres of arc length, plus the end point."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    targets = np.append(np.arange(0.0, arc[-1], spacing), arc[-1])
    return np.stack([np.interp(targets, arc, path[:, 0]), np.interp(targets, arc, path[:, 1])], 1)


def test_curved_path_agrees_with_explicit_resampling_at_10_cm():
    # GT: 30 steps of 1 m (0.025 rad) on the R = 40 m left circle about (0, 40). Predictions:
    # points of that circle 0, 4, 8 and 12 m further on (so modes 1-3 overshoot the GT end),
    # moved by offsets of up to 1.5 m towards the centre (left, inside) or away from it.
    positions, _ = circle(40.0, speed=10.0, steps=30)
    gt = positions[None]
    start, heading = torch.zeros(1, 2, dtype=F64), torch.zeros(1, dtype=F64)
    angle = 0.025 * torch.arange(1, 31, dtype=F64) + 0.1 * torch.arange(4, dtype=F64)[:, None]
    offsets = 3 * torch.rand(4, 30, generator=torch.Generator().manual_seed(0), dtype=F64) - 1.5
    radius = 40 - offsets
    pred = torch.stack([radius * angle.sin(), 40 - radius * angle.cos()], -1)[None]

    dense = torch.from_numpy(_resample(torch.cat([start, positions]).numpy(), 0.1))
    assert dense.shape[0] > 250
    along, cross = along_cross_track(pred, gt, start, heading)
    dense_along, dense_cross = along_cross_track(pred, dense[None, 1:], dense[None, 0], heading)
    along_gt, _ = along_cross_track(gt, gt, start, heading)
    dense_along_gt, _ = along_cross_track(gt, dense[None, 1:], dense[None, 0], heading)
    torch.testing.assert_close(dense_cross, cross, atol=1e-3, rtol=0)
    torch.testing.assert_close(dense_along_gt, along_gt, atol=1e-3, rtol=0)
    outside = offsets < 0
    torch.testing.assert_close(dense_along[0][outside], along[0][outside], atol=1e-3, rtol=0)
    # Inside a turn the projection onto a polyline jumps by 2 d tan(theta / 2) across the inner
    # bisector of each vertex (turn theta = 0.025 rad here), wherever the vertices are.
    jump = 2 * offsets[~outside] * math.tan(0.0125)
    assert ((dense_along - along)[0][~outside].abs() <= jump + 1e-3).all()
    assert (dense_along - along).abs().max() > 0.02  # ... which a 1.5 m offset does reach
    # on the GT arc, the cross track is the offset up to the chords' sagitta (3 mm)
    torch.testing.assert_close(cross[0, 0], offsets[0], atol=4e-3, rtol=0)
    # 4 m further on along the circle is 4 m further along the path, up to the jumps (<= 2 cm)
    ate, cte = along_cross_track_errors(pred, gt, start, heading)
    torch.testing.assert_close(cte, cross.abs())
    torch.testing.assert_close(ate[0, 1, :20], torch.full((20,), 4.0, dtype=F64), atol=0.02, rtol=0)


def test_rank_modes_by_probability_lower_index_first_among_equals_invalid_last():
    log_probs = torch.tensor(
        [
            [-1.0, -3.0, -2.0, 0.0],  # mode 3 is the most probable ...
            [-2.0, -1.0, -1.0, -1.0],  # three equal: index order
            [-torch.inf, -1.0, -torch.inf, -torch.inf],  # probability 0 still ranks before invalid
        ]
    )
    mask = torch.tensor(
        [[True, True, True, False], [True, True, True, True], [True, True, False, True]]
    )  # ... but invalid
    assert rank_modes(log_probs, mask).tolist() == [[0, 2, 1, 3], [1, 2, 3, 0], [1, 0, 3, 2]]
    assert most_probable_mode(log_probs, mask).tolist() == [0, 1, 1]


def test_rank_modes_rejects_nan_and_infinite_log_probs_of_valid_modes():
    mask = torch.tensor([[True, True, False]])
    for bad in (torch.nan, torch.inf):
        with pytest.raises(ValueError, match="must not be NaN or \\+inf"):
            rank_modes(torch.tensor([[0.0, bad, 0.0]]), mask)
    assert rank_modes(torch.tensor([[0.0, -1.0, torch.nan]]), mask).tolist() == [[0, 1, 2]]


def test_trajectory_bad_shapes_raise():
    gt = straight_gt()
    start, heading = torch.zeros(1, 2, dtype=F64), torch.zeros(1, dtype=F64)
    with pytest.raises(ValueError, match=r"pred must have shape \[B, M, T, 2\] = \[1, M, 5, 2\]"):
        displacement_errors(gt, gt)
    with pytest.raises(ValueError, match=r"gt must have shape \[B, T, 2\]"):
        along_cross_track(gt, gt[0], start, heading)
    with pytest.raises(ValueError, match="start_position / start_heading must have shapes"):
        along_cross_track(gt, gt, start[0], heading)
    with pytest.raises(ValueError, match="mode_mask must be a bool tensor"):
        rank_modes(torch.zeros(1, 2), torch.ones(1, 2))


# --------------------------------------------------------------------------------------------
# metric classes

DT_COARSE = 0.5  # 4 steps span 2 s: whole seconds at steps 1 (1 s) and 3 (2 s)


def hand_made_batch(dtype: torch.dtype = F64) -> dict[str, torch.Tensor]:
    """Two actors, three modes, four 0.5 s steps.

    Actor 0: start (0, 0) heading 0, GT 2 m per step along +x to (8, 0).
        mode 0 (p 0.3): 1 m to the left everywhere  -> DE 1, ATE 0, CTE 1.
        mode 1 (p 0.5): 3 m ahead everywhere        -> DE 3, ATE 3, CTE 0.
        mode 2: the GT itself, most probable, but invalid: never chosen.
    Actor 1: start (10, 0) heading pi/2, GT 1 m per step along +y to (10, 4).
        mode 0 (p 0.6): drifts left 0.5 m per step  -> DE = CTE = 0.5, 1, 1.5, 2; ATE 0.
        mode 1 (p 0.4): 0.5 m ahead                 -> DE = ATE = 0.5, CTE 0.
        mode 2 (p e^-5): 10 m ahead                 -> DE = ATE = 10, CTE 0.
    """
    k = torch.arange(1, 5, dtype=F64)
    zeros = torch.zeros(4, dtype=F64)
    gt0 = torch.stack([2 * k, zeros], -1)
    gt1 = torch.stack([10 + zeros, k], -1)
    trajectories = torch.stack(
        [
            torch.stack([gt0 + torch.tensor([0.0, 1.0]), gt0 + torch.tensor([3.0, 0.0]), gt0]),
            torch.stack(
                [
                    torch.stack([10 - 0.5 * k, k], -1),
                    gt1 + torch.tensor([0.0, 0.5]),
                    gt1 + torch.tensor([0.0, 10.0]),
                ]
            ),
        ]
    )
    log_probs = torch.tensor(
        [[math.log(0.3), math.log(0.5), 0.0], [math.log(0.6), math.log(0.4), -5.0]]
    )
    return {
        "trajectories": trajectories.to(dtype),
        "log_probs": log_probs.to(dtype),
        "mode_mask": torch.tensor([[True, True, False], [True, True, True]]),
        "gt": torch.stack([gt0, gt1]).to(dtype),
        "start_position": torch.tensor([[0.0, 0.0], [10.0, 0.0]], dtype=dtype),
        "start_heading": torch.tensor([0.0, math.pi / 2], dtype=dtype),
    }


# Means over the two actors of the hand-worked values in hand_made_batch.
HAND_MADE_EXPECTED = {
    # most probable: actor 0 mode 1, actor 1 mode 0
    "ade": (3 + 1.25) / 2,
    "fde": (3 + 2) / 2,
    "ate": (3 + 0) / 2,
    "cte": (0 + 1.25) / 2,
    # best (min ADE): actor 0 mode 0, actor 1 mode 1
    "min_ade": (1 + 0.5) / 2,
    "min_fde": (1 + 0.5) / 2,
    "best_ate": (0 + 0.5) / 2,
    "best_cte": (1 + 0) / 2,
    "ate_1s": 1.5,
    "cte_1s": (0 + 1) / 2,
    "de_1s": (3 + 1) / 2,
    "ate_2s": 1.5,
    "cte_2s": (0 + 2) / 2,
    "de_2s": (3 + 2) / 2,
    "best_ate_1s": 0.25,
    "best_cte_1s": 0.5,
    "best_de_1s": 0.75,
    "best_ate_2s": 0.25,
    "best_cte_2s": 0.5,
    "best_de_2s": 0.75,
}


# The same by the Argoverse 2 rules, k = 1, 2, 5 (actor 0 has two valid modes, so k = 5 is k = 2).
# Actor 0, top 2 = modes 1, 0: the min-FDE mode is 0, p = 0.3 / 0.8 -> brier 1 + 0.625^2.
# Actor 1, top 2 = modes 0, 1: the min-FDE mode is 1, p = 0.4 / 1.0; top 5 adds mode 2 (p e^-5).
# At k = 1 p normalises to 1; actor 1's FDE of exactly 2 m is no miss (> 2 m misses).
AV2_HAND_MADE_EXPECTED = {
    "min_ade_k1": (3 + 1.25) / 2,
    "min_fde_k1": (3 + 2) / 2,
    "miss_rate_k1": (1 + 0) / 2,
    "brier_min_fde_k1": (3 + 2) / 2,
    "min_ade_k2": (1 + 0.5) / 2,
    "min_fde_k2": (1 + 0.5) / 2,
    "miss_rate_k2": 0.0,
    "brier_min_fde_k2": (1 + 0.625**2 + 0.5 + 0.6**2) / 2,
    "min_ade_k5": (1 + 0.5) / 2,
    "min_fde_k5": (1 + 0.5) / 2,
    "miss_rate_k5": 0.0,
    "brier_min_fde_k5": (1 + 0.625**2 + 0.5 + (1 - 0.4 / (1 + math.exp(-5))) ** 2) / 2,
}

# By the nuScenes rules: a miss is a top k whose every mode's largest error is >= 2 m, so actor
# 1's most probable mode (errors 0.5, 1, 1.5, 2 m) misses at k = 1.
NUSCENES_HAND_MADE_EXPECTED = {
    "min_ade_k1": (3 + 1.25) / 2,
    "min_fde_k1": (3 + 2) / 2,
    "miss_rate_k1": 1.0,
    "min_ade_k2": (1 + 0.5) / 2,
    "min_fde_k2": (1 + 0.5) / 2,
    "miss_rate_k2": 0.0,
    "min_ade_k5": (1 + 0.5) / 2,
    "min_fde_k5": (1 + 0.5) / 2,
    "miss_rate_k5": 0.0,
}


@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize(
    "suite, suite_expected",
    [
        (None, {}),
        (
            Av2Suite(top_k=(1, 2, 5), monitor="min_ade_k5"),
            AV2_HAND_MADE_EXPECTED | {"modes_below_k5": 1.0},  # 2 and 3 valid modes
        ),
        (
            NuScenesSuite(top_k=(1, 2, 5), monitor="min_ade_k5"),
            NUSCENES_HAND_MADE_EXPECTED | {"modes_below_k5": 1.0},
        ),
    ],
    ids=["ours", "av2", "nuscenes"],
)
def test_trajectory_error_metrics_hand_made_batch(dtype, suite, suite_expected):
    metric = TrajectoryErrorMetrics(DT_COARSE, 4, suite)
    metric.update(**hand_made_batch(dtype))
    result = metric.compute()
    expected = HAND_MADE_EXPECTED | suite_expected
    assert set(result) == set(expected)
    for key, value in expected.items():
        assert result[key].item() == pytest.approx(value, abs=1e-5), key


def test_min_ade_and_min_fde_are_minimised_independently():
    # mode 0: DE 0, 0, 0, 3 (ADE 0.75, FDE 3); mode 1: DE 1 everywhere (ADE 1, FDE 1).
    # min_ade picks mode 0 (0.75 m), min_fde picks mode 1 (1 m); best_* follow the min-ADE mode.
    batch = hand_made_batch()
    gt = batch["gt"][:1]
    mode0 = gt[0].clone()
    mode0[3, 1] += 3.0
    trajectories = torch.stack([mode0, gt[0] + torch.tensor([0.0, 1.0])])[None]
    metric = TrajectoryErrorMetrics(DT_COARSE, 4, NuScenesSuite(top_k=(2,), monitor="min_ade_k2"))
    metric.update(
        trajectories,
        torch.tensor([[-1.0, -2.0]]),
        torch.tensor([[True, True]]),
        gt,
        batch["start_position"][:1],
        batch["start_heading"][:1],
    )
    result = metric.compute()
    assert result["min_ade"].item() == pytest.approx(0.75)
    assert result["min_fde"].item() == pytest.approx(1.0)
    assert result["best_de_2s"].item() == pytest.approx(3.0)
    assert result["min_fde_k2"].item() == pytest.approx(1.0)
    assert result["miss_rate_k2"].item() == 0.0


def random_batch(batch: int, seed: int) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    gt = torch.randn(batch, 4, 2, generator=generator, dtype=F64).cumsum(1)
    trajectories = gt[:, None] + torch.randn(batch, 3, 4, 2, generator=generator, dtype=F64)
    mode_mask = torch.rand(batch, 3, generator=generator) > 0.4
    mode_mask[:, 0] = True
    return {
        "trajectories": trajectories,
        "log_probs": torch.randn(batch, 3, generator=generator, dtype=F64),
        "mode_mask": mode_mask,
        "gt": gt,
        "start_position": torch.zeros(batch, 2, dtype=F64),
        "start_heading": torch.zeros(batch, dtype=F64),
    }


def test_trajectory_error_metrics_accumulate_and_merge_like_one_batch():
    first, second = hand_made_batch(), random_batch(3, seed=1)
    joined = {key: torch.cat([first[key], second[key]]) for key in first}
    whole = TrajectoryErrorMetrics(DT_COARSE, 4, Av2Suite())
    whole.update(**joined)
    accumulated = TrajectoryErrorMetrics(DT_COARSE, 4, Av2Suite())
    accumulated.update(**first)
    accumulated.update(**second)
    merged, other = (TrajectoryErrorMetrics(DT_COARSE, 4, Av2Suite()) for _ in range(2))
    merged.update(**first)
    other.update(**second)
    merged.merge_state(other)  # what a DDP sum-reduction does across ranks
    expected = whole.compute()
    for metric in (accumulated, merged):
        result = metric.compute()
        for key, value in expected.items():
            torch.testing.assert_close(result[key], value, msg=key)


def test_trajectory_error_metrics_horizon_keys_at_10_hz():
    metric = TrajectoryErrorMetrics(dt=0.1, future_steps=30, suite=Av2Suite())
    assert metric.horizons == {1: 9, 2: 19, 3: 29}
    assert {"de_3s", "best_cte_1s", "min_fde_k6", "brier_min_fde_k6"} <= set(metric.result_keys)
    assert "de_4s" not in metric.result_keys


def test_trajectory_error_metrics_bad_inputs_raise():
    batch = hand_made_batch()
    metric = TrajectoryErrorMetrics(dt=DT_COARSE, future_steps=5)
    with pytest.raises(ValueError, match="built for future_steps=5"):
        metric.update(**batch)
    metric = TrajectoryErrorMetrics(dt=DT_COARSE, future_steps=4)
    with pytest.raises(ValueError, match="at least one valid mode"):
        metric.update(**{**batch, "mode_mask": torch.tensor([[False] * 3, [True] * 3])})
    with pytest.raises(ValueError, match="mode_mask must be a bool tensor"):
        metric.update(**{**batch, "mode_mask": torch.ones(2, 3)})
    with pytest.raises(ValueError, match="log_probs must have shape"):
        metric.update(**{**batch, "log_probs": torch.zeros(2, 2)})
    with pytest.raises(ValueError, match=r"trajectories must have shape \[B, M, T, 2\]"):
        metric.update(**{**batch, "trajectories": batch["trajectories"][0]})


@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize("with_headings", [True, False])
def test_feasibility_metrics_count_valid_trajectories(dtype, with_headings):
    # Actor 0: a tight circle (curvature) and a 9 m/s^2 speed-up (traversal max).
    # Actor 1: sideways at 2 m/s with the box along +x: with headings a lateral-speed violation;
    # without, the motion heading (+y) has no lateral speed, but its first step turns pi/2 from
    # the start heading (0) over 0.2 m: curvature 7.07 1/m. Its tight circle is invalid.
    circ, circ_h = circle(2.0, speed=2.0, steps=10, dtype=dtype)
    fast, fast_h = straight(10.0, 9.0, dtype=dtype)
    side = torch.stack([torch.zeros(10), 0.2 * torch.arange(1, 11)], dim=-1).to(dtype)
    positions = torch.stack([torch.stack([circ, fast]), torch.stack([side, circ])])
    headings = torch.stack(
        [torch.stack([circ_h, fast_h]), torch.stack([torch.zeros(10, dtype=dtype), circ_h])]
    )
    metric = FeasibilityMetrics(dt=DT)
    metric.update(
        positions,
        headings if with_headings else None,
        torch.tensor([[True, True], [True, False]]),
        torch.zeros(2, 2, dtype=dtype),
        torch.zeros(2, dtype=dtype),
    )
    result = metric.compute()
    expected = {
        "curvature": 1 / 3 if with_headings else 2 / 3,
        "lateral_speed": 1 / 3 if with_headings else 0.0,
        "centripetal_accel": 0.0,
    }
    expected |= {"traversal_accel_min": 0.0, "traversal_accel_max": 1 / 3}
    assert set(result) == {f"viol_{key}" for key in VIOLATION_KEYS}
    for key, value in expected.items():
        assert result[f"viol_{key}"].item() == pytest.approx(value), key


def test_feasibility_metrics_score_ground_truth_as_one_mode_and_accumulate():
    # Two GT batches [B, 1, T, 2]: 3 actors in all, one of them braking at 13 m/s^2.
    slow, slow_h = straight(20.0, -13.0)
    calm, calm_h = straight(10.0, 1.0)
    metric = FeasibilityMetrics(dt=DT)
    for positions, headings in (([slow, calm], [slow_h, calm_h]), ([calm], [calm_h])):
        batch = len(positions)
        metric.update(
            torch.stack(positions)[:, None],
            torch.stack(headings)[:, None],
            torch.ones(batch, 1, dtype=torch.bool),
            torch.zeros(batch, 2, dtype=F64),
            torch.zeros(batch, dtype=F64),
        )
    result = metric.compute()
    assert result["viol_traversal_accel_min"].item() == pytest.approx(1 / 3)
    assert result["viol_curvature"].item() == 0.0


def test_feasibility_metrics_bad_inputs_raise():
    metric = FeasibilityMetrics(dt=DT)
    positions = torch.zeros(2, 3, 10, 2)
    with pytest.raises(ValueError, match=r"mode_mask must be a bool tensor of shape \[B, M\]"):
        metric.update(
            positions, None, torch.ones(2, 2, dtype=torch.bool), torch.zeros(2, 2), torch.zeros(2)
        )
    with pytest.raises(ValueError, match="start_position / start_heading"):
        metric.update(
            positions, None, torch.ones(2, 3, dtype=torch.bool), torch.zeros(2), torch.zeros(2)
        )
    with pytest.raises(ValueError, match="headings must have shape"):
        metric.update(
            positions,
            torch.zeros(2, 3, 9),
            torch.ones(2, 3, dtype=torch.bool),
            torch.zeros(2, 2),
            torch.zeros(2),
        )
