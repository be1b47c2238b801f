"""The fused rollout (numba forward and hand-derived adjoint) against the torch reference."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numba
import numpy as np
import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from torch import Tensor

from ptnet.models.decoders import pure_pursuit_fused
from ptnet.models.decoders.pure_pursuit import (
    MAX_HEADING_STEP,
    MIN_LOOKAHEAD_STEPS,
    MIN_SEGMENT_LENGTH,
    POSITION_STEPS,
    TANGENCY_TOLERANCE,
    fused_kernels,
    pure_pursuit_rollout,
)
from ptnet.tools.bench import FUSED_KERNELS, first_calls_in_fresh_processes
from tests.test_pure_pursuit import lookaheads, polyline

FORWARD_TOLERANCE = 1e-10
GRADIENT_TOLERANCE = 1e-8


def rollouts(paths, accelerations, speed, **kwargs):
    """Outputs and input gradients (of a fixed random weighting of every output) of both
    implementations: ``{"fused": (outputs, grads), "reference": (...)}``."""
    results = {}
    for implementation in ("fused", "reference"):
        inputs = [t.detach().clone().requires_grad_() for t in (paths, accelerations, speed)]
        result = pure_pursuit_rollout(*inputs, implementation=implementation, **kwargs)
        generator = torch.Generator().manual_seed(0)
        weights = [torch.randn(t.shape, generator=generator, dtype=t.dtype) for t in result]
        sum((t * w).sum() for t, w in zip(result, weights, strict=True)).backward()
        results[implementation] = (result, [t.grad for t in inputs])
    return results


def per_distinct_point(grad: Tensor, paths: Tensor) -> Tensor:
    """Path gradients ``[..., P, 2]`` summed over each run of coincident consecutive points.

    A target that falls back to the end of a zero-length segment is the end of the segment
    before it as well; which of the two coincident points gets its gradient is decided by a
    tie of squared distances, i.e. by the last bit of the actor's position, where the two
    implementations' sin/cos may differ. The sum over the run is what both must agree on."""
    new_point = torch.ones(paths.shape[:-1], dtype=torch.long)
    new_point[..., 1:] = (paths[..., 1:, :] != paths[..., :-1, :]).any(-1).long()
    run = new_point.cumsum(-1) - 1
    return torch.zeros_like(grad).scatter_add_(-2, run[..., None].expand_as(grad), grad)


def conditioning(paths, accelerations, speed, **kwargs) -> tuple[float, float]:
    """How far the reference's own outputs and gradients move when the initial speed moves by
    1e-15 relative (a few ulps): ``(max output change, max gradient change / gradient scale)``.

    A Pure Pursuit lane with a short lookahead at high speed, or one past its path's end
    steering to a point behind it, amplifies rounding exponentially over the steps; there the
    two implementations (whose sin, cos and tanh differ in the last bit) can agree only as well
    as the reference agrees with itself."""
    base = rollouts(paths, accelerations, speed, **kwargs)["reference"]
    moved = rollouts(paths, accelerations, speed * (1 + 1e-15), **kwargs)["reference"]
    outputs = max(
        float((a - b).abs().max().detach()) for a, b in zip(base[0], moved[0], strict=True)
    )
    grads = max(
        float((a - b).abs().max() / b.abs().max().clamp(min=1e-300))
        for a, b in zip(base[1], moved[1], strict=True)
    )
    return outputs, grads


def assert_same(results, paths: Tensor, conditioned: tuple[float, float] = (0.0, 0.0)):
    """Forward to ``FORWARD_TOLERANCE`` times each output's largest magnitude (at least 1: an
    unwrapped heading of a lane that circles reaches several radians, positions tens of metres)
    and gradients to ``GRADIENT_TOLERANCE`` relative, each widened by twice the reference's own
    ``conditioned`` change (see :func:`conditioning`)."""
    (fused, fused_grads), (reference, reference_grads) = results["fused"], results["reference"]
    forward_tolerance = FORWARD_TOLERANCE + 2 * conditioned[0]
    gradient_tolerance = GRADIENT_TOLERANCE + 2 * conditioned[1]
    for name, got, want in zip(fused._fields, fused, reference, strict=True):
        assert got.dtype == want.dtype and got.shape == want.shape, name
        scale = max(1.0, float(want.detach().abs().max())) if want.numel() else 1.0
        torch.testing.assert_close(got, want, rtol=0, atol=forward_tolerance * scale, msg=name)
    fused_grads[0] = per_distinct_point(fused_grads[0], paths)
    reference_grads[0] = per_distinct_point(reference_grads[0], paths)
    names = ("paths", "accelerations", "initial_speed")
    for name, got, want in zip(names, fused_grads, reference_grads, strict=True):
        scale = float(torch.where(torch.isfinite(want), want, 0.0).abs().max())
        torch.testing.assert_close(
            got,
            want,
            rtol=gradient_tolerance,
            atol=gradient_tolerance * scale,
            equal_nan=True,
            msg=name,
        )


OVERFLOW_GRADIENT = 1e300
"""Gradients this large are the overflow of an exponentially unstable lane, where the two
implementations' last-bit differences end in a NaN on one side and 1e308 on the other; nothing
is left to compare there. The lookahead floor (tests/test_rollout_stability) removed the cause
it was written for (more than the lookahead travelled per sim step); what remains unstable is,
e.g., a ``search_window`` shorter than a sim step's travel (2 segments, 1 m of path, at 29 m/s),
where the target falls behind the actor and it circles. Path gradients of 1e12-2e13 occur in the
examples drawn here and are compared."""


@st.composite
def goal_scenes(draw):
    """G goal paths with N temporal modes each (``[G, 1, P, 2]`` paths, ``[G, N, T]``
    profiles, ``[G, 1]`` speeds): smooth random curvature, sideways offsets, repeated points
    (degenerate segments), zero-padded tails, paths that end inside the horizon and all-zero
    padded goals."""
    goals = draw(st.integers(1, 4))
    modes = draw(st.integers(1, 3))
    steps = draw(st.integers(1, 30))
    points = 80
    paths = []
    for _ in range(goals):
        kind = draw(st.sampled_from(["smooth", "repeated", "short", "padded"]))
        if kind == "padded":
            paths.append(torch.zeros(points, 2, dtype=torch.float64))
            continue
        knots = torch.tensor(draw(st.lists(st.floats(-0.4, 0.4), min_size=4, max_size=4)))
        curvature = torch.nn.functional.interpolate(
            knots.double()[None, None], size=points, mode="linear", align_corners=True
        )[0, 0]
        path = polyline(
            curvature,
            back=draw(st.floats(0.0, 8.0)),
            lateral=draw(st.one_of(st.just(0.0), st.floats(-12.0, 12.0))),
            heading=draw(st.floats(-0.6, 0.6)),
        )
        if kind == "repeated":
            path = path.repeat_interleave(2, dim=0)[:points]
        elif kind == "short":
            end = draw(st.integers(2, 30))
            tail = path[end - 1 : end] if draw(st.booleans()) else torch.zeros(1, 2).double()
            path = torch.cat([path[:end], tail.expand(points - end, 2)])
        paths.append(path)
    accel = st.one_of(st.sampled_from([-8.0, 8.0, 0.0, -20.0]), st.floats(-9.0, 9.0))
    profiles = draw(st.lists(accel, min_size=goals * modes * steps, max_size=goals * modes * steps))
    speeds = draw(
        st.lists(st.one_of(st.just(0.0), st.floats(0.0, 35.0)), min_size=goals, max_size=goals)
    )
    return (
        torch.stack(paths)[:, None],
        torch.tensor(profiles, dtype=torch.float64).reshape(goals, modes, steps),
        torch.tensor(speeds, dtype=torch.float64)[:, None],
    )


@settings(max_examples=80, deadline=None)
@given(
    scene=goal_scenes(),
    substeps=st.sampled_from([1, 2, 5]),
    lookahead=lookaheads,
    max_centripetal_accel=st.sampled_from([None, 9.0]),
    search_window=st.sampled_from([16, 2]),
    position_step=st.sampled_from(POSITION_STEPS),
)
def test_property_fused_equals_the_reference(
    scene, substeps, lookahead, max_centripetal_accel, search_window, position_step
):
    """Forward to 1e-10 (float64, relative to the largest output) and gradients with respect
    to paths, accelerations and speed to 1e-8 relative, for ptnet (no centripetal limit) and
    ptnet_plus, with either position step; on ill-conditioned lanes to within the reference's
    own rounding sensitivity (:func:`conditioning`). Not compared: scenes whose reference
    gradients reach float64's overflow range (:data:`OVERFLOW_GRADIENT`)."""
    paths, accelerations, speed = scene
    kwargs = {
        "output_dt": 0.1 * substeps,
        **lookahead,
        "max_centripetal_accel": max_centripetal_accel,
        "search_window": search_window,
        "position_step": position_step,
    }
    results = rollouts(paths, accelerations, speed, **kwargs)
    assume(all(float(g.abs().max()) < OVERFLOW_GRADIENT for g in results["reference"][1]))
    try:
        assert_same(results, paths)
    except AssertionError:
        assert_same(results, paths, conditioning(paths, accelerations, speed, **kwargs))


def law(substeps: int, max_centripetal: float, trapezoid: bool):
    return pure_pursuit_fused.Law(
        substeps=substeps,
        window=16,
        sim_dt=0.1,
        curvature_limit=0.295,
        max_centripetal=max_centripetal,
        half_step_gain=0.5 * 7.95 * 0.1 if trapezoid else 0.0,
        end_speed_weight=0.5 if trapezoid else 0.0,
        min_segment_sq=MIN_SEGMENT_LENGTH**2,
        tangency=TANGENCY_TOLERANCE,
        max_heading_step=MAX_HEADING_STEP,
        min_lookahead_steps=MIN_LOOKAHEAD_STEPS,
        speed_eps=1e-6,
    )


@pytest.mark.parametrize("trapezoid", [True, False])
@pytest.mark.parametrize("max_centripetal", [0.0, 9.0])
def test_gradcheck_of_the_function(max_centripetal, trapezoid):
    """Two paths shared by three lanes (lanes 0 and 2 on path 0, with their own lookaheads),
    2 sim steps per output."""
    curvature = torch.tensor([[0.02], [-0.25]], dtype=torch.float64).expand(2, 40)
    paths = polyline(curvature, back=3.3, lateral=0.4).requires_grad_()
    steps = torch.arange(6, dtype=torch.float64)
    commands = torch.stack(
        [0.5 * torch.sin(steps), -0.3 + 0.1 * steps, 2.0 - 0.2 * steps]
    ).requires_grad_()
    speed = torch.tensor([8.0, 11.0, 4.0], dtype=torch.float64, requires_grad=True)
    rows = torch.tensor([0, 1, 0])
    lookaheads = torch.tensor([6.0, 6.0, 4.5], dtype=torch.float64)

    def rollout(p, a, v):
        return pure_pursuit_fused.FusedRollout.apply(
            p, a, v, rows, lookaheads, law(2, max_centripetal, trapezoid)
        )

    assert torch.autograd.gradcheck(rollout, (paths, commands, speed))


@pytest.mark.parametrize("threads", [1, 2])
def test_lanes_in_lockstep_blocks_equal_each_lane_rolled_out_alone(threads):
    """Lanes take the sim steps together in blocks of ``BLOCK_LANES`` (vectorised), a block's
    lanes redone with libm where a value leaves the polynomials' range: 150 lanes on 23
    paths of 2 to 11 lanes (paths across block and thread-run boundaries), sharp turns
    at up to 20 m/s (tanh and half turns beyond the polynomials), standing starts and hard
    stops. Each
    lane's outputs and its command and speed gradients equal, to the bit, those of the lane
    rolled out alone; each path's gradient equals the sum of its lanes' alone (to 1e-12
    relative: the sums run in another order)."""
    lanes_per_path = torch.tensor(
        [2, 11, 3, 7, 5, 9, 4, 6, 8, 10, 2, 7, 5, 3, 9, 6, 11, 4, 8, 5, 7, 10, 8]
    )
    assert int(lanes_per_path.sum()) == 150 > 2 * pure_pursuit_fused.BLOCK_LANES
    curvature = torch.linspace(-0.28, 0.28, len(lanes_per_path), dtype=torch.float64)
    paths = polyline(curvature[:, None].expand(-1, 60), back=3.0, lateral=0.8).contiguous()
    rows = torch.repeat_interleave(torch.arange(len(lanes_per_path)), lanes_per_path)
    rows = rows[torch.randperm(len(rows), generator=torch.Generator().manual_seed(2))]
    lane = torch.arange(len(rows), dtype=torch.float64)
    commands = (3.0 * torch.sin(0.3 * lane[:, None] + 0.2 * torch.arange(30.0))).contiguous()
    commands[::13] = -7.5
    speed = 0.5 * (lane % 40)
    lookaheads = 4.0 + (lane % 5)
    rule = law(2, 0.0, True)
    generator = torch.Generator().manual_seed(3)
    weights = [
        torch.randn(len(rows), 30, *tail, generator=generator, dtype=torch.float64)
        for tail in ((2,), (), (), (), ())
    ]

    def run(select):
        inputs = [
            t.detach().clone().requires_grad_() for t in (paths, commands[select], speed[select])
        ]
        outputs = pure_pursuit_fused.FusedRollout.apply(
            *inputs, rows[select], lookaheads[select], rule
        )
        weighted = zip(outputs, weights, strict=True)
        sum((t * w[select]).sum() for t, w in weighted).backward()
        return outputs, [t.grad for t in inputs]

    previous_threads = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        together, (path_grads, command_grads, speed_grads) = run(slice(None))
    finally:
        numba.set_num_threads(previous_threads)
    alone_path_grads = torch.zeros_like(paths)
    for r in range(len(rows)):
        outputs, grads = run(slice(r, r + 1))
        for got, want in zip(together, outputs, strict=True):
            assert torch.equal(got[r : r + 1], want), r
        assert torch.equal(command_grads[r : r + 1], grads[1]), r
        assert torch.equal(speed_grads[r : r + 1], grads[2]), r
        alone_path_grads += grads[0]
    torch.testing.assert_close(path_grads, alone_path_grads, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("threads", [1, 2])
def test_no_lanes_give_empty_outputs_and_zero_path_gradients(threads):
    """A rollout of no lanes (a batch whose loss scores no goal) at any thread count: empty
    outputs, and zero gradients for the paths."""
    paths = polyline(torch.full((2, 30), 0.05, dtype=torch.float64), back=2.0).requires_grad_()
    commands = torch.zeros(0, 10, dtype=torch.float64, requires_grad=True)
    speed = torch.zeros(0, dtype=torch.float64, requires_grad=True)
    empty = torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.float64)
    previous_threads = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        outputs = pure_pursuit_fused.FusedRollout.apply(
            paths, commands, speed, *empty, law(1, 0.0, True)
        )
        sum(t.sum() for t in outputs).backward()
    finally:
        numba.set_num_threads(previous_threads)
    assert outputs[0].shape == (0, 10, 2) and all(t.shape == (0, 10) for t in outputs[1:])
    assert torch.equal(paths.grad, torch.zeros_like(paths))
    assert commands.grad.shape == (0, 10) and speed.grad.shape == (0,)


def test_float32_inputs_give_float32_outputs_and_gradients_close_to_the_reference():
    curvature = torch.full((3, 60), 0.05)
    paths = polyline(curvature, back=4.0, lateral=0.5)
    accelerations = torch.linspace(-3.0, 3.0, 3 * 40).reshape(3, 40)
    speed = torch.tensor([0.0, 6.0, 14.0])
    results = rollouts(paths, accelerations, speed, output_dt=0.1)
    (fused, fused_grads), (reference, reference_grads) = results["fused"], results["reference"]
    for got, want in zip([*fused, *fused_grads], [*reference, *reference_grads], strict=True):
        assert got.dtype == torch.float32
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("substeps", [1, 3])
def test_float32_inputs_are_computed_in_float64_and_rounded_once(substeps):
    """The kernels read and write float32 themselves but compute in float64: outputs and
    gradients equal, to the bit, the float64 rollout of the same values rounded to float32
    (shared paths, several sim steps per output and an unread output included)."""
    curvature = torch.tensor([[0.03], [-0.12]]).expand(2, 70)
    paths = polyline(curvature, back=3.0, lateral=0.6)[:, None]  # each shared by 3 modes
    accelerations = torch.linspace(-4.0, 3.0, 6 * 25).reshape(2, 3, 25)
    speed = torch.tensor([[3.0, 4.5, 6.0], [12.5, 11.0, 14.0]])  # one per lane: no sums
    generator = torch.Generator().manual_seed(1)
    weights = [torch.randn(2, 3, 25, *tail, generator=generator) for tail in ((2,), (), (), ())]
    results = {}
    for dtype in (torch.float32, torch.float64):
        inputs = [t.to(dtype).detach().requires_grad_() for t in (paths, accelerations, speed)]
        result = pure_pursuit_rollout(
            *inputs, output_dt=0.1 * substeps, sim_dt=0.1, implementation="fused"
        )
        weighted = zip(result[:4], weights, strict=True)  # the curvatures not read
        sum((t * w.to(dtype)).sum() for t, w in weighted).backward()
        results[dtype] = [*result, *(t.grad for t in inputs)]
    for got, want in zip(results[torch.float32], results[torch.float64], strict=True):
        assert got.dtype == torch.float32
        assert torch.equal(got, want.to(torch.float32))


def test_without_grad_the_forward_kernel_alone_gives_the_same_outputs():
    paths = polyline(torch.full((2, 50), -0.04, dtype=torch.float64), back=2.0)
    accelerations = torch.tensor([[1.0] * 20, [-2.0] * 20], dtype=torch.float64)
    speed = torch.tensor([5.0, 9.0], dtype=torch.float64)
    with torch.no_grad():
        plain = pure_pursuit_rollout(paths, accelerations, speed, output_dt=0.1)
    tracked = pure_pursuit_rollout(
        paths, accelerations.requires_grad_(), speed, output_dt=0.1, implementation="fused"
    )
    for got, want in zip(plain, tracked, strict=True):
        assert torch.equal(got, want.detach())
    assert tracked.positions.grad_fn is not None


def test_auto_uses_the_fused_rollout_on_the_cpu_and_the_reference_elsewhere():
    assert fused_kernels("auto", torch.device("cpu")) is pure_pursuit_fused
    assert fused_kernels("auto", torch.device("cuda")) is None
    assert fused_kernels("reference", torch.device("cpu")) is None
    with pytest.raises(ValueError, match="CPU tensors"):
        fused_kernels("fused", torch.device("cuda"))


def test_compiled_kernels_are_loaded_from_the_disk_cache_by_a_new_process(tmp_path):
    """Two fresh processes sharing a numba cache folder: the first compiles, the second
    loads every kernel (the rollout's and the path layers')."""
    runs = first_calls_in_fresh_processes(tmp_path)
    assert [kernels_from_cache for *_, kernels_from_cache in runs] == [0, FUSED_KERNELS]


@pytest.mark.parametrize(
    "set_one_thread",
    ["from ptnet.runtime import set_threads; set_threads(1)", "torch.set_num_threads(1)"],
)
def test_the_fused_rollout_keeps_torchs_thread_count(set_one_thread):
    """Starting numba's OpenMP thread pool resets OpenMP's thread count to NUMBA_NUM_THREADS
    (2 here), and torch shares that runtime: after the first fused rollout of a fresh process,
    torch still runs on the one thread it was set to."""
    script = (
        f"import torch; {set_one_thread}; "
        "from ptnet.models.decoders import pure_pursuit_fused as f; f.warm_up(); "
        "print(torch.get_num_threads())"
    )
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True
    )
    assert run.stdout.strip() == "1"


def test_the_kernels_cos_sin_and_tanh_agree_with_libm_on_both_sides_of_their_branches():
    """The forward kernel's half-angle cosine and sine and its tanh take polynomials or a
    rational function near zero and libm beyond (:data:`~pure_pursuit_fused.SHORT_HALF_ANGLE`,
    :data:`~pure_pursuit_fused.SHORT_TANH`): within 4e-16 of libm everywhere, across the
    branch points too, and odd where the functions are."""
    half_limit, tanh_limit = pure_pursuit_fused.SHORT_HALF_ANGLE, pure_pursuit_fused.SHORT_TANH
    halves = [*np.linspace(-1.6, 1.6, 4001), half_limit, np.nextafter(half_limit, 1.0), 0.0]
    for half in halves:
        cos, sin = pure_pursuit_fused._half_angle_cos_sin(2.0 * half)
        assert abs(cos - math.cos(half)) <= 4e-16 and abs(sin - math.sin(half)) <= 4e-16, half
        assert pure_pursuit_fused._half_angle_cos_sin(-2.0 * half) == (cos, -sin)
    values = [*np.linspace(-3.0, 3.0, 6001), tanh_limit, np.nextafter(tanh_limit, 1.0), 40.0]
    for u in values:
        assert abs(pure_pursuit_fused._tanh(u) - math.tanh(u)) <= 4e-16, u
        assert pure_pursuit_fused._tanh(-u) == -pure_pursuit_fused._tanh(u)
