"""The fused attention core (:mod:`ptnet.models.encoders.attention_fused`) against its torch
reference (:meth:`RelativePoseAttention._attend`): values and gradients in float64, on one and
on two threads (the key and value gradients of shared rows summed across the threads' buffers),
and the scene encoder and the propose-and-refine net equal with either implementation."""

from __future__ import annotations

import numba
import pytest
import torch

from ptnet.models.decoders.pure_pursuit import fused_kernels
from ptnet.models.encoders.attention_fused import FusedRelativePoseAttention
from ptnet.models.encoders.scene import RelativePoseAttention, SceneEncoder
from ptnet.models.nets.propose_refine import ProposeRefine
from tests.test_scene_encoder import D, H, S, _batch, _FixedGraph

QUERIES, PAIRS, HEADS, WIDTH, ROWS = 37, 6, 4, 8, 11


def core_inputs(generator: torch.Generator) -> tuple[torch.Tensor, ...]:
    """Queries, keys, values, pose embeddings (float64, differentiable), rows and masks: rows
    shared by many pairs, two queries with no valid pair, one with a single one."""

    def draw(*shape: int) -> torch.Tensor:
        values = torch.randn(*shape, generator=generator, dtype=torch.float64)
        return values.requires_grad_()

    rows = torch.randint(0, ROWS, (QUERIES, PAIRS), generator=generator)
    mask = torch.rand(QUERIES, PAIRS, generator=generator) > 0.3
    mask[:2] = False
    mask[2] = torch.arange(PAIRS) == 3
    dim = HEADS * WIDTH
    query, keys, values = draw(QUERIES, HEADS, WIDTH), draw(ROWS, dim), draw(ROWS, dim)
    return query, keys, values, draw(QUERIES, PAIRS, dim), rows, mask


@pytest.fixture(params=[1, 2], ids=["1 thread", "2 threads"])
def numba_threads(request):
    before = numba.get_num_threads()
    numba.set_num_threads(min(request.param, numba.config.NUMBA_NUM_THREADS))
    yield
    numba.set_num_threads(before)


def test_the_fused_core_equals_the_torch_reference_values_and_gradients(numba_threads):
    query, keys, values, pose, rows, mask = core_inputs(torch.Generator().manual_seed(0))
    differentiable = (query, keys, values, pose)
    reference = RelativePoseAttention._attend(query, keys, values, pose, rows, mask)
    fused = FusedRelativePoseAttention.apply(query, keys, values, pose, rows, mask)
    torch.testing.assert_close(fused, reference, rtol=1e-12, atol=1e-12)
    assert (fused[:2] == 0).all()
    grad = torch.randn(reference.shape, generator=torch.Generator().manual_seed(1)).double()
    expected = torch.autograd.grad(reference, differentiable, grad)
    for name, got, want in zip(
        ("query", "keys", "values", "pose"),
        torch.autograd.grad(fused, differentiable, grad),
        expected,
        strict=True,
    ):
        torch.testing.assert_close(got, want, rtol=1e-11, atol=1e-11, msg=name)


def test_the_fused_core_passes_gradcheck():
    query, keys, values, pose, rows, mask = core_inputs(torch.Generator().manual_seed(2))
    assert torch.autograd.gradcheck(
        lambda q, k, v, p: FusedRelativePoseAttention.apply(q, k, v, p, rows, mask),
        (query, keys, values, pose),
    )


def test_the_fused_core_takes_float32_and_no_queries():
    query, keys, values, pose, rows, mask = core_inputs(torch.Generator().manual_seed(3))
    single = [tensor.detach().float().requires_grad_() for tensor in (query, keys, values, pose)]
    out = FusedRelativePoseAttention.apply(*single, rows, mask)
    assert out.dtype == torch.float32
    reference = RelativePoseAttention._attend(*single, rows, mask)
    torch.testing.assert_close(out, reference, rtol=1e-5, atol=1e-5)
    no_query, keys, values, no_pose = single[0][:0], single[1], single[2], single[3][:0]
    nothing = FusedRelativePoseAttention.apply(no_query, keys, values, no_pose, rows[:0], mask[:0])
    assert nothing.shape == (0, HEADS * WIDTH)
    nothing.sum().backward()


def test_the_fused_core_takes_half_precision_inputs_as_autocast_gives():
    query, keys, values, pose, rows, mask = core_inputs(torch.Generator().manual_seed(4))
    dtypes = (torch.bfloat16, torch.float32, torch.float32, torch.bfloat16)
    half = [
        tensor.detach().to(dtype).requires_grad_()
        for tensor, dtype in zip((query, keys, values, pose), dtypes, strict=True)
    ]
    out = FusedRelativePoseAttention.apply(*half, rows, mask)
    reference = RelativePoseAttention._attend(*half, rows, mask)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, reference.float(), rtol=1e-5, atol=1e-5)
    grads = torch.autograd.grad(out.sum(), half)
    assert [grad.dtype for grad in grads] == [tensor.dtype for tensor in half]
    for got, want in zip(grads, torch.autograd.grad(reference.sum(), half), strict=True):
        torch.testing.assert_close(got.float(), want.float(), rtol=2e-2, atol=2e-2)


def _scene(implementation: str) -> SceneEncoder:
    torch.manual_seed(0)
    return SceneEncoder(_FixedGraph(), D, H - 1, S, heads=4, implementation=implementation)


@pytest.mark.parametrize("empty", [False, True], ids=["scene", "empty scene"])
def test_the_scene_encoder_is_the_same_with_either_implementation(empty):
    """In float64, so that the gradients that are zero in exact arithmetic (the key biases':
    the softmax ignores a shift shared by a query's logits) compare as rounding noise."""
    outputs, gradients = {}, {}
    for implementation in ("reference", "fused"):
        encoder, batch = _scene(implementation).double(), _batch()
        for name in ("neighbours", "lane_pieces", "goal_paths", "goal_stations"):
            setattr(batch, name, getattr(batch, name).double())
        if empty:
            batch.neighbour_valid[:] = False
            batch.lane_piece_valid[:] = False
        actor, edges, goals = encoder(batch)
        (actor.square().sum() + goals.square().sum()).backward()
        outputs[implementation] = (actor, edges, goals)
        gradients[implementation] = {
            name: parameter.grad
            for name, parameter in encoder.named_parameters()
            if parameter.grad is not None
        }
    for fused, reference in zip(outputs["fused"], outputs["reference"], strict=True):
        torch.testing.assert_close(fused, reference, rtol=1e-12, atol=1e-12)
    assert gradients["fused"].keys() == gradients["reference"].keys()
    for name, reference in gradients["reference"].items():
        torch.testing.assert_close(
            gradients["fused"][name], reference, rtol=1e-10, atol=1e-12, msg=name
        )


def test_propose_refine_follows_the_encoders_implementation():
    for implementation in ("reference", "fused"):
        net = ProposeRefine(_scene(implementation), D, future_steps=8, dt=0.1)
        stages = [module for module in net.modules() if isinstance(module, RelativePoseAttention)]
        assert len(stages) == 8
        assert {stage.implementation for stage in stages} == {implementation}


def test_a_bad_implementation_is_refused_naming_the_setting():
    with pytest.raises(ValueError, match="model.encoder.implementation must be one of"):
        _scene("numba")
    with pytest.raises(ValueError, match="model.encoder.implementation=auto or reference"):
        fused_kernels(
            "fused",
            torch.device("cuda"),
            "ptnet.models.encoders.attention_fused",
            setting="model.encoder.implementation",
        )
