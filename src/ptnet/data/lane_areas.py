"""Lane areas and drivable areas as polygons, and distances of many points to them.

A lane's area is the polygon between its left and right boundaries (``Lane.left_boundary``
then ``Lane.right_boundary`` reversed). A lane without boundaries (the town, nuScenes, an AV2
segment whose boundary the converter dropped) gets the polygon of its centreline offset by
+/- half its width to either side, the default width where the map gives none
(:func:`lane_polygon`). Distances are 0 inside a polygon (even-odd rule) and the distance to
its nearest edge outside; many points are measured against many polygons in chunks of at most
:data:`AREA_EDGE_CHUNK` edges and :data:`AREA_POINT_CHUNK` points, so memory stays bounded.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ptnet.data.scenario import Lane

DEFAULT_LANE_WIDTH = 3.5
"""Metres; the width of a lane area where the map gives neither boundaries nor a width
(``SampleConfig.default_lane_width`` by default)."""
AREA_EDGE_CHUNK = 4096
"""Polygon edges measured at once."""
AREA_POINT_CHUNK = 256
"""Points measured at once."""


def offset_polyline(polyline: np.ndarray, offset: float) -> np.ndarray:
    """``[P, 2]`` the polyline ``[P, 2]`` moved ``offset`` metres to its left (negative: right)
    along the vertex normals (the mean of the adjacent segments' unit normals)."""
    step = np.diff(polyline, axis=0)
    step = step / np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-9)
    tangent = np.concatenate([step[:1], step[:-1] + step[1:], step[-1:]])
    tangent = tangent / np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
    return polyline + offset * normal


def lane_polygon(lane: Lane, default_width: float) -> np.ndarray:
    """``[N, 2]`` the area of ``lane`` (metres): between its boundaries where it has them,
    else its centreline offset by +/- ``lane.width / 2`` (``default_width`` where None)."""
    if lane.left_boundary is not None and lane.right_boundary is not None:
        left, right = lane.left_boundary, lane.right_boundary
    else:
        half = 0.5 * (default_width if lane.width is None else lane.width)
        centerline = np.asarray(lane.centerline, dtype=np.float64)
        left, right = offset_polyline(centerline, half), offset_polyline(centerline, -half)
    return np.concatenate([np.asarray(left, float), np.asarray(right, float)[::-1]])


class Areas:
    """Polygons ``[N_m, 2]`` (closed implicitly: the last point connects to the first) as one
    edge list."""

    def __init__(self, polygons: list[np.ndarray]) -> None:
        self.count = len(polygons)
        sizes = np.array([len(p) for p in polygons], dtype=int)
        self.edge_offset = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        if not polygons:
            self.edge_start = self.edge_end = self.box_low = self.box_high = np.zeros((0, 2))
            return
        self.edge_start = np.concatenate(polygons)
        following = np.arange(1, len(self.edge_start) + 1)
        following[self.edge_offset[1:] - 1] = self.edge_offset[:-1]  # the last point closes
        self.edge_end = self.edge_start[following]
        self.box_low = np.minimum.reduceat(self.edge_start, self.edge_offset[:-1])
        self.box_high = np.maximum.reduceat(self.edge_start, self.edge_offset[:-1])

    def near_boxes(self, low: np.ndarray, high: np.ndarray, margin: float) -> np.ndarray:
        """Indices of the polygons whose bounding box, grown by ``margin`` metres, overlaps
        the box ``low``-``high`` ``[2]``."""
        overlaps = (self.box_low - margin <= high) & (self.box_high + margin >= low)
        return np.flatnonzero(overlaps.all(-1))

    def distances(self, points: np.ndarray, polygons: np.ndarray) -> np.ndarray:
        """``[Q, M]`` distance (metres, 0 inside) of ``points`` ``[Q, 2]`` to each of the
        ``polygons`` ``[M]`` (indices)."""
        polygons = np.asarray(polygons, dtype=int)
        out = np.zeros((len(points), len(polygons)))
        for columns in self._groups(polygons):
            for rows in _chunks(len(points), AREA_POINT_CHUNK):
                out[rows, columns] = self._group_distances(points[rows], polygons[columns])
        return out

    def near_any(self, points: np.ndarray, margin: float) -> np.ndarray:
        """``[Q]`` True where a point of ``points`` ``[Q, 2]`` lies inside a polygon or within
        ``margin`` metres of one."""
        near = np.zeros(len(points), bool)
        if not len(points):
            return near
        polygons = self.near_boxes(points.min(0), points.max(0), margin)
        for columns in self._groups(polygons):
            group = polygons[columns]
            low = self.box_low[group].min(0) - margin
            high = self.box_high[group].max(0) + margin
            candidates = np.flatnonzero(~near & ((points >= low) & (points <= high)).all(-1))
            for rows in _chunks(len(candidates), AREA_POINT_CHUNK):
                found = (self._group_distances(points[candidates[rows]], group) <= margin).any(1)
                near[candidates[rows]] |= found
        return near

    def _groups(self, polygons: np.ndarray) -> Iterator[slice]:
        """Consecutive runs of ``polygons`` (indices) of at most :data:`AREA_EDGE_CHUNK` edges
        each (a larger polygon alone)."""
        sizes = self.edge_offset[polygons + 1] - self.edge_offset[polygons]
        start, total = 0, 0
        for k, size in enumerate(sizes):
            if total and total + size > AREA_EDGE_CHUNK:
                yield slice(start, k)
                start, total = k, 0
            total += size
        if start < len(polygons):
            yield slice(start, len(polygons))

    def _group_distances(self, points: np.ndarray, group: np.ndarray) -> np.ndarray:
        """``[Q, M]`` distance (0 inside) of ``points`` ``[Q, 2]`` to the ``group`` ``[M]``."""
        edges = np.concatenate([np.arange(*self.edge_offset[[m, m + 1]]) for m in group])
        sizes = self.edge_offset[group + 1] - self.edge_offset[group]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        a, b = self.edge_start[edges], self.edge_end[edges]
        d = b - a
        rel = points[:, None] - a[None]  # [Q, S, 2]
        length2 = np.maximum(np.einsum("sk,sk->s", d, d), 1e-12)
        t = np.clip(np.einsum("qsk,sk->qs", rel, d) / length2, 0.0, 1.0)
        gap = np.linalg.norm(rel - t[..., None] * d, axis=-1)
        px, py = points[:, None, 0], points[:, None, 1]
        straddles = (a[None, :, 1] > py) != (b[None, :, 1] > py)
        dy = np.where(np.abs(d[:, 1]) > 1e-12, d[:, 1], 1e-12)
        crossing = straddles & (px < a[None, :, 0] + (py - a[None, :, 1]) * d[:, 0] / dy)
        inside = np.add.reduceat(crossing.astype(np.int64), starts, axis=1) % 2 == 1
        return np.where(inside, 0.0, np.minimum.reduceat(gap, starts, axis=1))


def _chunks(count: int, size: int) -> Iterator[slice]:
    for start in range(0, count, size):
        yield slice(start, start + size)
