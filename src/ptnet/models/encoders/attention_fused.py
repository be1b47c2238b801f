"""Fused CPU kernels of the scene encoder's attention core
(:class:`ptnet.models.encoders.scene.RelativePoseAttention`): one numba loop for the forward
pass and one for its hand-derived adjoint.

The core reads each pair's key and value rows, adds the pair's relative-pose embedding,
takes the per-head dot products with the query, a masked softmax over the pairs and the
weighted sum of the values. In torch that is a dozen operations, each a pass over tensors of
``[S, k, D / 2]`` (a few MB: the lane stage has 16,000 pairs), forward and backward, and the
key and value rows are copied per pair and summed back per row. Here the forward pass is one
pass over the pairs per query and the backward pass one more, which adds the key and value
gradients straight into their rows (one buffer per thread, summed after). The torch expressions
in :class:`~ptnet.models.encoders.scene.RelativePoseAttention` are the reference (any device,
autograd); the tests hold the two equal, values and gradients.

The sums are reassociated (numba's ``fastmath`` without the no-NaN and no-infinity
assumptions), so the result differs from the reference's in the last bits. The kernels compile
on first use and numba caches them on disk, as the rollout's
(:mod:`ptnet.models.decoders.pure_pursuit_fused`, whose import starts numba's threads keeping
torch's thread count); they run on numba's threads, one block of queries per thread.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import torch
from numba import njit, prange

# importing the rollout's kernels starts numba's threads, keeping torch's thread count
from ptnet.models.decoders.pure_pursuit_fused import numpy_view

REASSOCIATE = {"reassoc", "contract", "arcp", "nsz"}
"""numba's fastmath flags here: the sums may be reordered (vectorised), NaN and infinity keep
their meaning (masked pairs start the softmax's maximum at minus infinity)."""


@njit(cache=True, parallel=True, nogil=True, error_model="numpy", fastmath=REASSOCIATE)
def _attend_forward(query, keys, values, pose, rows, mask, scale, weights, out):
    """``out [S, D]``: per query ``s`` and head, the softmax over its valid pairs ``j``
    (``mask [S, k]``) of ``scale q . (keys[rows[s, j]] + pose[s, j])``, weighting
    ``values[rows[s, j]] + pose[s, j]``; the weights into ``weights [S, k, H]`` (0 where
    masked, and for a query with no valid pair)."""
    pairs, heads = pose.shape[1], query.shape[1]
    width = query.shape[2]
    for s in prange(pose.shape[0]):
        for h in range(heads):
            top = -np.inf
            for j in range(pairs):
                if mask[s, j]:
                    r = rows[s, j]
                    dot = 0.0
                    for w in range(width):
                        c = h * width + w
                        dot += query[s, h, w] * (keys[r, c] + pose[s, j, c])
                    weights[s, j, h] = scale * dot
                    top = max(top, scale * dot)
            total = 0.0
            for j in range(pairs):
                e = math.exp(weights[s, j, h] - top) if mask[s, j] else 0.0
                weights[s, j, h] = e
                total += e
            inverse = 1.0 / total if total > 0.0 else 0.0
            for w in range(width):
                out[s, h * width + w] = 0.0
            for j in range(pairs):
                p = weights[s, j, h] * inverse
                weights[s, j, h] = p
                if p != 0.0:
                    r = rows[s, j]
                    for w in range(width):
                        c = h * width + w
                        out[s, c] += p * (values[r, c] + pose[s, j, c])


@njit(cache=True, parallel=True, nogil=True, error_model="numpy", fastmath=REASSOCIATE)
def _attend_backward(
    query, keys, values, pose, rows, weights, grad, scale, grad_query, grad_keys, grad_values,
    grad_pose,
):  # fmt: skip
    """The adjoint of :func:`_attend_forward` for the output's ``grad [S, D]``: into
    ``grad_query [S, H, D / H]`` and ``grad_pose [S, k, D]``, and added into ``grad_keys``,
    ``grad_values [T, R, D]`` (zeros on entry; block ``t`` of the queries adds into buffer
    ``t``)."""
    count, pairs, heads = pose.shape[0], pose.shape[1], query.shape[1]
    width = query.shape[2]
    blocks = grad_keys.shape[0]
    per_block = (count + blocks - 1) // blocks
    for block in prange(blocks):
        along = np.empty(pairs)
        for s in range(block * per_block, min(count, (block + 1) * per_block)):
            for h in range(heads):
                mean = 0.0
                for j in range(pairs):
                    p = weights[s, j, h]
                    dot = 0.0
                    if p != 0.0:
                        r = rows[s, j]
                        for w in range(width):
                            c = h * width + w
                            dot += grad[s, c] * (values[r, c] + pose[s, j, c])
                    along[j] = dot
                    mean += p * dot
                for w in range(width):
                    grad_query[s, h, w] = 0.0
                for j in range(pairs):
                    p = weights[s, j, h]
                    if p == 0.0:
                        for w in range(width):
                            grad_pose[s, j, h * width + w] = 0.0
                        continue
                    logit = p * (along[j] - mean) * scale
                    r = rows[s, j]
                    for w in range(width):
                        c = h * width + w
                        to_key = logit * query[s, h, w]
                        to_value = p * grad[s, c]
                        grad_keys[block, r, c] += to_key
                        grad_values[block, r, c] += to_value
                        grad_pose[s, j, c] = to_key + to_value
                        grad_query[s, h, w] += logit * (keys[r, c] + pose[s, j, c])


class FusedRelativePoseAttention(torch.autograd.Function):
    """``(query [S, H, D / H], keys [R, D], values [R, D], pose [S, k, D], rows [S, k], mask
    [S, k])`` to the attended values ``[S, D]``: query ``s`` attends over its pairs ``j``,
    whose key and value are the rows ``rows[s, j]`` plus the pair's pose embedding
    ``pose[s, j]``, the valid ones (``mask``) only; per head, logits scaled by
    ``1 / sqrt(D / H)``; a query with no valid pair gets zeros. Differentiable in the query,
    the keys, the values and the pose embeddings. Computed in float64 where an input is, else
    in float32 (half-precision inputs, as autocast gives, included), and returned so."""

    @staticmethod
    def forward(ctx, query, keys, values, pose, rows, mask):
        inputs = (query, keys, values, pose)
        wide = any(tensor.dtype == torch.float64 for tensor in inputs)
        compute = torch.float64 if wide else torch.float32  # half precision (autocast) too
        arrays = (*(numpy_view(tensor.to(compute)) for tensor in inputs), numpy_view(rows))
        query_values, pose_values = arrays[0], arrays[3]
        weights = np.empty((*pose_values.shape[:2], query_values.shape[1]), pose_values.dtype)
        out = np.empty((pose_values.shape[0], pose_values.shape[2]), pose_values.dtype)
        scale = 1.0 / math.sqrt(query_values.shape[2])
        _attend_forward(*arrays, numpy_view(mask), scale, weights, out)
        ctx.arrays, ctx.scale = (*arrays, weights), scale
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, grad):
        query, keys, values, pose, rows, weights = ctx.arrays
        blocks = min(numba.get_num_threads(), max(len(pose), 1))
        grad_query, grad_pose = np.empty_like(query), np.empty_like(pose)
        grad_keys = np.zeros((blocks, *keys.shape), keys.dtype)
        grad_values = np.zeros((blocks, *values.shape), values.dtype)
        _attend_backward(
            query, keys, values, pose, rows, weights, numpy_view(grad), ctx.scale, grad_query,
            grad_keys, grad_values, grad_pose,
        )  # fmt: skip
        return (
            torch.from_numpy(grad_query),
            torch.from_numpy(grad_keys).sum(0),
            torch.from_numpy(grad_values).sum(0),
            torch.from_numpy(grad_pose),
            None,
            None,
        )


KERNELS = (_attend_forward, _attend_backward)
"""The two kernels (``pure_pursuit_fused.kernels_loaded_from_cache(KERNELS)`` counts those
loaded from numba's disk cache)."""


def warm_up() -> float:
    """Compile both kernels, or load them from numba's disk cache, on one float32 query (the
    net's types); returns the seconds it took."""
    start = time.perf_counter()
    query = torch.zeros(1, 1, 2, requires_grad=True)
    keys, pose = torch.zeros(1, 2), torch.zeros(1, 1, 2)
    rows, mask = torch.zeros(1, 1, dtype=torch.long), torch.ones(1, 1, dtype=torch.bool)
    FusedRelativePoseAttention.apply(query, keys, keys, pose, rows, mask).sum().backward()
    return time.perf_counter() - start
