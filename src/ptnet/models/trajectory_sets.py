"""Fixed trajectory sets derived from training futures: MultiPath's k-means anchors and
CoverNet's epsilon-coverage set. Everything is in the actor frame, metres."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import torch
from torch import Tensor

DISTANCE_CHUNK = 512
"""Rows of a pairwise distance matrix computed at once (``[512, N]`` at a time)."""

PAIR_CHUNK = 1 << 16
"""Candidate pairs whose exact step-wise distance is computed at once (``[65536, T, 2]``)."""


class TrainingData(Protocol):
    """What a net's ``fit_to_data`` needs of the datamodule
    (:class:`ptnet.data.datamodule.TrajectoryDataModule` provides it)."""

    def train_futures(self) -> Tensor:
        """``[N, T, 2]`` training futures, metres, actor frame."""
        ...

    def cached(self, name: str, compute: Callable[[], Tensor]) -> Tensor:
        """``compute()``, cached under ``name`` next to the training data."""
        ...


def _check_futures(futures: Tensor) -> None:
    if futures.ndim != 3 or futures.shape[-1] != 2 or len(futures) == 0:
        raise ValueError(
            f"futures must have shape [N, T, 2] with N >= 1, got {tuple(futures.shape)}"
        )


def _squared_distances(points: Tensor, point_norms: Tensor, centres: Tensor) -> Tensor:
    """``[N, K]`` squared Euclidean distances between the rows of ``points [N, D]`` (squared
    norms ``point_norms [N]``) and ``centres [K, D]``, as one matrix product (pass float64: it
    then loses no precision)."""
    cross = points @ centres.T
    return (point_norms[:, None] - 2 * cross + centres.square().sum(1)).clamp_min(0)


def _kmeans_plus_plus(
    points: Tensor, point_norms: Tensor, k: int, generator: torch.Generator
) -> Tensor:
    """``[k, D]`` k-means++ seeds: the first uniformly, each next one with probability
    proportional to its squared distance to the closest seed so far (uniformly among all
    points when every point coincides with a seed)."""
    chosen = [int(torch.randint(len(points), (1,), generator=generator))]
    closest = _squared_distances(points, point_norms, points[chosen])[:, 0]
    for _ in range(k - 1):
        weights = closest if bool(closest.sum() > 0) else torch.ones_like(closest)
        chosen.append(int(torch.multinomial(weights, 1, generator=generator)))
        seed = _squared_distances(points, point_norms, points[chosen[-1:]])[:, 0]
        closest = torch.minimum(closest, seed)
    return points[chosen]


def kmeans_anchors(futures: Tensor, k: int, iterations: int = 50, seed: int = 0) -> Tensor:
    """MultiPath's anchors: k-means over whole trajectories (each future is one point of
    ``R^{2T}``, squared Euclidean distance), seeded by k-means++.

    Lloyd iterations stop early once no anchor moves. A cluster left empty is re-seeded with
    the future farthest from its own anchor (several empty clusters take the farthest ones in
    order), so all ``k`` anchors stay in use. The result depends only on ``futures``, ``k``,
    ``iterations`` and ``seed``.

    Args:
        futures: ``[N, T, 2]`` training futures, metres, actor frame.
        k: number of anchors, ``1 <= k <= N``.
        iterations: at most this many Lloyd iterations, >= 1.
        seed: seed of the k-means++ draws.

    Returns:
        ``[k, T, 2]`` anchors, metres, in the dtype of ``futures``.
    """
    _check_futures(futures)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if len(futures) < k:
        raise ValueError(
            f"k = {k} anchors exceed the {len(futures)} training futures: lower "
            "model.num_anchors or use more training data"
        )
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    points = futures.flatten(1).double()
    point_norms = points.square().sum(1)
    centres = _kmeans_plus_plus(points, point_norms, k, torch.Generator().manual_seed(seed))
    for _ in range(iterations):
        distances, assignment = _squared_distances(points, point_norms, centres).min(dim=1)
        counts = torch.bincount(assignment, minlength=k)
        sums = torch.zeros_like(centres).index_add_(0, assignment, points)
        updated = sums / counts.clamp_min(1)[:, None]
        empty = counts == 0
        farthest = distances.topk(int(empty.sum())).indices
        updated[empty] = points[farthest]
        if torch.equal(updated, centres):
            break
        centres = updated
    return centres.view(k, *futures.shape[1:]).to(futures.dtype)


def _coverage_matrix(futures: Tensor, candidates: Tensor, epsilon: float) -> Tensor:
    """``[N, C]`` bool: future n is covered by candidate c, ``max_t |n_t - c_t| <= epsilon``.

    Built in chunks of :data:`DISTANCE_CHUNK` futures. Two necessary conditions, each one
    distance matrix (float64, a tiny margin for rounding), prune the pairs first: the final
    points lie within ``epsilon``, and the flattened trajectories within ``epsilon sqrt(T)``
    (their Euclidean distance is at most ``sqrt(T)`` times the largest step distance). Only
    the remaining pairs get the exact step-wise check, :data:`PAIR_CHUNK` pairs at a time.
    """
    bound = epsilon + 1e-6
    flat_bound = epsilon * futures.shape[1] ** 0.5 + 1e-6
    flat = candidates.flatten(1).double()
    final = candidates[:, -1].double()
    covered = torch.zeros(len(futures), len(candidates), dtype=torch.bool)
    for start in range(0, len(futures), DISTANCE_CHUNK):
        chunk = futures[start : start + DISTANCE_CHUNK]
        near = torch.cdist(chunk[:, -1].double(), final) <= bound
        near &= torch.cdist(chunk.flatten(1).double(), flat) <= flat_bound
        for pairs in near.nonzero().split(PAIR_CHUNK):
            rows, columns = pairs.unbind(1)
            distance = (chunk[rows] - candidates[columns]).norm(dim=-1).amax(-1)
            keep = distance <= epsilon
            covered[start + rows[keep], columns[keep]] = True
    return covered


def epsilon_coverage_set(
    futures: Tensor,
    epsilon: float,
    max_size: int,
    max_candidates: int = 4096,
    seed: int = 0,
) -> Tensor:
    """CoverNet's fixed trajectory set: greedy epsilon-coverage of the training futures.

    A trajectory a covers b when ``max_t |a_t - b_t| <= epsilon`` (metres, every step).
    Greedy set cover: repeatedly add the candidate that covers the most not-yet-covered
    futures (ties to the lowest index) until every future is covered or the set holds
    ``max_size`` trajectories.

    Candidates are the futures themselves. To bound the futures x candidates coverage matrix
    and its cost, at most ``max_candidates`` of them are considered at a time, drawn (seeded)
    from the futures not yet covered; their coverage is always counted over all of those
    futures. When no candidate of a draw covers anything new, the next draw comes from the
    futures still uncovered (each covers at least itself), so the set covers every future
    unless ``max_size`` stops it first. With ``N <= max_candidates`` this is the exact greedy
    cover. Members are returned in the order they were chosen (most covering first).

    Args:
        futures: ``[N, T, 2]`` training futures, metres, actor frame.
        epsilon: coverage radius, metres, > 0.
        max_size: largest set size, >= 1.
        max_candidates: candidates considered at a time, >= 1.
        seed: seed of the candidate draws.

    Returns:
        ``[K, T, 2]`` set members, ``K <= max_size``, in the dtype of ``futures``.
    """
    _check_futures(futures)
    if not epsilon > 0:
        raise ValueError(f"epsilon must be > 0 metres, got {epsilon}")
    if max_size < 1:
        raise ValueError(f"max_size must be >= 1, got {max_size}")
    if max_candidates < 1:
        raise ValueError(f"max_candidates must be >= 1, got {max_candidates}")
    generator = torch.Generator().manual_seed(seed)
    remaining = torch.arange(len(futures))  # the futures not covered yet
    chosen: list[Tensor] = []
    while len(chosen) < max_size and len(remaining) > 0:
        pool = remaining
        if len(pool) > max_candidates:
            draw = torch.randperm(len(pool), generator=generator)[:max_candidates]
            pool = pool[draw].sort().values
        covered = _coverage_matrix(futures[remaining], futures[pool], epsilon)
        open_ = torch.ones(len(remaining), dtype=torch.bool)
        gains = covered.sum(0)
        while len(chosen) < max_size:
            best = int(gains.argmax())
            if gains[best] == 0:
                break
            chosen.append(pool[best])
            newly = covered[:, best] & open_
            open_ &= ~newly
            gains -= covered[newly].sum(0)
        remaining = remaining[open_]
    return futures[torch.stack(chosen)]
