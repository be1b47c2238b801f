"""A town as an Argoverse 2 map (``log_map_archive_*.json``), for
:mod:`ptnet.data.sources.synthetic.export_av2`.

Map (the whole town, in its frame; z = 0): each town lane is a chain of AV2 lane segments
(:func:`town_map`) with boundaries at +/- ``lane_width / 2`` along the vertex normals, cut so
that av2's recomputed centreline (the midpoint ladder of the boundaries resampled to 10 points)
and the town's centreline lie within :data:`SEGMENT_TOLERANCE` of each other; coordinates are
rounded to the millimetre. Segment ``s`` of the ``i``-th lane of ``Town.lanes`` has id
``LANE_ID_BASE * (i + 1) + s``; successors / predecessors chain the segments of a lane and join
the last (first) segment of a lane to the first (last) of its town successors (predecessors);
neighbours (same-direction only, as in the town) join abreast segments, which neighbouring
lanes share because they are cut at the same vertices. ``is_intersection`` is
``Lane.in_intersection``, ``lane_type`` VEHICLE, marks DASHED_WHITE between neighbours,
DOUBLE_SOLID_YELLOW on the road's centre line, SOLID_WHITE at the kerb, NONE in intersections.
Drivable areas (ids 1, 2, ...): per road, the outline of its two outermost lanes' right
boundaries; per intersection, the bounding rectangle of its connectors' boundaries (the boxes
are axis-aligned). No pedestrian crossings.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from ptnet.data.scenario import Lane
from ptnet.data.sources.av2.common import import_av2
from ptnet.data.sources.synthetic.town import polyline_normals

interpolate = import_av2("geometry.interpolate")

SEGMENT_TOLERANCE = 0.008
"""Metres av2's recomputed centreline of a segment may lie from the town's, either way."""
COORDINATE_DECIMALS = 3
"""Map coordinates are rounded to this many decimals (millimetres)."""
LANE_ID_BASE = 1000
"""Segment ids are ``LANE_ID_BASE * (lane index + 1) + segment index``."""

_ROAD_ID = re.compile(r"([hv]\d+\.\d+)[ewns]\d+$")
_CONNECTOR_ID = re.compile(r"(x\d+\.\d+):")


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """``[N]`` metres from each of ``points`` ``[N, 2]`` to the polyline ``line`` ``[M, 2]``."""
    start, step = line[:-1], np.diff(line, axis=0)  # [M - 1, 2]
    along = np.einsum("nmk,mk->nm", points[:, None] - start, step)
    along = np.clip(along / np.maximum((step**2).sum(1), 1e-12), 0.0, 1.0)
    nearest = start + along[..., None] * step  # [N, M - 1, 2]
    return np.linalg.norm(points[:, None] - nearest, axis=-1).min(axis=1)


def _boundaries(centerline: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right boundaries ``[P, 2]`` (metres, rounded) at ``half_width`` from the
    centreline ``[P, 2]`` along its vertex normals."""
    _, right = polyline_normals(np.asarray(centerline, float))
    return (
        np.round(centerline - half_width * right, COORDINATE_DECIMALS),
        np.round(centerline + half_width * right, COORDINATE_DECIMALS),
    )


def _fit_error(centerline: np.ndarray, left: np.ndarray, right: np.ndarray) -> float:
    """Metres between av2's centreline of the segment with boundaries ``left`` / ``right``
    and the town's ``centerline`` piece ``[P, 2]``, the larger of both directions."""
    recomputed, _ = interpolate.compute_midpoint_line(
        left, right, interpolate.NUM_CENTERLINE_INTERP_PTS
    )
    return float(
        max(
            _distance_to_polyline(centerline, recomputed).max(),
            _distance_to_polyline(recomputed, centerline).max(),
        )
    )


def _cuts(pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> list[int]:
    """Vertex indices ``[S + 1]`` cutting lanes of equal point count (each ``(centerline, left,
    right)``) greedily from the start into the longest segments that every lane fits within
    :data:`SEGMENT_TOLERANCE` (one edge always fits: its midpoints are the centreline's).

    The fit is not monotonic in the length (on a curve, 9 edges of even spacing fit exactly,
    as av2's 10 points are then the town's vertices, while 8 do not), so every end is tried,
    the longest first."""
    last = len(pieces[0][0]) - 1
    cuts = [0]
    while cuts[-1] < last:
        start = cuts[-1]
        cuts.append(
            next(
                (
                    end
                    for end in range(last, start + 1, -1)
                    if all(
                        _fit_error(c[start : end + 1], l[start : end + 1], r[start : end + 1])
                        <= SEGMENT_TOLERANCE
                        for c, l, r in pieces
                    )
                ),
                start + 1,
            )
        )
    return cuts


def _neighbour_groups(lanes: dict[str, Lane]) -> list[list[str]]:
    """The lanes in groups of same-direction neighbours (each group right to left as linked,
    one lane where it has none), in the order of their first lane in ``lanes``."""
    grouped: set[str] = set()
    groups = []
    for lane_id in lanes:
        if lane_id in grouped:
            continue
        rightmost = lane_id
        while lanes[rightmost].right_neighbours:
            rightmost = lanes[rightmost].right_neighbours[0]
        group = [rightmost]
        while lanes[group[-1]].left_neighbours:
            group.append(lanes[group[-1]].left_neighbours[0])
        grouped.update(group)
        groups.append(group)
    return groups


@dataclass(frozen=True)
class TownMap:
    """One town as an AV2 map.

    Attributes:
        archive: the ``log_map_archive_*.json`` content (AV2 map schema).
        segment_ids: town lane id -> its AV2 segment ids in driving order.
    """

    archive: dict[str, Any]
    segment_ids: dict[str, list[int]]


def _points(line: np.ndarray) -> list[dict[str, float]]:
    """A ``[P, 2]`` polyline as AV2 JSON points (z = 0, rounded)."""
    rounded = np.round(line, COORDINATE_DECIMALS).tolist()
    return [{"x": x, "y": y, "z": 0.0} for x, y in rounded]


def town_map(lanes: dict[str, Lane], lane_width: float) -> TownMap:
    """The AV2 map of a town's ``lanes`` (rules in the module docstring).

    Raises:
        ValueError: if neighbouring lanes differ in point count, or a lane id follows neither
            the town's road nor its connector id format.
    """
    index = {lane_id: i for i, lane_id in enumerate(lanes)}
    bounds = {
        lane_id: _boundaries(lane.centerline, lane_width / 2) for lane_id, lane in lanes.items()
    }
    cuts: dict[str, list[int]] = {}
    for group in _neighbour_groups(lanes):
        counts = {len(lanes[lane_id].centerline) for lane_id in group}
        if len(counts) > 1:
            raise ValueError(f"neighbouring lanes {group} differ in point count {sorted(counts)}")
        group_cuts = _cuts([(lanes[i].centerline, *bounds[i]) for i in group])
        cuts.update(dict.fromkeys(group, group_cuts))
    ids = {
        lane_id: [LANE_ID_BASE * (index[lane_id] + 1) + s for s in range(len(cuts[lane_id]) - 1)]
        for lane_id in lanes
    }

    def marks(lane: Lane, side: str) -> str:
        if getattr(lane, f"{side}_neighbours"):
            return "DASHED_WHITE"
        if lane.in_intersection:
            return "NONE"
        return "DOUBLE_SOLID_YELLOW" if side == "left" else "SOLID_WHITE"

    segments: dict[str, dict[str, Any]] = {}
    for lane_id, lane in lanes.items():
        left, right = bounds[lane_id]
        own = ids[lane_id]
        for s, (start, end) in enumerate(zip(cuts[lane_id][:-1], cuts[lane_id][1:], strict=True)):
            piece = slice(start, end + 1)
            neighbours = {
                side: ids[others[0]][s] if others else None
                for side, others in (
                    ("left", lane.left_neighbours),
                    ("right", lane.right_neighbours),
                )
            }
            segments[str(own[s])] = {
                "centerline": _points(lane.centerline[piece]),
                "id": own[s],
                "is_intersection": bool(lane.in_intersection),
                "lane_type": "VEHICLE",
                "left_lane_boundary": _points(left[piece]),
                "left_lane_mark_type": marks(lane, "left"),
                "left_neighbor_id": neighbours["left"],
                "predecessors": [own[s - 1]] if s else [ids[p][-1] for p in lane.predecessors],
                "right_lane_boundary": _points(right[piece]),
                "right_lane_mark_type": marks(lane, "right"),
                "right_neighbor_id": neighbours["right"],
                "successors": [own[s + 1]]
                if s < len(own) - 1
                else [ids[n][0] for n in lane.successors],
            }
    archive = {
        "drivable_areas": _drivable_areas(lanes, bounds),
        "lane_segments": segments,
        "pedestrian_crossings": {},
    }
    return TownMap(archive=archive, segment_ids=ids)


def _drivable_areas(
    lanes: dict[str, Lane], bounds: dict[str, tuple[np.ndarray, np.ndarray]]
) -> dict[str, dict[str, Any]]:
    """AV2 drivable areas: per road the ring of the right boundaries of its two outermost
    (kerb) lanes, per intersection the bounding rectangle of its connectors' boundaries."""
    kerbs: dict[str, list[np.ndarray]] = {}
    boxes: dict[str, list[np.ndarray]] = {}
    for lane_id, lane in lanes.items():
        road, connector = _ROAD_ID.match(lane_id), _CONNECTOR_ID.match(lane_id)
        if connector:
            boxes.setdefault(connector.group(1), []).extend(bounds[lane_id])
        elif road:
            if not lane.right_neighbours:
                kerbs.setdefault(road.group(1), []).append(bounds[lane_id][1])
        else:
            raise ValueError(f"lane {lane_id!r}: neither a town road nor a connector id")
    rings = []
    for road, sides in kerbs.items():
        if len(sides) != 2:
            raise ValueError(f"road {road!r}: expected two directions, got {len(sides)}")
        rings.append(np.concatenate(sides))
    for points in boxes.values():
        low, high = np.concatenate(points).min(0), np.concatenate(points).max(0)
        rings.append(np.array([low, [high[0], low[1]], high, [low[0], high[1]]]))
    return {
        str(i): {"area_boundary": _points(ring), "id": i} for i, ring in enumerate(rings, start=1)
    }
