"""The lane graph and stop controls of a nuScenes map expansion, prepared once per map and
process, and the part of it around a scene's agents (the rules are in
:mod:`ptnet.data.sources.nuscenes.source`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ptnet.data.scenario import (
    DEGENERATE_LANE,
    MIN_DISTINCT_POINT_SPACING,
    STOP_LINE,
    STOP_SIGN,
    UNKNOWN_LANE_LINK,
    UNKNOWN_LANE_WIDTH,
    Lane,
    Repair,
    TrafficControl,
    listed,
    repairs_made,
)
from ptnet.data.sources.nuscenes.devkit import MAP_FOLDER, import_devkit, reading

STOP_LINE_TYPES = ("STOP_SIGN", "TRAFFIC_LIGHT", "YIELD", "PED_CROSSING", "TURN_STOP")
"""The map expansion's ``stop_line_type`` values."""

DEFAULT_STOP_LINE_TYPES = ("STOP_SIGN", "TRAFFIC_LIGHT")


@dataclass(frozen=True)
class MapGraph:
    """The lanes and stop controls of one map expansion, prepared once.

    Attributes:
        lane_ids: lane and lane connector tokens with a usable centerline.
        centerlines: ``[P, 2]`` per lane, metres.
        connectors: the lane connector tokens (lanes inside an intersection).
        successors / predecessors: per lane, connected tokens (all lanes of the map).
        widths: per lane, its mean width in metres (:func:`polygon_width`), None where unknown.
        boxes: ``[L, 4]`` centerline bounds ``(x_min, y_min, x_max, y_max)``.
        controls: ``(lane id, kind, position [2])`` per stop line crossing a centerline.
        repairs: lanes and connections dropped from the map file.
    """

    lane_ids: list[str]
    centerlines: list[np.ndarray]
    connectors: frozenset[str]
    successors: list[tuple[str, ...]]
    predecessors: list[tuple[str, ...]]
    widths: list[float | None]
    boxes: np.ndarray
    controls: list[tuple[str, str, np.ndarray]]
    repairs: tuple[Repair, ...] = ()

    def scene(
        self, points: np.ndarray, radius: float
    ) -> tuple[dict[str, Lane], list[TrafficControl]]:
        """Lanes with a centerline point within ``radius`` (m) of any of ``points`` ``[A, 2]``,
        their connections among themselves, and the stop controls on them."""
        gap = np.maximum(
            np.maximum(
                self.boxes[None, :, :2] - points[:, None], points[:, None] - self.boxes[None, :, 2:]
            ),
            0.0,
        )
        candidates = np.flatnonzero(np.linalg.norm(gap, axis=-1).min(axis=0) <= radius)
        kept = [
            k
            for k in candidates
            if np.linalg.norm(self.centerlines[k][:, None] - points[None], axis=-1).min() <= radius
        ]
        ids = {self.lane_ids[k] for k in kept}
        lanes = {
            self.lane_ids[k]: Lane(
                id=self.lane_ids[k],
                centerline=self.centerlines[k],
                successors=tuple(t for t in self.successors[k] if t in ids),
                predecessors=tuple(t for t in self.predecessors[k] if t in ids),
                in_intersection=self.lane_ids[k] in self.connectors,
                width=self.widths[k],
            )
            for k in kept
        }
        controls = [
            TrafficControl(kind, position, lane_id)
            for lane_id, kind, position in self.controls
            if lane_id in ids
        ]
        return lanes, controls


def _centerline(poses: list[tuple[float, float, float]]) -> np.ndarray:
    """``[P, 2]`` read-only points (metres) of discretised ``(x, y, yaw)`` poses, consecutive
    duplicates (where arcline paths meet) removed. Read-only: every scenario of the process
    shares them."""
    points = np.asarray(poses, dtype=float).reshape(-1, 3)[:, :2]
    if len(points):
        steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        points = points[np.concatenate([[True], steps > MIN_DISTINCT_POINT_SPACING])]
    points.setflags(write=False)
    return points


def _crossing(line: Any, polygon: Any) -> np.ndarray | None:
    """Middle ``[2]`` of the first part of ``line`` inside ``polygon`` (shapely), or None."""
    inside = line.intersection(polygon)
    if inside.is_empty:
        return None
    parts = getattr(inside, "geoms", [inside])
    middles = [p.interpolate(0.5, normalized=True) if p.length > 0 else p.centroid for p in parts]
    first = min(middles, key=line.project)
    position = np.array([first.x, first.y])
    position.setflags(write=False)
    return position


def polygon_width(polygon: Any, centerline: np.ndarray) -> float | None:
    """Mean width (metres) of a lane: the area of its ``polygon`` (shapely) over the length of
    its ``centerline`` ``[P, 2]``; None for a missing, invalid or empty polygon."""
    length = float(np.linalg.norm(np.diff(centerline, axis=0), axis=1).sum())
    if polygon is None or not polygon.is_valid or polygon.is_empty or length <= 0:
        return None
    width = float(polygon.area) / length
    return width if np.isfinite(width) and width > 0 else None


def _lane_polygon(nmap: Any, record: dict) -> Any:
    """The shapely polygon of a lane or lane connector record, None where it has none."""
    try:
        return nmap.extract_polygon(record["polygon_token"])
    except (KeyError, IndexError, ValueError):
        return None


@functools.lru_cache(maxsize=4)
def load_map_graph(
    root: str, location: str, resolution: float, stop_line_types: tuple[str, ...]
) -> MapGraph:
    """The prepared lane graph of ``root/maps/expansion/<location>.json``."""
    devkit = import_devkit()
    nmap = devkit.NuScenesMap(dataroot=root, map_name=location)
    lane_ids, centerlines, successors, predecessors, degenerate = [], [], [], [], []
    widths: list[float | None] = []
    with reading("lane / lane_connector / arcline_path_3 / connectivity / polygon"):
        for record in nmap.lane + nmap.lane_connector:
            token = record["token"]
            paths = nmap.arcline_path_3.get(token)
            centerline = _centerline(devkit.discretize_lane(paths, resolution)) if paths else None
            if centerline is None or len(centerline) < 2:
                degenerate.append(token)
                continue
            lane_ids.append(token)
            centerlines.append(centerline)
            widths.append(polygon_width(_lane_polygon(nmap, record), centerline))
            connections = nmap.connectivity.get(token, {"outgoing": [], "incoming": []})
            successors.append(tuple(connections["outgoing"]))
            predecessors.append(tuple(connections["incoming"]))
    boxes = np.array([[*c.min(axis=0), *c.max(axis=0)] for c in centerlines]).reshape(-1, 4)
    controls = _stop_controls(nmap, devkit, stop_line_types, lane_ids, centerlines, boxes)
    map_file = Path(root, MAP_FOLDER, f"{location}.json")
    known = set(lane_ids)
    unknown = [
        f"{token}.{name} -> {other}"
        for name, links in (("outgoing", successors), ("incoming", predecessors))
        for token, others in zip(lane_ids, links, strict=True)
        for other in others
        if other not in known
    ]
    no_width = [token for token, width in zip(lane_ids, widths, strict=True) if width is None]
    repairs = _map_repairs(map_file, degenerate, unknown, no_width)
    connectors = frozenset(record["token"] for record in nmap.lane_connector)
    return MapGraph(
        lane_ids,
        centerlines,
        connectors,
        successors,
        predecessors,
        widths,
        boxes,
        controls,
        repairs,
    )


def _stop_controls(
    nmap: Any,
    devkit: SimpleNamespace,
    stop_line_types: tuple[str, ...],
    lane_ids: list[str],
    centerlines: list[np.ndarray],
    boxes: np.ndarray,
) -> list[tuple[str, str, np.ndarray]]:
    """``(lane id, kind, position [2])`` per stop line of ``nmap`` (a ``NuScenesMap``) whose type
    is in ``stop_line_types`` and per centerline ``[P, 2]`` crossing it, tried where the line's
    bounds overlap the centerline's ``boxes`` ``[L, 4]``; a STOP_SIGN line is a
    :data:`~ptnet.data.scenario.STOP_SIGN`, the others a :data:`~ptnet.data.scenario.STOP_LINE`."""
    controls = []
    with reading("stop_line"):
        for record in nmap.stop_line:
            if record["stop_line_type"] not in stop_line_types:
                continue
            kind = STOP_SIGN if record["stop_line_type"] == "STOP_SIGN" else STOP_LINE
            polygon = nmap.extract_polygon(record["polygon_token"])
            x_min, y_min, x_max, y_max = polygon.bounds
            near = np.flatnonzero(
                (boxes[:, 0] <= x_max)
                & (boxes[:, 2] >= x_min)
                & (boxes[:, 1] <= y_max)
                & (boxes[:, 3] >= y_min)
            )
            for k in near:
                position = _crossing(devkit.LineString(centerlines[k]), polygon)
                if position is not None:
                    controls.append((lane_ids[k], kind, position))
    return controls


def _map_repairs(
    map_file: Path, degenerate: list[str], unknown: list[str], no_width: list[str]
) -> tuple[Repair, ...]:
    """One repair of each kind that occurred: the ``degenerate`` lanes dropped, the ``unknown``
    links (``"<token>.<outgoing|incoming> -> <other>"``) removed, the lanes with ``no_width``."""
    return repairs_made(
        Repair(
            DEGENERATE_LANE,
            len(degenerate),
            f"{map_file}: lane/lane_connector [{listed(degenerate)}]: field arcline_path_3 "
            "gives no centerline of 2 distinct points; lanes dropped",
        ),
        Repair(
            UNKNOWN_LANE_LINK,
            len(unknown),
            f"{map_file}: connectivity: {len(unknown)} link(s) to no usable lane, removed: "
            + listed(unknown),
        ),
        Repair(
            UNKNOWN_LANE_WIDTH,
            len(no_width),
            f"{map_file}: lane/lane_connector [{listed(no_width)}]: field polygon_token "
            "gives no valid polygon of positive area; width left unknown",
        ),
    )
