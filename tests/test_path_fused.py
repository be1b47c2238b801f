"""The fused path kernels (:mod:`ptnet.models.decoders.path_fused`) against the torch
references of the lateral offsets and the map-free bend: values and gradients, in float64."""

import pytest
import torch

from ptnet.contracts.goal_frame import goal_frame
from ptnet.models.decoders.lateral_offset import (
    LateralOffset,
    OffsetPoints,
    OffsetProfile,
    interpolate_knots,
)
from ptnet.models.decoders.map_free_path import BASE_CLIP, MIN_LENGTH, CurvatureProfile
from ptnet.models.decoders.path_fused import (
    FusedBentPaths,
    FusedOffsetPaths,
    fused_bent_paths,
    fused_offset_paths,
)
from tests.test_map_free_path import arc_paths

KNOT_STATIONS = torch.tensor([0.0, 10.0, 20.0, 35.0, 55.0, 80.0], dtype=torch.float64)


def winding_paths(count: int, points: int, generator: torch.Generator) -> torch.Tensor:
    """``[count, points, 2]`` float64 paths of 1 m segments with random smooth curvature, one
    with a repeated point (a zero-length segment, as padding has)."""
    curvature = 0.08 * torch.randn(count, 1, generator=generator, dtype=torch.float64)
    wiggle = 0.05 * torch.randn(count, 1, generator=generator, dtype=torch.float64)
    arc = torch.arange(points, dtype=torch.float64)
    heading = torch.cumsum(curvature + wiggle * torch.sin(arc / 6), dim=-1)
    steps = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)
    paths = torch.cumsum(steps, dim=-2) - steps[:, :1]
    paths[0, points // 2] = paths[0, points // 2 - 1]
    return paths


def offset_inputs(generator: torch.Generator, lead=(5, 2), modes=3, points=120):
    """Paths, knots, normals and stations (float64) reaching before the first knot and past
    the last one; stations of one path out of order, as padding can leave them."""
    paths = winding_paths(int(torch.tensor(lead).prod()), points, generator).reshape(
        *lead, points, 2
    )
    frame = goal_frame(paths)
    stations = frame.stations - 15.0
    stations[0, 0, 40:50] = stations[0, 0, 40:50].flip(-1)
    knots = torch.randn(*lead, modes, len(KNOT_STATIONS), generator=generator).double()
    return paths, knots, frame.normals, stations


def reference_offset_paths(paths, knots, normals, stations):
    return OffsetPoints.apply(paths, interpolate_knots(knots, stations, KNOT_STATIONS), normals)


def test_fused_offset_paths_equal_the_torch_expression_values_and_gradients():
    generator = torch.Generator().manual_seed(0)
    paths, knots, normals, stations = offset_inputs(generator)
    paths.requires_grad_()
    knots.requires_grad_()
    fused = fused_offset_paths(paths, knots, normals, stations, KNOT_STATIONS)
    reference = reference_offset_paths(paths, knots, normals, stations)
    torch.testing.assert_close(fused, reference, rtol=0, atol=1e-12)
    weights = torch.randn(reference.shape, generator=generator, dtype=torch.float64)
    fused_grads = torch.autograd.grad((fused * weights).sum(), (paths, knots))
    reference_grads = torch.autograd.grad((reference * weights).sum(), (paths, knots))
    for fused_grad, reference_grad in zip(fused_grads, reference_grads, strict=True):
        assert reference_grad.abs().max() > 1e-2
        torch.testing.assert_close(fused_grad, reference_grad, rtol=0, atol=1e-10)


def test_fused_offset_paths_broadcast_one_path_over_goals_and_keep_float32():
    generator = torch.Generator().manual_seed(1)
    paths, knots, normals, stations = offset_inputs(generator, lead=(4, 1))
    knots = knots.expand(4, 3, -1, -1).float()
    args = (paths.float(), knots, normals.float(), stations.float())
    fused = fused_offset_paths(*args, KNOT_STATIONS.float())
    assert fused.dtype == torch.float32 and fused.shape == (4, 3, 3, paths.shape[-2], 2)
    torch.testing.assert_close(fused, reference_offset_paths(*args), rtol=0, atol=2e-5)


def test_the_offset_module_agrees_between_implementations_in_a_training_step():
    generator = torch.Generator().manual_seed(2)
    paths, _, _, _ = offset_inputs(generator, lead=(6, 2))
    frame = goal_frame(paths)
    hidden = torch.randn(6, 2, 16, generator=generator, dtype=torch.float64)
    width = torch.full((6, 2), 4.0, dtype=torch.float64)
    grads, outputs = {}, {}
    for implementation in ("fused", "reference"):
        torch.manual_seed(0)
        module = LateralOffset(16, 2, reserve_modes=1, implementation=implementation).double()
        torch.nn.init.normal_(module.out.weight, std=0.3)
        torch.nn.init.normal_(module.reserve_out.weight, std=0.3)
        outputs[implementation] = module(paths, frame, width, hidden, hidden)
        outputs[implementation].square().sum().backward()
        grads[implementation] = [p.grad for p in module.parameters()]
    torch.testing.assert_close(outputs["fused"], outputs["reference"], rtol=0, atol=1e-12)
    for fused_grad, reference_grad in zip(grads["fused"], grads["reference"], strict=True):
        torch.testing.assert_close(fused_grad, reference_grad, rtol=1e-10, atol=1e-10)


def test_geometry_that_asks_for_a_gradient_takes_the_reference_and_the_kernel_refuses_it():
    generator = torch.Generator().manual_seed(3)
    paths, knots, normals, stations = offset_inputs(generator)
    normals = normals.clone().requires_grad_()
    with pytest.raises(ValueError, match="normals"):
        FusedOffsetPaths.apply(
            paths.flatten(0, 1), knots.flatten(0, 1), normals.flatten(0, 1),
            stations.flatten(0, 1), KNOT_STATIONS,
        )  # fmt: skip
    profile = OffsetProfile(tuple(KNOT_STATIONS.tolist()), implementation="auto")
    frame = goal_frame(paths)
    frame = frame._replace(normals=normals)
    raw = torch.zeros(*paths.shape[:-2], 1, profile.knots, dtype=torch.float64)
    out = profile(paths, raw, torch.full(paths.shape[:-2], 3.5, dtype=torch.float64), frame)
    (grad,) = torch.autograd.grad(out.sum(), normals)
    assert torch.isfinite(grad).all()
    explicit = OffsetProfile(tuple(KNOT_STATIONS.tolist()), implementation="fused")
    with pytest.raises(ValueError, match="normals are data"):
        explicit(paths, raw, torch.full(paths.shape[:-2], 3.5, dtype=torch.float64), frame)
    with pytest.raises(ValueError, match="base paths"):
        FusedBentPaths.apply(
            paths[:, 0].requires_grad_(), knots[:, 0, :, 1:], stations[:, 0], KNOT_STATIONS,
            0.2, BASE_CLIP, MIN_LENGTH,
        )  # fmt: skip


@pytest.mark.parametrize("bound", [0.2, 0.08])
def test_fused_bent_paths_equal_the_torch_expressions_values_and_gradients(bound):
    """Winding paths with a zero-length segment, and (at 0.08 1/m) arcs curving beyond the
    clip; raw values large enough to saturate the tanh."""
    generator = torch.Generator().manual_seed(4)
    paths = torch.cat([winding_paths(6, 166, generator), arc_paths().double()[:, :166]])
    stations = goal_frame(paths).stations
    fused_profile = CurvatureProfile(max_curvature=bound, implementation="fused")
    reference_profile = CurvatureProfile(max_curvature=bound, implementation="reference")
    raw = 2.0 * torch.randn(len(paths), 4, fused_profile.knots, generator=generator).double()
    raw.requires_grad_()
    fused = fused_profile(paths, raw, stations)
    reference = reference_profile(paths, raw, stations)
    torch.testing.assert_close(fused, reference, rtol=0, atol=1e-10)
    weights = torch.randn(reference.shape, generator=generator, dtype=torch.float64)
    (fused_grad,) = torch.autograd.grad((fused * weights).sum(), raw)
    (reference_grad,) = torch.autograd.grad((reference * weights).sum(), raw)
    assert reference_grad.abs().max() > 1.0
    torch.testing.assert_close(fused_grad, reference_grad, rtol=1e-9, atol=1e-9)


def test_float32_inputs_are_computed_in_float64_and_rounded_once():
    """Both kernels read and write float32 but compute in float64: the offset and the bent
    paths and the gradients of their knots and raw values equal, to the bit, the float64
    kernels' on the same values rounded to float32."""
    generator = torch.Generator().manual_seed(5)
    paths, knots, normals, stations = (t.float() for t in offset_inputs(generator, points=166))
    weights = torch.randn(*knots.shape[:3], paths.shape[-2], 2, generator=generator)
    results = {}
    for dtype in (torch.float32, torch.float64):
        base, values = paths.to(dtype), knots.to(dtype).detach().requires_grad_()
        offset = fused_offset_paths(base, values, normals.to(dtype), stations, KNOT_STATIONS)
        bent = fused_bent_paths(
            base, values[..., 1:], stations, KNOT_STATIONS, 0.2, BASE_CLIP, MIN_LENGTH
        )
        grads = (
            torch.autograd.grad((out * weights.to(dtype)).sum(), values)[0]
            for out in (offset, bent)
        )
        results[dtype] = (offset, bent, *grads)
    for got, want in zip(results[torch.float32], results[torch.float64], strict=True):
        assert got.dtype == torch.float32
        assert torch.equal(got, want.to(torch.float32))


def test_fused_bent_paths_of_no_rows_and_of_two_point_paths():
    profile = CurvatureProfile(implementation="fused")
    empty = profile(torch.zeros(0, 166, 2), torch.zeros(0, 6, profile.knots), torch.zeros(0, 166))
    assert empty.shape == (0, 6, 166, 2)
    line = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])
    bent = profile(line, torch.ones(1, 2, profile.knots), torch.tensor([[0.0, 1.0]]))
    torch.testing.assert_close(bent, line[:, None].expand(1, 2, 2, 2))
