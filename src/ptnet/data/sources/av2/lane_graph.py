"""The lane graph of an AV2 vector map (``log_map_archive_*.json``, shipped by both AV2 datasets).

* Lanes are the lane segments whose ``lane_type`` is in ``lane_types`` (default vehicle and bus
  lanes; bike lanes would offer cars goal paths along the kerb). The centerline is the xy part of
  ``ArgoverseStaticMap.get_lane_segment_centerline`` (the midpoint ladder of the left and right
  boundaries, 10 points; computed for the whole map at once, to av2's bits, by
  :mod:`ptnet.data.sources.av2.centerline`), so both datasets get the same centerlines.
  Segments whose centerline has fewer than 2 distinct points (or a non-finite one, or none)
  are dropped.
* The lane width (:attr:`~ptnet.data.scenario.Lane.width`) is :func:`boundary_width`: the mean
  distance between the left and right boundaries, measured perpendicular to the opposite
  boundary from 10 points spread evenly along each boundary (both ways, averaged; every lane of
  the map at once, :mod:`ptnet.data.sources.av2.lane_width`). A segment whose boundaries give
  none (a boundary of fewer than 2 distinct points, as at a cul-de-sac, or a non-finite one)
  keeps ``width`` None, reported as a repair.
* The boundaries themselves become :attr:`~ptnet.data.scenario.Lane.left_boundary` /
  ``right_boundary`` (xy, metres), the lane's area. A segment with a boundary of fewer than 2
  distinct points or a non-finite one keeps neither, reported as a repair
  (``degenerate_boundary``); its area is then its centreline offset by half its width.
* :func:`drivable_areas_from_map` reads the map's drivable areas (xy polygons); one with fewer
  than 3 distinct points or a non-finite one is dropped, reported as a repair.
* Successors and predecessors come from the map. AV2 local maps reference lanes outside the
  archive; such ids (and ids of dropped segments) are removed, since the lane contract allows
  known ids only. Dropped segments and removed ids are reported as repairs
  (:class:`~ptnet.data.scenario.Repair`) naming the archive and the segments, which the
  preprocessing summary counts and names (links to segments of other lane types are left out
  silently: they are known, only not wanted).
* AV2 neighbours may run in the opposite direction (across the centre line); the contract's
  neighbours are same-direction lanes, so a neighbour is kept only where its start-to-end chord
  points the same way (positive dot product) as the lane's.
* AV2 maps carry no speed limits (``speed_limit`` is None) and no stop signs or stop lines
  (``traffic_controls`` is empty).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ptnet.data.scenario import (
    DEGENERATE_BOUNDARY,
    DEGENERATE_DRIVABLE_AREA,
    DEGENERATE_LANE,
    UNKNOWN_LANE_LINK,
    UNKNOWN_LANE_WIDTH,
    Lane,
    Repair,
    distinct_points,
    listed,
    repairs_made,
    usable_polylines,
)
from ptnet.data.sources.av2.centerline import ladder_centerlines
from ptnet.data.sources.av2.lane_width import boundary_widths


def boundary_width(left: np.ndarray, right: np.ndarray) -> float | None:
    """Mean width (metres) of one lane between its ``left`` and ``right`` boundaries ``[N, 2+]``
    (:func:`~ptnet.data.sources.av2.lane_width.boundary_widths`)."""
    return boundary_widths([(left, right)])[0]


def lanes_from_map(
    static_map: Any, lane_types: tuple[str, ...], map_file: str | Path = "map"
) -> tuple[dict[str, Lane], tuple[Repair, ...]]:
    """The lane graph of an ``av2.map.map_api.ArgoverseStaticMap`` (rules in the module doc).

    Args:
        static_map: the map.
        lane_types: AV2 lane types that become lanes.
        map_file: the archive the map was read from, named in the repairs.

    Returns:
        lane id (the segment id as a string) -> :class:`Lane`, centerlines ``[10, 2]`` metres in
        the map's city frame; and the repairs: dropped degenerate segments, removed links to ids
        that are no segment of the archive or a dropped one, segments without a width (at most
        one repair of each kind).
    """
    all_segments = static_map.vector_lane_segments
    segments = {sid: seg for sid, seg in all_segments.items() if seg.lane_type.value in lane_types}
    sides = {
        sid: (_points(seg.left_lane_boundary.waypoints), _points(seg.right_lane_boundary.waypoints))
        for sid, seg in segments.items()
    }
    centerlines, degenerate = _segment_centerlines(static_map, sides)
    chords = {sid: c[-1] - c[0] for sid, c in centerlines.items()}
    widths = dict(
        zip(centerlines, boundary_widths([sides[sid] for sid in centerlines]), strict=True)
    )
    usable = iter(usable_polylines([side for sid in centerlines for side in sides[sid]]))
    boundaries = {sid: _both_or_neither(next(usable), next(usable)) for sid in centerlines}
    unknown: list[str] = []

    def known(sid: int, name: str, others: list[int | None]) -> list[int]:
        """``others`` that are kept lanes; ids of no segment or of dropped ones are noted."""
        for other in others:
            if other is not None and (other not in all_segments or other in degenerate):
                unknown.append(f"{sid}.{name} -> {other}")
        return [other for other in others if other in centerlines]

    def same_direction(sid: int, name: str, other: int | None) -> tuple[str, ...]:
        if known(sid, name, [other]) and float(chords[sid] @ chords[other]) > 0:
            return (str(other),)
        return ()

    lanes = {
        str(sid): Lane(
            id=str(sid),
            centerline=centerline,
            successors=tuple(str(s) for s in known(sid, "successors", segments[sid].successors)),
            predecessors=tuple(
                str(p) for p in known(sid, "predecessors", segments[sid].predecessors)
            ),
            left_neighbours=same_direction(sid, "left_neighbor_id", segments[sid].left_neighbor_id),
            right_neighbours=same_direction(
                sid, "right_neighbor_id", segments[sid].right_neighbor_id
            ),
            in_intersection=bool(segments[sid].is_intersection),
            width=widths[sid],
            left_boundary=boundaries[sid][0],
            right_boundary=boundaries[sid][1],
        )
        for sid, centerline in centerlines.items()
    }
    no_width = sorted(str(sid) for sid, width in widths.items() if width is None)
    no_boundary = sorted(str(sid) for sid, pair in boundaries.items() if pair[0] is None)
    return lanes, _map_repairs(map_file, degenerate, unknown, no_width, no_boundary)


def _both_or_neither(
    left: np.ndarray | None, right: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
    """A segment's usable xy boundaries ``[N, 2]`` (metres), or ``(None, None)`` where either
    is not a polyline of 2 distinct finite points."""
    return (None, None) if left is None or right is None else (left, right)


def drivable_areas_from_map(
    static_map: Any, map_file: str | Path = "map"
) -> tuple[tuple[np.ndarray, ...], tuple[Repair, ...]]:
    """The drivable-area polygons ``[N, 2]`` (xy, metres) of an
    ``av2.map.map_api.ArgoverseStaticMap``, and a repair naming those dropped (fewer than 3
    distinct points, or a non-finite one)."""
    areas, dropped = [], []
    found = static_map.vector_drivable_areas
    polygons = usable_polylines([_points(area.area_boundary) for area in found.values()], 3)
    for area_id, polygon in zip(found, polygons, strict=True):
        if polygon is None:
            dropped.append(str(area_id))
        else:
            areas.append(polygon)
    repair = Repair(
        DEGENERATE_DRIVABLE_AREA,
        len(dropped),
        f"{map_file}: drivable_areas [{listed(dropped)}]: field area_boundary gives fewer "
        "than 3 distinct points or a non-finite one; areas dropped",
    )
    return tuple(areas), repairs_made(repair)


def _points(points: list[Any]) -> np.ndarray:
    """``[N, 3]`` the av2 ``Point`` s ``points`` (a ``Polyline`` 's waypoints, a drivable
    area's boundary), the values of av2's ``xyz`` (which stacks one array per point) read in
    one go; ``[0, 3]`` for none."""
    return np.array([(point.x, point.y, point.z) for point in points]).reshape(-1, 3)


def _segment_centerlines(
    static_map: Any, sides: dict[int, tuple[np.ndarray, np.ndarray]]
) -> tuple[dict[int, np.ndarray], set[int]]:
    """The xy centerline ``[10, 2]`` (metres; av2's, :mod:`ptnet.data.sources.av2.centerline`)
    of each segment of ``sides`` (id -> its left and right boundary points) that has at least
    2 distinct finite points, and the ids of the other (degenerate) segments."""
    ids = list(sides)
    ladders, left_to_av2 = ladder_centerlines(list(sides.values()))
    for k in left_to_av2:
        try:
            ladders[k] = static_map.get_lane_segment_centerline(ids[k])
        except (ValueError, IndexError):  # av2 fails on a boundary without points
            ladders[k] = np.zeros((0, 2))
    xy = [np.asarray(ladders[k], float)[:, :2] for k in range(len(ids))]
    distinct = distinct_points(xy)
    centerlines = {sid: xy[k] for k, sid in enumerate(ids) if distinct[k] >= 2}
    return centerlines, {sid for k, sid in enumerate(ids) if distinct[k] < 2}


def _map_repairs(
    map_file: str | Path,
    degenerate: set[int],
    unknown: list[str],
    no_width: list[str],
    no_boundary: list[str],
) -> tuple[Repair, ...]:
    """One repair of each kind that occurred: the ``degenerate`` segments dropped, the
    ``unknown`` links (``"<id>.<field> -> <other>"``) removed, the segments with ``no_width``
    and those whose boundaries were dropped (``no_boundary``)."""
    return repairs_made(
        Repair(
            DEGENERATE_LANE,
            len(degenerate),
            f"{map_file}: lane_segments [{listed([str(d) for d in sorted(degenerate)])}]: "
            "fields left_lane_boundary/right_lane_boundary give a centerline of fewer than "
            "2 distinct points; segments dropped",
        ),
        Repair(
            UNKNOWN_LANE_LINK,
            len(unknown),
            f"{map_file}: lane_segments: {len(unknown)} link(s) to no lane segment of the "
            f"archive (or a dropped one), removed: {listed(unknown)}",
        ),
        Repair(
            UNKNOWN_LANE_WIDTH,
            len(no_width),
            f"{map_file}: lane_segments [{listed(no_width)}]: fields "
            "left_lane_boundary/right_lane_boundary give no lane width (a boundary of fewer "
            "than 2 distinct points, or a non-finite one); width left unknown",
        ),
        Repair(
            DEGENERATE_BOUNDARY,
            len(no_boundary),
            f"{map_file}: lane_segments [{listed(no_boundary)}]: fields "
            "left_lane_boundary/right_lane_boundary: a boundary of fewer than 2 distinct "
            "points or a non-finite one; boundaries dropped (the lane's area is its "
            "centreline offset by half its width)",
        ),
    )
