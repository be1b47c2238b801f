"""The mean width of AV2 lane segments between their left and right boundaries, all segments of
a map at once (padded arrays, no loop over the segments).

A boundary of N points is padded to the longest one by repeating its last point: the padding
adds zero-length steps, which leave every arc length unchanged, and is masked out of the
projections, so each segment's width is the value the one-segment computation gives, to the bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ptnet.data.geometry import EPS, project_onto_polylines
from ptnet.data.scenario import MIN_DISTINCT_POINT_SPACING

WIDTH_SAMPLES = 10
"""Points per boundary at which :func:`boundary_widths` measures the lane width."""
SMALLEST_BUCKET = 16
"""Boundary points to which :func:`boundary_widths` pads at least (one bucket for most maps)."""
RESAMPLE_MIN_STEP = 1e-6
"""Metres; a boundary step this short or shorter is dropped before resampling (as
:func:`ptnet.data.geometry.resample_polyline` does)."""


def boundary_widths(pairs: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[float | None]:
    """Mean width (metres) of each lane given as its ``(left, right)`` boundaries ``[N, 2+]``
    (xy first): the distance of :data:`WIDTH_SAMPLES` points spread evenly along each boundary
    (at arc-length fractions ``(k + 0.5) / WIDTH_SAMPLES``) from the other boundary polyline (its
    end segments extended as rays), the two directions averaged. None for a boundary of fewer
    than 2 points, a non-finite point or a length of at most ``MIN_DISTINCT_POINT_SPACING``,
    and for a width that is not positive. Lanes of similar point counts are measured together
    (padded to the next power of two, at least :data:`SMALLEST_BUCKET`), so a long boundary does
    not pad every other one."""
    sides = [[np.asarray(side, float) for side in pair] for pair in pairs]
    shaped = [
        k
        for k, pair in enumerate(sides)
        if all(side.ndim == 2 and len(side) >= 2 and side.shape[1] >= 2 for side in pair)
    ]
    widths: list[float | None] = [None] * len(pairs)
    buckets: dict[int, list[int]] = {}
    for k in shaped:
        longest = max(len(side) for side in sides[k])
        buckets.setdefault(max(SMALLEST_BUCKET, 1 << (longest - 1).bit_length()), []).append(k)
    for members in buckets.values():
        bucket_widths = _bucket_widths([[side[:, :2] for side in sides[k]] for k in members])
        for k, width in zip(members, bucket_widths, strict=True):
            widths[k] = width
    return widths


def _bucket_widths(pairs: list[list[np.ndarray]]) -> list[float | None]:
    """:func:`boundary_widths` of ``pairs`` of xy boundaries ``[N, 2]`` (N >= 2), at once."""
    left, left_count = _padded([pair[0] for pair in pairs])
    right, right_count = _padded([pair[1] for pair in pairs])
    finite = np.isfinite(left).all((1, 2)) & np.isfinite(right).all((1, 2))
    widths: list[float | None] = [None] * len(pairs)
    rows = np.flatnonzero(finite)
    if not len(rows):
        return widths
    left, left_count, right, right_count = (
        left[rows],
        left_count[rows],
        right[rows],
        right_count[rows],
    )
    left_length, right_length = _arc_lengths(left), _arc_lengths(right)
    gaps = [
        _mean_gap(left, left_length[:, -1], right, right_count),
        _mean_gap(right, right_length[:, -1], left, left_count),
    ]
    long_enough = (left_length[:, -1] > MIN_DISTINCT_POINT_SPACING) & (
        right_length[:, -1] > MIN_DISTINCT_POINT_SPACING
    )
    width = (gaps[0] + gaps[1]) / 2
    measured = long_enough & np.isfinite(width) & (width > 0)
    for row in np.flatnonzero(measured):
        widths[rows[row]] = float(width[row])
    return widths


def _padded(lines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``[L, P, 2]`` the polylines ``lines`` (``[N_l, 2]``, N_l >= 1) padded to the longest by
    repeating their last points, and ``[L]`` their point counts."""
    counts = np.array([len(line) for line in lines])
    index = np.minimum(np.arange(counts.max()), counts[:, None] - 1)  # [L, P]
    flat = np.concatenate(lines)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return flat[starts[:, None] + index], counts


def _arc_lengths(lines: np.ndarray) -> np.ndarray:
    """``[L, P]`` cumulative arc length of the polylines ``[L, P, 2]``, from 0."""
    steps = np.linalg.norm(np.diff(lines, axis=1), axis=-1)
    return np.concatenate([np.zeros((len(lines), 1)), np.cumsum(steps, axis=1)], axis=1)


def _mean_gap(
    sides: np.ndarray, lengths: np.ndarray, others: np.ndarray, other_counts: np.ndarray
) -> np.ndarray:
    """``[L]`` mean distance of the :data:`WIDTH_SAMPLES` points spread along each of ``sides``
    ``[L, P, 2]`` (padded, of arc lengths ``lengths [L]``) from the matching one of ``others``
    ``[L, P', 2]`` (padded, ``other_counts [L]`` points)."""
    stations = lengths[:, None] * (np.arange(WIDTH_SAMPLES) + 0.5) / WIDTH_SAMPLES
    points = _resampled(sides, stations)
    _, cross, _ = project_onto_polylines(points, others, other_counts)
    return np.abs(cross).mean(-1)


def _resampled(lines: np.ndarray, stations: np.ndarray) -> np.ndarray:
    """``[L, S, 2]`` the points at arc lengths ``stations [L, S]`` (within each length or past
    it, extrapolated along the last segment) along ``lines [L, P, 2]`` (padded), after dropping
    steps of at most :data:`RESAMPLE_MIN_STEP`: what ``resample_polyline`` gives line by line,
    its ``np.interp`` computed as numpy does."""
    steps = np.linalg.norm(np.diff(lines, axis=1), axis=-1)
    keep = np.concatenate([np.ones((len(lines), 1), bool), steps > RESAMPLE_MIN_STEP], axis=1)
    counts = keep.sum(1)
    order = np.argsort(~keep, axis=1, kind="stable")
    order = np.take_along_axis(order, np.minimum(np.arange(keep.shape[1]), counts[:, None] - 1), 1)
    kept = np.take_along_axis(lines, order[..., None], axis=1)  # [L, P, 2], last point repeated
    s = _arc_lengths(kept)
    rows = np.arange(len(lines))[:, None]
    last = (counts - 1)[:, None]
    below = np.minimum((s[:, None, :] <= stations[..., None]).sum(-1) - 1, last)  # [L, S]
    above = np.minimum(below + 1, last)
    s_below, s_above = s[rows, below], s[rows, above]
    p_below, p_above = kept[rows, below], kept[rows, above]
    slope = (p_above - p_below) / np.where(below == last, 1.0, s_above - s_below)[..., None]
    inner = slope * (stations - s_below)[..., None] + p_below
    exact = (below == last) | (stations == s_below)
    points = np.where(exact[..., None], p_below, inner)
    line = rows[:, 0]
    end_step = kept[line, counts - 1] - kept[line, counts - 2]
    end_length = s[line, counts - 1] - s[line, counts - 2]
    end_dir = end_step / np.maximum(end_length, EPS)[:, None]
    after = stations > s[rows, last]
    beyond = kept[rows, last] + (stations - s[rows, last])[..., None] * end_dir[:, None]
    return np.where(after[..., None], beyond, points)
