"""av2's lane-segment centerlines (``ArgoverseStaticMap.get_lane_segment_centerline``) of many
segments at once.

av2 resamples the left and right boundary each at :data:`CENTERLINE_POINTS` equally spaced
fractions of its chordal arc length (``av2.geometry.interpolate.interp_arc``) and averages the
two (the midpoint ladder). Here the boundaries with the same number of points are resampled
together, so every sum adds the same numbers in the same order as av2's one-boundary code and
each centerline is av2's to the bit; a segment whose boundaries are not two finite polylines of
at least 2 points each (a cul-de-sac, a broken boundary) is left to av2.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

CENTERLINE_POINTS = 10
"""Points of an av2 centerline (av2's ``NUM_CENTERLINE_INTERP_PTS``)."""


def ladder_centerlines(
    pairs: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[dict[int, np.ndarray], list[int]]:
    """The midpoint-ladder centerlines ``[CENTERLINE_POINTS, D]`` of the segments given as
    ``(left, right)`` boundary points ``[N, D]`` (D = 2 or 3, metres), by index, and the
    indices of the segments this leaves to av2 (see the module doc)."""
    sides = [(np.asarray(left), np.asarray(right)) for left, right in pairs]
    regular = _regular(sides)
    others = sorted(set(range(len(pairs))) - set(regular))
    if not regular:
        return {}, others
    arcs = _resampled_arcs([sides[k][side] for side in (0, 1) for k in regular])
    left, right = arcs[: len(regular)], arcs[len(regular) :]
    return {k: (a + b) / 2.0 for k, a, b in zip(regular, left, right, strict=True)}, others


def _regular(sides: list[tuple[np.ndarray, np.ndarray]]) -> list[int]:
    """The indices of the boundary pairs that are finite ``[N >= 2, D]`` arrays of the same D
    in (2, 3), their values tested at once."""
    shaped = [
        k
        for k, (left, right) in enumerate(sides)
        if left.ndim == right.ndim == 2
        and min(len(left), len(right)) >= 2
        and left.shape[1] == right.shape[1] in (2, 3)
    ]
    if not shaped:
        return []
    values = [side.ravel() for k in shaped for side in sides[k]]
    starts = np.cumsum([0] + [len(v) for v in values[:-1]])
    finite = np.logical_and.reduceat(np.isfinite(np.concatenate(values)), starts)
    return [k for k, both in zip(shaped, finite.reshape(-1, 2).all(1), strict=True) if both]


def _resampled_arcs(lines: list[np.ndarray]) -> list[np.ndarray]:
    """``[CENTERLINE_POINTS, D]`` each of ``lines`` (``[N, D]``, N >= 2) resampled as av2's
    ``interp_arc`` does, lines of the same D and dtype at once."""
    groups: dict[tuple, list[int]] = {}
    for k, line in enumerate(lines):
        groups.setdefault((line.shape[1], line.dtype.str), []).append(k)
    out: list[np.ndarray] = [np.empty(0)] * len(lines)
    for members in groups.values():
        resampled = _resampled_group([lines[k] for k in members])
        for row, k in enumerate(members):
            out[k] = resampled[row]
    return out


def _resampled_group(lines: list[np.ndarray]) -> np.ndarray:
    """``[G, CENTERLINE_POINTS, D]`` the polylines ``lines`` (``[N_g, D]``, N_g >= 2)
    resampled at equally spaced fractions of their chordal arc length, av2's ``interp_arc``
    step by step. The lines are padded to the longest by repeating their last points (zero
    chords, which no sum or search below reaches), except for each line's total chord length,
    summed over its own chords (those of lines of one length together) as numpy sums them."""
    counts = np.array([len(line) for line in lines])
    index = np.minimum(np.arange(counts.max()), counts[:, None] - 1)
    points = np.concatenate(lines)[np.concatenate([[0], np.cumsum(counts)[:-1]])[:, None] + index]
    fractions = np.linspace(0, 1, CENTERLINE_POINTS)
    chord = np.linalg.norm(np.diff(points, axis=1), axis=-1)  # [G, P - 1], 0 past each end
    total = np.empty(len(lines))
    for count in np.unique(counts):
        rows = np.flatnonzero(counts == count)
        total[rows] = np.sum(chord[rows, : count - 1], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):  # NaN for a boundary without length
        chord = chord / total[:, None]
    cumulative = np.concatenate([np.zeros((len(points), 1)), np.cumsum(chord, axis=-1)], axis=-1)
    bins = (cumulative[:, None, :] <= fractions[None, :, None]).sum(-1)  # np.digitize
    last = (counts - 1)[:, None]
    bins[:, fractions <= 0] = 1
    bins = np.where(bins <= 0, 1, bins)
    bins = np.where((bins >= counts[:, None]) | (fractions >= 1), last, bins)
    rows = np.arange(len(points))[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):  # a repeated point: NaN, as in av2
        share = (fractions - cumulative[rows, bins - 1]) / chord[rows, bins - 1]
    anchors = points[rows, bins - 1]
    return anchors + (points[rows, bins] - anchors) * share[..., None]
