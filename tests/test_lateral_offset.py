"""Lateral offset profiles (ptnet.models.decoders.lateral_offset) and Pure Pursuit on them."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptnet.contracts import goal_frame as goal_frame_module
from ptnet.contracts.goal_frame import goal_frame
from ptnet.models.decoders import pure_pursuit
from ptnet.models.decoders.lateral_offset import (
    DEFAULT_STATIONS,
    LateralOffset,
    OffsetPoints,
    OffsetProfile,
    interpolate_knots,
    lateral_offset,
)
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from tests.test_pure_pursuit import (
    BOTH,
    all_finite,
    circle_path,
    polyline,
    straight_path,
    violations,
)
from tests.test_pure_pursuit_fused import assert_same, conditioning, rollouts

WIDTH = torch.tensor([[3.5]])


def offsets_module(**kwargs) -> OffsetProfile:
    return OffsetProfile(**kwargs)


def test_goal_frame_of_a_straight_path_beside_the_actor():
    path = straight_path() + torch.tensor([0.0, -1.2])
    frame = goal_frame(path)
    assert frame.start_offset.item() == pytest.approx(1.2)
    torch.testing.assert_close(frame.stations, path[:, 0])
    torch.testing.assert_close(frame.normals, torch.tensor([0.0, 1.0]).expand_as(path))


def test_goal_frame_of_a_circle_has_radial_normals():
    radius = 20.0
    path = circle_path(radius, behind=5.0, length=60.0)
    frame = goal_frame(path)
    centre = torch.tensor([0.0, radius])
    inward = (centre - path) / torch.linalg.vector_norm(centre - path, dim=-1, keepdim=True)
    torch.testing.assert_close(frame.normals[1:-1], inward[1:-1], atol=1e-4, rtol=0)
    assert frame.start_offset.abs().item() < 1e-5
    assert frame.stations[5].item() == pytest.approx(0.0, abs=1e-3)


def test_knot_profiles_interpolate_and_stay_flat_outside():
    knots = torch.tensor([0.0, 10.0, 30.0])
    stations = torch.tensor([-5.0, 0.0, 5.0, 10.0, 20.0, 30.0, 50.0])
    values = torch.tensor([[1.0, 3.0, -1.0], [0.0, 0.0, 4.0]])
    profiles = interpolate_knots(values, stations, knots)
    torch.testing.assert_close(profiles[0], torch.tensor([1.0, 1.0, 2.0, 3.0, 1.0, -1.0, -1.0]))
    torch.testing.assert_close(profiles[1], torch.tensor([0.0, 0.0, 0.0, 0.0, 2.0, 4.0, 4.0]))


def test_zero_outputs_hold_the_measured_offset_and_large_ones_stay_bounded():
    module = offsets_module()
    path = (straight_path() + torch.tensor([0.0, -1.0]))[None, None]
    held = module(path, torch.zeros(1, 1, 1, module.knots), WIDTH)
    torch.testing.assert_close(held[0, 0, 0, :, 1], torch.zeros(path.shape[2]))
    bound = 3.5 / 2 + 0.75
    for sign in (1.0, -1.0):
        pushed = module(path, torch.full((1, 1, 1, module.knots), sign * 50), WIDTH)
        lateral = pushed[0, 0, 0, :, 1] + 1.0
        assert lateral.abs().max() <= bound + 1e-5
        assert lateral[-1].item() == pytest.approx(sign * bound, abs=1e-4)


def test_the_bound_follows_the_lane_width():
    module = offsets_module()
    path = straight_path()[None, None].expand(1, 2, -1, -1)
    pushed = module(path, torch.full((1, 2, 1, module.knots), 50.0), torch.tensor([[3.0, 5.0]]))
    torch.testing.assert_close(pushed[0, :, 0, -1, 1], torch.tensor([2.25, 3.25]))


def test_raw_values_invert_the_offsets():
    module = offsets_module()
    start = torch.tensor([0.4, -1.0])
    wanted = torch.tensor([[[1.0, 0.5, -0.3, -2.0, 0.0]], [[0.0, 0.1, 2.2, -1.5, 0.7]]])
    width = torch.tensor([3.5, 4.0])
    raw = module.raw_values(start, wanted, width)
    torch.testing.assert_close(module.offsets(start, raw, width)[..., 1:], wanted)


def test_the_frame_shares_pure_pursuits_segment_threshold():
    assert goal_frame_module.MIN_SEGMENT_LENGTH == pure_pursuit.MIN_SEGMENT_LENGTH


def test_padded_paths_stay_zero():
    module = offsets_module()
    pushed = module(torch.zeros(2, 3, 20, 2), torch.randn(2, 3, 2, 5), WIDTH)
    assert pushed.shape == (2, 3, 2, 20, 2)
    assert torch.equal(pushed, torch.zeros_like(pushed))


def test_the_module_starts_at_the_measured_offset_and_is_trainable():
    torch.manual_seed(0)
    module = LateralOffset(8, 2)
    path = (straight_path() + torch.tensor([0.0, 0.7]))[None, None]
    hidden = torch.randn(1, 1, 8)
    out = module(path, goal_frame(path), WIDTH, hidden, None)
    torch.testing.assert_close(out[0, 0, :, :, 1], torch.zeros(2, path.shape[2]))
    out[..., 1].sum().backward()
    assert module.out.weight.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"stations": (5.0, 10.0)}, "start at 0"),
        ({"stations": (0.0,)}, ">= 2 knots"),
        ({"stations": (0.0, 10.0, 10.0)}, "increase"),
        ({"allowance": -1.0}, "allowance"),
    ],
)
def test_bad_configuration_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        offsets_module(**kwargs)


def test_disabled_gives_no_module():
    assert lateral_offset(False, 8, 1, DEFAULT_STATIONS, 0.75) is None
    module = lateral_offset(True, 8, 1, DEFAULT_STATIONS, 0.75)
    assert module.profile.knots == len(DEFAULT_STATIONS) - 1


@BOTH
def test_pure_pursuit_holds_an_offset_in_the_lane(implementation):
    """An actor 1 m left of its lane's centreline keeps that place on the offset path, where
    the goal path itself pulls it onto the centreline."""
    module = offsets_module()
    path = (straight_path() + torch.tensor([0.0, -1.0]))[None, None]
    decoder = PurePursuitDecoder(output_dt=0.1, implementation=implementation)
    profile = torch.zeros(1, 1, 1, 60)
    speed = torch.tensor([10.0])
    on_path = decoder(path, profile, speed)
    held = decoder(module(path, torch.zeros(1, 1, 1, 5), WIDTH), profile, speed)
    assert on_path.positions[0, 0, 0, -1, 1].item() < -0.8
    assert held.positions[0, 0, 0, :, 1].abs().max().item() < 1e-6


@st.composite
def offset_scenes(draw):
    """A random smooth path (as the decoder's property tests draw them), raw offsets, a lane
    width, a speed and an acceleration profile."""
    knots = torch.tensor(draw(st.lists(st.floats(-0.4, 0.4), min_size=6, max_size=6)))
    curvature = torch.nn.functional.interpolate(
        knots[None, None], size=401, mode="linear", align_corners=True
    )[0, 0]
    lateral = draw(st.one_of(st.just(0.0), st.floats(-3.0, 3.0)))
    path = polyline(curvature, back=5.0, lateral=lateral, heading=draw(st.floats(-0.5, 0.5)))
    raw = torch.tensor(draw(st.lists(st.floats(-6.0, 6.0), min_size=5, max_size=5)))
    width = draw(st.floats(2.5, 6.0))
    speed = draw(st.floats(0.0, 40.0))
    profile = torch.tensor(draw(st.lists(st.floats(-8.0, 8.0), min_size=60, max_size=60)))
    return path, raw, width, torch.tensor(speed), profile


@BOTH
@settings(max_examples=80, deadline=None)
@given(scene=offset_scenes())
def test_property_offset_paths_stay_finite_and_feasible(implementation, scene):
    path, raw, width, speed, profile = scene
    module = offsets_module()
    raw = raw.clone().requires_grad_()
    for max_centripetal in (None, 9.0):
        paths = module(path[None, None], raw[None, None, None], torch.tensor([[width]]))
        decoder = PurePursuitDecoder(
            output_dt=0.1, max_centripetal_accel=max_centripetal, implementation=implementation
        )
        result = decoder(paths, profile[None, None, None], speed[None])
        assert all_finite(*result)
        (grad,) = torch.autograd.grad(sum(t.sum() for t in result), raw)
        assert all_finite(grad)
        found = violations(result, 0.1)
        keys = ["curvature", "traversal_accel_min", "traversal_accel_max"]
        if max_centripetal is not None:
            keys.append("centripetal_accel")
        assert not any(bool(found[key].any()) for key in keys), {
            k: bool(found[k].any()) for k in keys
        }


@settings(max_examples=40, deadline=None)
@given(scene=offset_scenes())
def test_property_fused_equals_reference_on_offset_paths(scene):
    """Outputs and gradients (paths, profile and speed; the raw offsets' follow by the chain
    rule through the same offset path) agree between the implementations in float64."""
    path, raw, width, speed, profile = scene
    module = offsets_module()
    paths = module(path[None].double(), raw[None, None].double(), torch.tensor([width]).double())[0]
    inputs = (paths, profile.double(), speed.double())
    assert_same(rollouts(*inputs, output_dt=0.1), paths, conditioning(*inputs, output_dt=0.1))


def test_gradients_of_the_raw_offsets_agree_between_implementations():
    module = offsets_module().double()
    generator = torch.Generator().manual_seed(3)
    curvature = 0.1 * torch.sin(torch.arange(201.0) / 15)
    path = polyline(curvature, back=5.0, lateral=0.8).double()[None, None]
    raw = torch.randn(1, 1, 2, 5, generator=generator, dtype=torch.float64)
    profile = torch.randn(1, 1, 2, 60, generator=generator, dtype=torch.float64)
    grads = {}
    for implementation in ("fused", "reference"):
        leaf = raw.clone().requires_grad_()
        paths = module(path, leaf, torch.tensor([[3.5]], dtype=torch.float64))
        decoder = PurePursuitDecoder(output_dt=0.1, implementation=implementation)
        result = decoder(paths, profile, torch.tensor([9.0], dtype=torch.float64))
        (grads[implementation],) = torch.autograd.grad(result.positions.sum(), leaf)
    assert grads["reference"].abs().max() > 1e-3
    torch.testing.assert_close(grads["fused"], grads["reference"], rtol=1e-8, atol=1e-10)


def test_decoder_rejects_per_mode_paths_of_another_mode_count():
    decoder = PurePursuitDecoder(output_dt=0.1)
    with pytest.raises(ValueError, match="N disagree"):
        decoder(torch.zeros(1, 1, 3, 20, 2), torch.zeros(1, 1, 2, 5), torch.zeros(1))


def test_offset_geometry_on_a_turn_moves_the_path_along_its_normal():
    module = offsets_module()
    path = circle_path(15.0, behind=5.0, length=80.0)[None, None]
    raw = torch.zeros(1, 1, 1, 5)
    raw[..., 2:] = 50.0  # positive: to the left, toward the centre of this left turn
    pushed = module(path, raw, WIDTH)[0, 0, 0]
    centre = torch.tensor([0.0, 15.0])
    radius = torch.linalg.vector_norm(pushed - centre, dim=-1)
    far = goal_frame(path[0, 0]).stations >= 35.0
    far[-1] = False  # the end point's normal is its one segment's
    torch.testing.assert_close(
        radius[far], torch.full_like(radius[far], 15.0 - 2.5), atol=1e-3, rtol=0
    )
    assert math.isclose(float(radius[5]), 15.0, abs_tol=1e-4)


def test_only_the_paths_projected_at_the_windows_edge_are_searched_whole():
    """Beside a path starting 60 m behind the actor (searched whole), a path that turns back
    and passes closer to the actor near its end keeps its projection near its start."""
    far = straight_path(back=60.0, length=200.0) + torch.tensor([0.0, -0.8])
    out = torch.stack([torch.arange(-5.0, 41.0), torch.full((46,), 1.0)], -1)
    angle = torch.linspace(0.0, math.pi, 5)[1:-1]
    turn = torch.stack([40.0 + 0.4 * torch.sin(angle), 0.6 + 0.4 * torch.cos(angle)], -1)
    back = torch.stack([torch.arange(40.0, -40.0, -1.0), torch.full((80,), 0.2)], -1)
    loop = torch.cat([out, turn, back])
    loop = torch.cat([loop, loop[-1:].expand(len(far) - len(loop), 2)])
    frame = goal_frame(torch.stack([far, loop]))
    assert frame.start_offset[0].item() == pytest.approx(0.8)
    assert frame.start_offset[1].item() == pytest.approx(-1.0)
    assert frame.stations[1, 5].item() == pytest.approx(0.0)


def test_an_actor_far_along_a_long_path_is_projected_beyond_the_first_window():
    """A path starting 60 m behind the actor: its projection lies past the first segments
    searched, and the whole path is searched then."""
    path = (straight_path(back=60.0, length=200.0) + torch.tensor([0.0, -0.8]))[None]
    frame = goal_frame(path)
    assert frame.start_offset.item() == pytest.approx(0.8)
    assert frame.stations[0, 60].item() == pytest.approx(0.0)


def test_offset_points_gradients_equal_autograds_of_the_plain_expression():
    generator = torch.Generator().manual_seed(0)

    def inputs(shapes):
        return [
            torch.randn(*shape, generator=generator, dtype=torch.float64).requires_grad_()
            for shape in shapes
        ]

    # broadcast leading dimensions too: one path and normals for every mode and both goals
    for shapes in (
        ((3, 2, 7, 2), (3, 2, 4, 7), (3, 2, 7, 2)),
        ((3, 1, 7, 2), (3, 2, 4, 7), (7, 2)),
    ):
        paths, offsets, normals = inputs(shapes)
        assert torch.autograd.gradcheck(OffsetPoints.apply, (paths, offsets, normals))
        plain = paths[..., None, :, :] + offsets[..., None] * normals[..., None, :, :]
        torch.testing.assert_close(OffsetPoints.apply(paths, offsets, normals), plain)
