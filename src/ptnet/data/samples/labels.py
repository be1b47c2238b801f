"""Goal labels: which goal paths a ground-truth future follows.

Labels (the paper takes GoalNet's labelling; this rule deviates from a plain lateral threshold
so that it fits how real drivers keep their lanes, see ``python -m ptnet.tasks.calibrate``): a
lane path *fits* the future when

* the future heading agrees with the path's direction within ``match_heading`` at every step,
* and, for a path of the actor's own lanes, every future point stays within the path's lane
  corridor of it (:func:`lane_corridor`: half the path's lane width plus ``match_allowance``;
  2.5 m on a 3.5 m lane, wide enough for a driver who cuts a corner by 2 m or drifts within the
  lane, narrower than the lane width to the next lane's centreline), or, for a lane-change
  path, the future ends on it: its mean distance over the last second is within
  ``lane_change_end_distance``.

The labels are the fitting paths whose end offset (mean distance over the last second) is within
``match_margin`` of the best fitting path's: branches that share their geometry over the horizon
are all labelled, and a vehicle that changes lanes is labelled with the lane it enters, not the
one it leaves. The map-free path is the label only when no lane path fits; each such actor is
counted under one reason (:data:`LABEL_KINDS`): its future leaves the map (a point farther than
``off_map_distance`` from every lane centreline), it has no lane nearby, or its lanes fail the
heading or the lateral test.
"""

from __future__ import annotations

import numpy as np

from ptnet.data.goal_paths import LaneIndex
from ptnet.data.samples.config import SampleConfig

LABEL_KINDS = ("lane", "lane_change", "off_map", "no_lane", "heading", "lateral", "no_future")
"""What labels an actor (``label_kind`` of a sample indexes this): a lane path of its own lanes,
a lane-change path, or the map-free path, because the future leaves the map, no lane is near
the actor, the lanes' directions disagree with the future's heading, or the future strays
laterally from them; ``no_future`` for samples built without a future."""


END_SECONDS = 1.0
"""The end offset of a future from a path is its mean distance over this last stretch (s)."""


def lane_corridor(lane_width: np.ndarray, config: SampleConfig) -> np.ndarray:
    """The lane corridor (metres, same shape as ``lane_width``): the largest distance of a
    future point from a fitting path of the actor's own lanes, ``lane_width / 2 +
    match_allowance`` (``lane_width`` the path's lane width in metres, ``goal_lane_width``)."""
    return 0.5 * np.asarray(lane_width) + config.match_allowance


def label_goals(
    cross: np.ndarray,
    heading_error: np.ndarray,
    lane_mask: np.ndarray,
    lane_change: np.ndarray,
    lane_width: np.ndarray,
    off_map: np.ndarray,
    config: SampleConfig,
    end_steps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The lane-path labels of A actors with G goals by the module's rule, and what labels
    each actor.

    Args:
        cross: ``[A, G, T]`` signed distance of every future point from every path, metres.
        heading_error: ``[A, G, T]`` absolute heading difference, radians.
        lane_mask: ``[A, G]`` the real lane paths (no padding, no map-free path).
        lane_change: ``[A, G]`` the lane-change paths among them.
        lane_width: ``[A, G]`` metres, each path's lane width (its corridor's, see
            :func:`lane_corridor`).
        off_map: ``[A]`` the futures that leave the map.
        config: the thresholds.
        end_steps: steps of the last stretch the end offset is averaged over.

    Returns:
        ``match [A, G]`` (lane paths only; the caller adds the map-free label) and
        ``label_kind [A]`` indices into :data:`LABEL_KINDS`.
    """
    distance = np.abs(cross)
    heading_fits = (heading_error.max(-1) <= config.match_heading) & lane_mask
    end_offset = distance[..., -end_steps:].mean(-1)
    lateral_fits = np.where(
        lane_change,
        end_offset <= config.lane_change_end_distance,
        distance.max(-1) <= lane_corridor(lane_width, config),
    )
    fits = heading_fits & lateral_fits
    best = np.where(fits, end_offset, np.inf).min(-1, keepdims=True)
    match = fits & (end_offset <= best + config.match_margin)
    kind = np.select(
        [
            (match & ~lane_change).any(-1),
            match.any(-1),
            off_map,
            ~lane_mask.any(-1),
            (lateral_fits & lane_mask).any(-1),
        ],
        [LABEL_KINDS.index(k) for k in ("lane", "lane_change", "off_map", "no_lane", "heading")],
        LABEL_KINDS.index("lateral"),
    )
    return match, kind


OFF_MAP_SEGMENT_CHUNK = 4096
"""Lane segments measured at once by :func:`future_off_map`."""


def future_off_map(
    index: LaneIndex, future: np.ndarray, near_lane: np.ndarray, off_map_distance: float
) -> np.ndarray:
    """``[A]`` True where a future ``[A, T, 2]`` (world, metres) has a point farther than
    ``off_map_distance`` from every lane centreline of the scenario (any direction).

    ``near_lane [A, T]`` marks the points already known to be that close to a lane (to one of
    the actor's lane paths); only the others are measured against the whole map.
    """
    far = np.zeros(future.shape[:2], bool)
    points = future[~near_lane]
    if len(points) == 0:
        return far.any(-1)
    if len(index.seg_lane) == 0:
        far[~near_lane] = True
        return far.any(-1)
    start, delta = index.seg_start, index.seg_end - index.seg_start
    length2 = np.maximum(np.einsum("sk,sk->s", delta, delta), 1e-12)
    gap = np.full(len(points), np.inf)
    for chunk in range(0, len(start), OFF_MAP_SEGMENT_CHUNK):  # bounds the [Q, S, 2] arrays
        rows = slice(chunk, chunk + OFF_MAP_SEGMENT_CHUNK)
        rel = points[:, None] - start[None, rows]
        t = np.clip(np.einsum("qsk,sk->qs", rel, delta[rows]) / length2[rows], 0.0, 1.0)
        gap = np.minimum(gap, np.linalg.norm(rel - t[..., None] * delta[rows], axis=-1).min(-1))
    far[~near_lane] = gap > off_map_distance
    return far.any(-1)
