"""Fused CPU kernels of the path layers beyond the paper: the lateral offset points
(:mod:`ptnet.models.decoders.lateral_offset`) and the map-free bend
(:mod:`ptnet.models.decoders.map_free_path`), each a numba loop for its forward pass and one for
its hand-derived adjoint.

Both layers are a few arithmetic operations per path point, written in torch as 20-50 tensor
operations on tensors of a few ten thousand elements: below torch's parallel grain size and
dominated by each operation's fixed cost, forward and backward (they were about 10 % of a
training step on the bench's batch). Here each is one pass over the points forward and one
backward, in float64 whatever the input dtype (each value read as ``np.float64``, see
:mod:`ptnet.models.decoders.pure_pursuit_fused`), returned in the input's dtype. The torch
expressions in those modules are the reference (any device, autograd); the tests hold the two
equal, values and gradients. Gradients flow to the differentiated inputs only (the offset knots
and the paths; the bend's raw values): the path geometry (normals, stations, base paths) is
data, and a call that asks for its gradient is refused.

The kernels compile on first use and numba caches them on disk, as the rollout's
(:mod:`ptnet.models.decoders.pure_pursuit_fused`, whose import starts numba's threads keeping
torch's thread count); they run on numba's threads, one path per iteration. The bend takes the
rollout's cosine, sine and tanh (polynomials and a rational function near zero, libm beyond),
which numba inlines: its cache follows this file only, so a change to those functions there
needs this file touched (or numba's cache cleared) to take effect here.
"""

from __future__ import annotations

import time
from math import atan2, sqrt

import numpy as np
import torch
from numba import njit, prange
from torch import Tensor

from ptnet.models.decoders.pure_pursuit_fused import _half_angle_cos_sin, _tanh, numpy_view


@njit(cache=True, inline="always", error_model="numpy")
def _knot_interval(station, knot_stations):
    """``(k, t)``: the knot interval ``k`` holding ``station`` and the fraction ``t`` of the
    way through it, so that the profile there is ``v_k + t (v_{k+1} - v_k)``; flat outside the
    knots (``t`` 0 before the first, 1 after the last)."""
    last = knot_stations.shape[0] - 1
    if station <= knot_stations[0]:
        return 0, 0.0
    if station >= knot_stations[last]:
        return last - 1, 1.0
    k = 0
    while station >= knot_stations[k + 1]:
        k += 1
    return k, (station - knot_stations[k]) / (knot_stations[k + 1] - knot_stations[k])


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _offset_forward(paths, normals, stations, knots, knot_stations, intervals, fractions, out):
    """``out[s, n, i] = paths[s, i] + d normals[s, i]``, ``d`` the profile ``knots[s, n]``
    at ``stations[s, i]``; each point's knot interval and fraction into ``intervals``,
    ``fractions [S, P]`` (for the backward pass)."""
    for s in prange(paths.shape[0]):
        for i in range(paths.shape[1]):
            intervals[s, i], fractions[s, i] = _knot_interval(stations[s, i], knot_stations)
        for n in range(knots.shape[1]):
            for i in range(paths.shape[1]):
                k = intervals[s, i]
                low = np.float64(knots[s, n, k])
                offset = low + fractions[s, i] * (knots[s, n, k + 1] - low)
                out[s, n, i, 0] = paths[s, i, 0] + offset * normals[s, i, 0]
                out[s, n, i, 1] = paths[s, i, 1] + offset * normals[s, i, 1]


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _offset_backward(normals, intervals, fractions, grad, grad_knots):
    """Adds to ``grad_knots [S, N, K]`` the knots' gradient from the points' ``grad``, summed
    over each run of points in one knot interval before it is added."""
    for s in prange(normals.shape[0] if normals.shape[1] > 0 else 0):
        for n in range(grad.shape[1]):
            k = intervals[s, 0]
            low_sum = 0.0
            high_sum = 0.0
            for i in range(normals.shape[1]):
                if intervals[s, i] != k:
                    grad_knots[s, n, k] += low_sum
                    grad_knots[s, n, k + 1] += high_sum
                    k = intervals[s, i]
                    low_sum = 0.0
                    high_sum = 0.0
                grad_x = np.float64(grad[s, n, i, 0])
                grad_y = np.float64(grad[s, n, i, 1])
                along = grad_x * normals[s, i, 0] + grad_y * normals[s, i, 1]
                t = fractions[s, i]
                low_sum += (1.0 - t) * along
                high_sum += t * along
            grad_knots[s, n, k] += low_sum
            grad_knots[s, n, k + 1] += high_sum


def _refuse_data_gradients(ctx, names: dict[int, str]) -> None:
    wanted = [name for index, name in names.items() if ctx.needs_input_grad[index]]
    if wanted:
        raise ValueError(f"{', '.join(wanted)} are data here: the fused kernel has no gradient")


class FusedOffsetPaths(torch.autograd.Function):
    """``(paths [S, P, 2], knots [S, N, K], normals [S, P, 2], stations [S, P], knot_stations
    [K])`` to the offset paths ``[S, N, P, 2]`` (metres): each point moved along its normal by
    the offset profile ``knots`` (linear between the knots at ``knot_stations``, flat outside)
    at its station. Differentiable in ``knots`` and ``paths``."""

    @staticmethod
    def forward(ctx, paths, knots, normals, stations, knot_stations):
        _refuse_data_gradients(ctx, {2: "normals", 3: "stations", 4: "knot_stations"})
        points, normals = numpy_view(paths), numpy_view(normals)
        intervals = np.empty(points.shape[:2], dtype=np.int64)
        fractions = np.empty(points.shape[:2])
        out = np.empty((*knots.shape[:2], *points.shape[1:]), dtype=points.dtype)
        knot_values, knot_stations = numpy_view(knots), numpy_view(knot_stations.double())
        _offset_forward(
            points, normals, numpy_view(stations), knot_values, knot_stations, intervals, fractions,
            out,
        )  # fmt: skip
        ctx.arrays, ctx.knots_shape, ctx.knots_dtype = (
            (normals, intervals, fractions),
            knots.shape,
            knots.dtype,
        )
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, grad):
        want_paths, want_knots = ctx.needs_input_grad[:2]
        grad_paths = grad.sum(1) if want_paths else None
        grad_knots = None
        if want_knots:
            accumulated = np.zeros(ctx.knots_shape)
            _offset_backward(*ctx.arrays, numpy_view(grad), accumulated)
            grad_knots = torch.from_numpy(accumulated).to(ctx.knots_dtype)
        return grad_paths, grad_knots, None, None, None


def fused_offset_paths(
    paths: Tensor, knots: Tensor, normals: Tensor, stations: Tensor, knot_stations: Tensor
) -> Tensor:
    """:class:`FusedOffsetPaths` on leading dimensions ``[...]`` (broadcast together): paths
    ``[..., P, 2]``, knots ``[..., N, K]``, normals ``[..., P, 2]``, stations ``[..., P]`` ->
    ``[..., N, P, 2]``."""
    lead = torch.broadcast_shapes(
        paths.shape[:-2], knots.shape[:-2], normals.shape[:-2], stations.shape[:-1]
    )
    points = paths.shape[-2]

    def flat(value: Tensor, tail: tuple[int, ...]) -> Tensor:
        return value.expand(*lead, *tail).reshape(-1, *tail)

    out = FusedOffsetPaths.apply(
        flat(paths, (points, 2)),
        flat(knots, tuple(knots.shape[-2:])),
        flat(normals.to(paths.dtype), (points, 2)),
        flat(stations.to(paths.dtype), (points,)),
        knot_stations,
    )
    return out.reshape(*lead, *out.shape[1:])


SMALL_TURN = 0.2
"""Turns between segments whose tangent (cross over dot product) is at most this take
:func:`_turn`'s series (a map-free path's turns per metre are below 0.02), larger ones libm's."""


@njit(cache=True, inline="always", error_model="numpy")
def _turn(cross, dot):
    """``atan2(cross, dot)``: the angle from one segment to the next. Where ``|cross| <=
    SMALL_TURN dot``, the arctangent's series in ``z = cross / dot`` to the 23rd power
    (truncation error below 2e-18), a fraction of libm's cost; else libm's."""
    if not (dot > 0.0 and abs(cross) <= SMALL_TURN * dot):
        return atan2(cross, dot)
    z = cross / dot
    w = z * z
    tail = 1 / 17 + w * (-1 / 19 + w * (1 / 21 + w * (-1 / 23)))
    return z * (
        1.0 + w * (-1 / 3 + w * (1 / 5 + w * (-1 / 7 + w * (1 / 9 + w * (-1 / 11 + w * (
            1 / 13 + w * (-1 / 15 + w * tail)
        ))))))
    )  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def _bend_geometry(paths, stations, s, knot_stations, bound, clip, min_length, geometry, knots):
    """Path ``s``'s data for its bend, per interior point ``i`` (into ``geometry[s] [5, P -
    2]`` and ``knots[s] [P - 2]``): the mean length of its two segments, the clipped base
    curvature over the bound (``slope``), the gain ``B (1 - slope^2)``, the clip's change
    ``clipped - base``, and its knot interval and the fraction through it."""
    before_x = np.float64(paths[s, 1, 0]) - paths[s, 0, 0]
    before_y = np.float64(paths[s, 1, 1]) - paths[s, 0, 1]
    before_length = sqrt(before_x * before_x + before_y * before_y)
    for i in range(paths.shape[1] - 2):
        after_x = np.float64(paths[s, i + 2, 0]) - paths[s, i + 1, 0]
        after_y = np.float64(paths[s, i + 2, 1]) - paths[s, i + 1, 1]
        after_length = sqrt(after_x * after_x + after_y * after_y)
        length = 0.5 * (before_length + after_length)
        base = 0.0
        if length > min_length:
            cross = before_x * after_y - before_y * after_x
            base = _turn(cross, before_x * after_x + before_y * after_y) / length
        clipped = min(max(base, -clip * bound), clip * bound)
        slope = clipped / bound
        knots[s, i], geometry[s, 4, i] = _knot_interval(stations[s, i + 1], knot_stations)
        geometry[s, 0, i] = length
        geometry[s, 1, i] = slope
        geometry[s, 2, i] = bound * (1.0 - slope * slope)
        geometry[s, 3, i] = clipped - base
        before_x, before_y, before_length = after_x, after_y, after_length


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _bend_forward(
    paths, stations, raw, knot_stations, bound, clip, min_length, geometry, knots, lifts,
    rotations, out,
):  # fmt: skip
    """``out[s, n]``: path ``s`` with each segment turned by mode ``n``'s heading change, the
    summed ``(kappa - kappa_0) ds`` of the interior points before it; for the backward pass,
    :func:`_bend_geometry` and, per mode, ``lifts [S, N, P - 2]`` (the tanh of the profile at
    each interior point) and ``rotations [S, N, P - 1, 2]`` (cosine and sine of each segment's
    turn)."""
    for s in prange(paths.shape[0]):
        if paths.shape[1] >= 3:
            _bend_geometry(
                paths, stations, s, knot_stations, bound, clip, min_length, geometry, knots
            )
        for n in range(raw.shape[1]):
            # each interior point's lift, then the cosine and sine of its turn step into the
            # next segment's rotation slot (independent per point)
            for i in range(paths.shape[1] - 2):
                k = knots[s, i]
                low = 0.0 if k == 0 else np.float64(raw[s, n, k - 1])
                lift = _tanh(low + geometry[s, 4, i] * (raw[s, n, k] - low))
                lifts[s, n, i] = lift
                slope = geometry[s, 1, i]
                change = geometry[s, 2, i] * lift / (1.0 + slope * lift) + geometry[s, 3, i]
                # the cosine and sine of the half angle's double
                step = _half_angle_cos_sin(2.0 * change * geometry[s, 0, i])
                rotations[s, n, i + 1, 0], rotations[s, n, i + 1, 1] = step
            # then the turns, each the previous one rotated by its step, and the points
            x = np.float64(paths[s, 0, 0])
            y = np.float64(paths[s, 0, 1])
            out[s, n, 0, 0] = x
            out[s, n, 0, 1] = y
            cos_turn = 1.0
            sin_turn = 0.0
            for j in range(paths.shape[1] - 1):
                if j > 0:
                    cos_step = rotations[s, n, j, 0]
                    sin_step = rotations[s, n, j, 1]
                    cos_turn, sin_turn = (
                        cos_turn * cos_step - sin_turn * sin_step,
                        sin_turn * cos_step + cos_turn * sin_step,
                    )
                rotations[s, n, j, 0] = cos_turn
                rotations[s, n, j, 1] = sin_turn
                delta_x = np.float64(paths[s, j + 1, 0]) - paths[s, j, 0]
                delta_y = np.float64(paths[s, j + 1, 1]) - paths[s, j, 1]
                x += cos_turn * delta_x - sin_turn * delta_y
                y += sin_turn * delta_x + cos_turn * delta_y
                out[s, n, j + 1, 0] = x
                out[s, n, j + 1, 1] = y


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _bend_backward(paths, geometry, knots, lifts, rotations, grad, grad_raw):
    """Adds to ``grad_raw [S, N, K]`` the raw values' gradient from the bent points' ``grad``
    (with what :func:`_bend_forward` saved): point ``q`` is the start plus the turned segments
    before it, so segment ``j``'s turn gets the rotated segment's derivative dotted with the
    gradients of the points after it, and an interior point's heading change the gradients of
    the turns after it, times its length."""
    for s in prange(paths.shape[0]):
        for n in range(grad.shape[1]):
            after_x = 0.0  # gradient sums of the points after segment j
            after_y = 0.0
            later_turns = 0.0  # gradient sum of the turns of segment j and those after it
            for j in range(paths.shape[1] - 2, 0, -1):
                after_x += grad[s, n, j + 1, 0]
                after_y += grad[s, n, j + 1, 1]
                delta_x = np.float64(paths[s, j + 1, 0]) - paths[s, j, 0]
                delta_y = np.float64(paths[s, j + 1, 1]) - paths[s, j, 1]
                cos_turn = rotations[s, n, j, 0]
                sin_turn = rotations[s, n, j, 1]
                later_turns += after_x * (-sin_turn * delta_x - cos_turn * delta_y) + after_y * (
                    cos_turn * delta_x - sin_turn * delta_y
                )
                i = j - 1  # the interior point before segment j
                lift = lifts[s, n, i]
                slope = geometry[s, 1, i]
                grad_lift = later_turns * geometry[s, 0, i] * geometry[s, 2, i]
                grad_value = grad_lift / (1.0 + slope * lift) ** 2 * (1.0 - lift * lift)
                k = knots[s, i]
                t = geometry[s, 4, i]
                if k > 0:
                    grad_raw[s, n, k - 1] += (1.0 - t) * grad_value
                grad_raw[s, n, k] += t * grad_value


class FusedBentPaths(torch.autograd.Function):
    """``(paths [S, P, 2], raw [S, N, K], stations [S, P], knot_stations [K + 1], bound,
    clip, min_length)`` to the bent paths ``[S, N, P, 2]`` of
    :class:`ptnet.models.decoders.map_free_path.CurvatureProfile` (there: the law, units and
    arguments). Differentiable in ``raw``."""

    @staticmethod
    def forward(ctx, paths, raw, stations, knot_stations, bound, clip, min_length):
        _refuse_data_gradients(ctx, {0: "base paths", 2: "stations", 3: "knot_stations"})
        points = numpy_view(paths)
        rows, modes, count = points.shape[0], raw.shape[1], points.shape[1]
        interior = max(count - 2, 0)
        geometry = np.empty((rows, 5, interior))
        knots = np.empty((rows, interior), dtype=np.int64)
        lifts = np.empty((rows, modes, interior))
        rotations = np.empty((rows, modes, max(count - 1, 0), 2))
        out = np.empty((rows, modes, *points.shape[1:]), dtype=points.dtype)
        ctx.arrays = (points, geometry, knots, lifts, rotations)
        ctx.raw_shape, ctx.raw_dtype = raw.shape, raw.dtype
        if rows:  # training often rolls out no map-free goal: no kernel launch then
            _bend_forward(
                points, numpy_view(stations), numpy_view(raw), numpy_view(knot_stations.double()),
                bound, clip, min_length, geometry, knots, lifts, rotations, out,
            )  # fmt: skip
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, grad):
        grad_raw = None
        if ctx.needs_input_grad[1]:
            accumulated = np.zeros(ctx.raw_shape)
            if accumulated.size:
                _bend_backward(*ctx.arrays, numpy_view(grad), accumulated)
            grad_raw = torch.from_numpy(accumulated).to(ctx.raw_dtype)
        return None, grad_raw, None, None, None, None, None


def fused_bent_paths(
    paths: Tensor,
    raw: Tensor,
    stations: Tensor,
    knot_stations: Tensor,
    bound: float,
    clip: float,
    min_length: float,
) -> Tensor:
    """:class:`FusedBentPaths` on leading dimensions ``[...]``: paths ``[..., P, 2]``, raw
    ``[..., N, K]``, stations ``[..., P]`` -> ``[..., N, P, 2]``."""
    lead, points = paths.shape[:-2], paths.shape[-2]
    out = FusedBentPaths.apply(
        paths.reshape(-1, points, 2),
        raw.reshape(-1, *raw.shape[-2:]),
        stations.to(paths.dtype).reshape(-1, points),
        knot_stations,
        bound,
        clip,
        min_length,
    )
    return out.reshape(*lead, *out.shape[1:])


KERNELS = (_offset_forward, _offset_backward, _bend_forward, _bend_backward)
"""The four kernels (``pure_pursuit_fused.kernels_loaded_from_cache(KERNELS)`` counts those
loaded from numba's disk cache)."""


def warm_up() -> float:
    """Compile the four kernels, or load them from numba's disk cache, on one small path (the
    kernels' types are the net's: float32 paths, float64 knot stations); returns the seconds
    it took."""
    start = time.perf_counter()
    path = torch.stack([torch.arange(6.0), torch.zeros(6)], dim=-1)[None]
    stations = torch.arange(6.0)[None]
    knots = torch.zeros(1, 1, 3, requires_grad=True)
    knot_stations = torch.tensor([0.0, 2.0, 4.0])
    offset = fused_offset_paths(path, knots, torch.zeros_like(path), stations, knot_stations)
    bent = fused_bent_paths(path, knots[..., 1:], stations, knot_stations, 0.2, 0.99, 1e-3)
    (offset.sum() + bent.sum()).backward()
    return time.perf_counter() - start
