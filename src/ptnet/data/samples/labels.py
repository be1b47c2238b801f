"""Goal labels: which goal paths a ground-truth future follows.

Labels (the paper takes GoalNet's labelling; this rule deviates from a plain lateral threshold
so that it fits how real drivers keep their lanes, see ``python -m ptnet.tasks.calibrate``): a
lane path *fits* the future when

* the future heading agrees with the path's direction within ``match_heading`` at every step
  (on a lane-change path: over the last second, see below),
* and, for a path of the actor's own lanes, every future point stays within the path's lane
  areas (between its lanes' boundaries, ``match_allowance`` past them) or within its lane
  corridor (:func:`lane_corridor`: half the path's lane width plus ``match_allowance``;
  2.5 m on a 3.5 m lane, wide enough for a driver who cuts a corner by 2 m or drifts within the
  lane, narrower than the lane width to the next lane's centreline; no cap, 9.25 m on a 17 m
  ring lanelet), or, for a lane-change path, the future ends on it: over the last second its
  mean distance is within the path's lane-change end reach (:func:`lane_change_end_reach`:
  ``lane_change_end_distance``, or on a lane wider than 2 (``lane_change_end_distance`` +
  ``match_allowance``), 4.5 m by default, at least ``match_allowance`` inside the lane's edge, so
  that a driver who ends a lane change off the centre of a wide lane, straddling into it, still
  ends on it). A lane-change path's heading counts over that last second only: the target lane
  of a merge or a branch runs at an angle to the actor's own lane where the lane change
  starts, and only where the future ends on it must the two agree. An *entry path* (of an actor
  without a start lane, onto a lane ahead) is judged as a lane-change path is: its way onto the
  lane is a guess (straight, then an arc), and the actor need only end on that lane; it labels
  the actor ``lane``.

The labels are the fitting paths whose end offset (mean distance over the last second) is within
``match_margin`` of the best fitting path's: branches that share their geometry over the horizon
are all labelled, and a vehicle that changes lanes is labelled with the lane it enters, not the
one it leaves. The map-free path is the label only when no lane path fits; each such actor is
counted under one reason (:data:`LABEL_KINDS`): its future leaves the map (a point outside
every lane area and drivable area by more than ``off_map_margin``, :func:`future_off_map`), it
leaves the lanes for a drawn drivable area that holds no lane (a parking area, a driveway: a
point outside every lane area by more than the margin, inside the drivable area), it has no
lane nearby, or its lanes fail the heading or the lateral test.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ptnet.data.goal_paths import LaneIndex
from ptnet.data.samples.config import SampleConfig

LABEL_KINDS = (
    "lane",
    "lane_change",
    "off_map",
    "off_lane",
    "no_lane",
    "heading",
    "lateral",
    "no_future",
)
"""What labels an actor (``label_kind`` of a sample indexes this): a lane path of its own lanes,
a lane-change path, or the map-free path, because the future leaves the map, it leaves the
lanes for the drivable area beside them, no lane is near the actor, the lanes' directions
disagree with the future's heading, or the future strays laterally from them; ``no_future``
for samples built without a future. The map-free reasons lie between ``off_map`` and
``lateral``."""


END_SECONDS = 1.0
"""The end offset of a future from a path is its mean distance over this last stretch (s)."""


def lane_corridor(lane_width: np.ndarray, config: SampleConfig) -> np.ndarray:
    """The lane corridor (metres, same shape as ``lane_width``): the largest distance of a
    future point from a fitting path of the actor's own lanes, ``lane_width / 2 +
    match_allowance`` (``lane_width`` the path's lane width in metres, ``goal_lane_width``)."""
    return 0.5 * np.asarray(lane_width) + config.match_allowance


def lane_change_end_reach(lane_width: np.ndarray, config: SampleConfig) -> np.ndarray:
    """The largest end offset (metres, same shape as ``lane_width``) of a future from a fitting
    lane-change path: ``max(lane_change_end_distance, lane_width / 2 - match_allowance)``
    (``lane_width`` the path's lane width in metres; 1.5 m up to 4.5 m lanes, 2.25 m on a 6 m
    lane)."""
    return np.maximum(
        config.lane_change_end_distance, 0.5 * np.asarray(lane_width) - config.match_allowance
    )


def label_goals(
    cross: np.ndarray,
    heading_error: np.ndarray,
    lane_mask: np.ndarray,
    lane_change: np.ndarray,
    lane_width: np.ndarray,
    off_map: np.ndarray,
    off_lane: np.ndarray,
    config: SampleConfig,
    end_steps: int,
    inside_lanes: Callable[[np.ndarray], np.ndarray] | None = None,
    entry: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The lane-path labels of A actors with G goals by the module's rule, and what labels
    each actor.

    Args:
        cross: ``[A, G, T]`` signed distance of every future point from every path, metres.
        heading_error: ``[A, G, T]`` absolute heading difference, radians (of a lane-change
            path only the last ``end_steps`` count).
        lane_mask: ``[A, G]`` the real lane paths (no padding, no map-free path).
        lane_change: ``[A, G]`` the lane-change paths among them.
        lane_width: ``[A, G]`` metres, each path's lane width (its corridor's, see
            :func:`lane_corridor`, and its lane-change end reach, :func:`lane_change_end_reach`).
        off_map: ``[A]`` the futures that leave the map.
        off_lane: ``[A]`` the futures that leave the lanes (for the drivable area, or the map).
        config: the thresholds.
        end_steps: steps of the last stretch the end offset is averaged over.
        inside_lanes: given ``[A, G]`` the paths of the actor's own lanes that fit the
            heading but not the corridor, returns ``[A, G]`` those whose lane areas hold the
            whole future within ``match_allowance`` (their boundaries, where the corridor's
            mean width does not reach); they fit laterally too. None: the corridor alone.
        entry: ``[A, G]`` the entry paths among the lane paths (judged by where the future
            ends, like the lane-change paths; module docstring). None: none.

    Returns:
        ``match [A, G]`` (lane paths only; the caller adds the map-free label) and
        ``label_kind [A]`` indices into :data:`LABEL_KINDS`.
    """
    distance = np.abs(cross)
    by_end = lane_change if entry is None else lane_change | entry
    heading_span = np.where(by_end, heading_error[..., -end_steps:].max(-1), heading_error.max(-1))
    heading_fits = (heading_span <= config.match_heading) & lane_mask
    end_offset = distance[..., -end_steps:].mean(-1)
    corridor_fits = distance.max(-1) <= lane_corridor(lane_width, config)
    if inside_lanes is not None:
        corridor_fits |= inside_lanes(heading_fits & ~by_end & ~corridor_fits)
    lateral_fits = np.where(
        by_end, end_offset <= lane_change_end_reach(lane_width, config), corridor_fits
    )
    fits = heading_fits & lateral_fits
    best = np.where(fits, end_offset, np.inf).min(-1, keepdims=True)
    match = fits & (end_offset <= best + config.match_margin)
    kind = np.select(
        [
            (match & ~lane_change).any(-1),
            match.any(-1),
            off_map,
            off_lane,
            ~lane_mask.any(-1),
            (lateral_fits & lane_mask).any(-1),
        ],
        [
            LABEL_KINDS.index(k)
            for k in ("lane", "lane_change", "off_map", "off_lane", "no_lane", "heading")
        ],
        LABEL_KINDS.index("lateral"),
    )
    return match, kind


def future_off_map(
    index: LaneIndex, future: np.ndarray, near_lane: np.ndarray, off_map_margin: float
) -> tuple[np.ndarray, np.ndarray]:
    """Which futures ``[A, T, 2]`` (world, metres) leave the map and which the lanes: ``[A]``
    each, True where a point lies outside every lane area and drivable area of the scenario
    (``index.map_areas``), resp. outside every lane area (``index.lane_areas``), by more than
    ``off_map_margin`` metres. Without drivable areas the two agree.

    ``near_lane [A, T]`` marks the points already known to be that close to a lane (within
    the margin of the centreline of one of the actor's lane paths, which lies inside its lane
    area); only the others are measured against the whole map, in bounded chunks
    (:class:`~ptnet.data.lane_areas.Areas`).
    """
    off_lanes = np.zeros(future.shape[:2], bool)
    off_lanes[~near_lane] = ~index.lane_areas.near_any(future[~near_lane], off_map_margin)
    off_map = np.zeros_like(off_lanes)
    off_map[off_lanes] = ~index.map_areas.near_any(future[off_lanes], off_map_margin)
    return off_map.any(-1), off_lanes.any(-1)
