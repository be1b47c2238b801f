"""The synthetic town as an Argoverse 2 motion-forecasting dataset.

``python -m ptnet.data.sources.synthetic.export_av2 out=<dir> scenarios=N [seed=S] [val=0.1]
[test=0.1] [withhold_test_futures=true] [workers=1] [chunk_logs=32] [KEY=VALUE ...]``; every
other ``KEY=VALUE`` sets a :class:`SyntheticTownConfig` field (ranges as ``low,high``), except
``num_logs`` (as many logs as ``N`` scenarios need) and ``history_steps`` / ``future_steps`` /
``dt`` (fixed by AV2).

The logs are generated ``chunk_logs`` (default :data:`CHUNK_LOGS`) at a time and the chunk's
windows written before the next one, so memory does not grow with ``N`` (about 0.35 GB per
process for the default town). ``workers=W`` spreads the chunks over ``W`` spawned processes:
each generates a chunk, this process assigns the chunks' logs to the splits in log order, the
worker writes its chunk and takes the next; a worker's error fails the export. The files do not
depend on ``workers`` or ``chunk_logs``.

Layout (``out`` must be new or empty):

* ``<out>/{train,val,test}/<scenario_id>/scenario_<scenario_id>.parquet`` (the bytes av2's
  ``serialize_argoverse_scenario_parquet`` writes, see :func:`scenario_frame`) and
  ``log_map_archive_<scenario_id>.json`` (the AV2 map schema), readable by
  :class:`~ptnet.data.sources.av2.motion.Av2MotionSource` (``data=av2``);
* with ``withhold_test_futures=true`` (default) the test parquets hold the 50 observed steps
  only (like the AV2 test download) and ``<out>/test_full/`` holds the same scenarios with all
  110 steps in the same layout (a split folder a scorer can read); with ``false`` ``test/``
  holds all 110 steps and there is no ``test_full/``;
* ``<out>/town_export.json``: the seed, the town configuration (``num_logs``: ``ceil(N / windows
  per log) + 3`` doubled until the splits are full, the logs the exporter once generated at
  once), each scenario's split, log, town and window, and the lane id mapping (town lane id ->
  its AV2 segment ids, per town).

Scenarios: the town of :func:`generate_scenarios` with AV2's grid (10 Hz, 110 steps, the first 50
observed, ``current_index`` 49; history steps carry the town's tracker noise) in windows every
``window_stride`` seconds (default :data:`WINDOW_STRIDE`, disjoint windows) of ``log_duration``
logs. Scenario ``f"town{t}-s{seed}-log{l:04d}-step{start:03d}"`` is the window of log ``l`` (town
``t = l % towns``) starting at recording step ``start``; timestamps are ``(start + k) * 1e8`` ns
on the log's clock, ``city_name`` :data:`CITY_NAME`, ``map_id`` the town, ``slice_id``
``f"s{seed}-log{l:04d}"``. Splits are by log: logs go in order to the split furthest below its
share of ``N`` (``round(val N)`` val, ``round(test N)`` test, the rest train), a log's windows
all to one split (the last log of a split may give only some); so no log is in two splits.

Tracks keep the town's ids, positions (rear-axle midpoints, not box centres as in AV2), headings
and velocities; every town vehicle is :class:`ObjectType` VEHICLE. There is no AV track: the
town has no recording vehicle. Categories (the av2 package gives the meaning, no numbers; the
thresholds follow the real sample beside the repo):

* FOCAL_TRACK: one per scenario, drawn with ``default_rng([seed, l, start])`` among the vehicles
  valid at all 110 steps that move at least :data:`FOCAL_MIN_TRAVEL` from their current position
  in the future; a window without one is not exported.
* TRACK_FRAGMENT: a track valid at fewer than all 110 steps (in the sample every such track,
  up to 98 steps, is a fragment). The town's tracks are valid throughout, so none arise.
* SCORED_TRACK: any other track within :data:`SCORED_RADIUS` of the focal at every step (AV2:
  "relevant to the AV"; in the sample the scored track is the one fully observed track within
  30 m of the AV at every step; the town has no AV, so the focal stands in); UNSCORED_TRACK: the
  rest.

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

Not exported: the town's stop signs (AV2 maps have none; the drivers still stop at them), speed
limits, lane kinds and conflicts, vehicle sizes, and the noise-free history.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import re
import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, fields, replace
from difflib import get_close_matches
from functools import partial
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, get_type_hints

import numpy as np

from ptnet.data.scenario import VEHICLE, Lane, Scenario
from ptnet.data.sources.av2.common import AV2_DT, import_av2
from ptnet.data.sources.av2.motion import MOTION_CURRENT_INDEX
from ptnet.data.sources.synthetic.config import SyntheticTownConfig, parse_value
from ptnet.data.sources.synthetic.generate import generate_scenarios
from ptnet.data.sources.synthetic.town import polyline_normals

schema = import_av2("datasets.motion_forecasting.data_schema")
serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
constants = import_av2("datasets.motion_forecasting.constants")
interpolate = import_av2("geometry.interpolate")

SCENARIO_STEPS = constants.AV2_SCENARIO_TOTAL_TIMESTEPS
OBSERVED_STEPS = constants.AV2_SCENARIO_OBS_TIMESTEPS
STEP_NS = 100_000_000
"""Nanoseconds per 0.1 s step."""
WINDOW_STRIDE = 11.0
"""Default seconds between window starts: disjoint 11 s scenarios (2 per 30 s log)."""
FOCAL_MIN_TRAVEL = 1.0
"""Metres a focal candidate must get from its current position in the future (the rule of
:func:`~ptnet.data.sources.synthetic.generate.moving_vehicle_samples`)."""
SCORED_RADIUS = 30.0
"""Metres from the focal a scored track stays within at every step."""
SEGMENT_TOLERANCE = 0.008
"""Metres av2's recomputed centreline of a segment may lie from the town's, either way."""
COORDINATE_DECIMALS = 3
"""Map coordinates are rounded to this many decimals (millimetres)."""
LANE_ID_BASE = 1000
"""Segment ids are ``LANE_ID_BASE * (lane index + 1) + segment index``."""
CITY_NAME = "ptnet_town"
OBJECT_TYPES = {member.value: member for member in schema.ObjectType}
"""av2 ``ObjectType`` by track type; the town's ``"vehicle"`` is VEHICLE."""
SPLITS = ("train", "val", "test")
FULL_TEST = "test_full"
MANIFEST = "town_export.json"
FIXED_FIELDS = ("num_logs", "history_steps", "future_steps", "dt")
"""Town fields the exporter sets itself."""

_ROAD_ID = re.compile(r"([hv]\d+\.\d+)[ewns]\d+$")
_CONNECTOR_ID = re.compile(r"(x\d+\.\d+):")


def av2_town_config(config: SyntheticTownConfig, num_logs: int) -> SyntheticTownConfig:
    """``config`` with ``num_logs`` logs on AV2's grid: 49 history steps, 60 future steps.

    Raises:
        ValueError: if ``config.dt`` is not AV2's 0.1 s.
    """
    if abs(config.dt - AV2_DT) > 1e-9:
        raise ValueError(f"dt: AV2 scenarios are at {AV2_DT} s per step, got {config.dt}")
    return replace(
        config,
        num_logs=num_logs,
        history_steps=MOTION_CURRENT_INDEX,
        future_steps=SCENARIO_STEPS - 1 - MOTION_CURRENT_INDEX,
    )


def focal_candidates(
    position: np.ndarray, valid: np.ndarray, vehicle: np.ndarray, current: int
) -> np.ndarray:
    """``[N]`` True for vehicles valid at all ``T`` steps that get at least
    :data:`FOCAL_MIN_TRAVEL` metres from their position at step ``current`` after it.

    Args:
        position: ``[N, T, 2]`` metres.
        valid: ``[N, T]`` bool.
        vehicle: ``[N]`` bool, True for vehicles.
        current: index of the current step.
    """
    travel = np.linalg.norm(position[:, current:] - position[:, current : current + 1], axis=-1)
    return vehicle & valid.all(axis=1) & (travel.max(axis=1) >= FOCAL_MIN_TRAVEL)


def track_categories(position: np.ndarray, valid: np.ndarray, focal: int) -> list[Any]:
    """AV2 ``TrackCategory`` of each of ``N`` tracks by the rules of the module docstring.

    Args:
        position: ``[N, T, 2]`` metres.
        valid: ``[N, T]`` bool.
        focal: index of the focal track.
    """
    category = schema.TrackCategory
    full = valid.all(axis=1)
    gap = np.linalg.norm(position - position[focal], axis=-1)  # [N, T]
    near = np.where(valid & valid[focal], gap, 0.0).max(axis=1) <= SCORED_RADIUS
    return [
        category.FOCAL_TRACK
        if i == focal
        else category.TRACK_FRAGMENT
        if not full[i]
        else category.SCORED_TRACK
        if near[i]
        else category.UNSCORED_TRACK
        for i in range(len(valid))
    ]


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


def scenario_frame(
    scenario: Scenario,
    scenario_id: str,
    categories: Sequence[Any],
    start: int,
    steps: int,
    map_id: int,
    slice_id: str,
) -> Any:
    """The ``pandas.DataFrame`` that av2's ``serialize_argoverse_scenario_parquet`` writes for
    the first ``steps`` steps of a town ``scenario``: a row per track and valid step, track by
    track, with av2's columns and dtypes (so the parquet bytes are av2's), built column-wise (av2
    builds a DataFrame per track: a 110-step scenario takes 85 ms to write that way, 6 ms so).
    The timestamps are float64 ns (av2's loader gives ``timestamps_ns`` as floats) and
    ``map_id`` is uint64, as in AV2's own parquets.

    Args:
        scenario: a town scenario on AV2's grid (110 steps).
        scenario_id: the AV2 scenario id.
        categories: ``TrackCategory`` of each of ``scenario.tracks``, one FOCAL_TRACK.
        start: recording step of the log at the scenario's first step (timestamps).
        steps: 110, or 50 to withhold the future; tracks with no valid step among them are left
            out.
        map_id / slice_id: AV2's bookkeeping fields (the town, the log).

    Raises:
        ValueError: if a track's type is none of av2's ``ObjectType`` values.
    """
    import pandas as pd  # av2's dependency: imported here, after av2, to keep its install hint

    tracks = scenario.tracks
    for track in tracks:
        if track.type not in OBJECT_TYPES:
            raise ValueError(
                f"scenario {scenario.id!r}: track {track.id!r}: type {track.type!r} is none of "
                f"av2's ObjectType values {sorted(OBJECT_TYPES)}"
            )
    row_track, timestep = np.nonzero(np.stack([t.valid[:steps] for t in tracks]))  # [R] each
    position = np.stack([t.position for t in tracks], dtype=np.float64)[row_track, timestep]
    heading = np.stack([t.heading for t in tracks], dtype=np.float64)[row_track, timestep]
    velocity = np.stack([t.velocity for t in tracks], dtype=np.float64)[row_track, timestep]
    focal = list(categories).index(schema.TrackCategory.FOCAL_TRACK)
    return pd.DataFrame(
        {
            "observed": timestep < OBSERVED_STEPS,
            "track_id": np.array([t.id for t in tracks], dtype=object)[row_track],
            "object_type": np.array([OBJECT_TYPES[t.type].value for t in tracks], dtype=object)[
                row_track
            ],
            "object_category": np.array([c.value for c in categories], dtype=np.int64)[row_track],
            "timestep": timestep.astype(np.int64),
            "position_x": position[:, 0],
            "position_y": position[:, 1],
            "heading": heading,
            "velocity_x": velocity[:, 0],
            "velocity_y": velocity[:, 1],
            "scenario_id": scenario_id,
            "start_timestamp": float(start * STEP_NS),
            "end_timestamp": float((start + steps - 1) * STEP_NS),
            "num_timestamps": steps,
            "focal_track_id": tracks[focal].id,
            "city": CITY_NAME,
            "map_id": np.uint64(map_id),
            "slice_id": slice_id,
        }
    )


def split_targets(num_scenarios: int, val: float, test: float) -> dict[str, int]:
    """Scenarios per split: ``round(val N)`` val, ``round(test N)`` test, the rest train.

    Raises:
        ValueError: if the fractions are outside [0, 1) or leave no training scenario.
    """
    if num_scenarios < 1:
        raise ValueError(f"scenarios must be a positive integer, got {num_scenarios}")
    for name, fraction in (("val", val), ("test", test)):
        if not 0.0 <= fraction < 1.0:
            raise ValueError(f"{name} must be a fraction in [0, 1), got {fraction}")
    targets = {"val": round(val * num_scenarios), "test": round(test * num_scenarios)}
    targets["train"] = num_scenarios - targets["val"] - targets["test"]
    if targets["train"] < 1:
        raise ValueError(f"val={val} and test={test} leave no training scenario")
    return {split: targets[split] for split in SPLITS}


class _SplitFiller:
    """The greedy of :func:`assign_logs`, one log at a time."""

    def __init__(self, targets: dict[str, int]) -> None:
        self.targets = targets
        self.remaining = dict(targets)

    @property
    def full(self) -> bool:
        """True once every split has its scenarios."""
        return not any(self.remaining.values())

    def take(self, windows: int) -> tuple[str, int]:
        """Split and number of windows taken of the next log, which has ``windows`` usable."""
        open_splits = [s for s in SPLITS if self.remaining[s] > 0]
        if not open_splits or windows == 0:
            return "", 0
        split = max(open_splits, key=lambda s: self.remaining[s] / self.targets[s])
        take = min(windows, self.remaining[split])
        self.remaining[split] -= take
        return split, take


def assign_logs(windows: Sequence[int], targets: dict[str, int]) -> list[tuple[str, int]]:
    """Split and number of windows taken of each log, in order, until every split is full.

    Each log goes to the split with the largest remaining share (remaining / target, ties to
    the first of :data:`SPLITS`) and gives it ``min(windows, remaining)`` windows; logs after
    all splits are full get ``("", 0)``. Log ``l``'s share depends on logs ``0 .. l`` only, so
    the logs can be assigned chunk by chunk.

    Args:
        windows: usable windows of each log.
        targets: scenarios per split.
    """
    filler = _SplitFiller(targets)
    return [filler.take(count) for count in windows]


class _LogAssignment:
    """:func:`assign_logs` over the logs chunk by chunk, in order, as they are generated.

    ``first_logs`` is the number of logs the splits are expected to need (the exporter first
    generated that many and doubled it until the splits were full, which fixes the manifest's
    ``num_logs`` and the error for a town without focal vehicles).
    """

    def __init__(self, targets: dict[str, int], first_logs: int) -> None:
        self.filler = _SplitFiller(targets)
        self.first_logs = first_logs
        self.assigned_logs = 0
        self.first_logs_usable = False
        self.filling_log = -1

    @property
    def full(self) -> bool:
        """True once every split has its scenarios."""
        return self.filler.full

    def take(self, logs: range, windows: Sequence[int]) -> list[tuple[str, int]]:
        """Split and number of windows taken of each of ``logs`` (the next logs in order, with
        ``windows`` usable windows each), ``("", 0)`` once the splits are full.

        Raises:
            ValueError: once the first ``first_logs`` logs are assigned, if none of them has a
                window with a focal candidate.
        """
        taken = []
        for log, count in zip(logs, windows, strict=True):
            self.first_logs_usable |= log < self.first_logs and count > 0
            was_full = self.filler.full
            taken.append(self.filler.take(count))
            if self.filler.full and not was_full:
                self.filling_log = log
        self.assigned_logs = logs.stop
        if self.assigned_logs >= self.first_logs and not self.first_logs_usable:
            raise ValueError(
                f"no window of {self.first_logs} logs has a vehicle that moves to be focal"
            )
        return taken

    @property
    def num_logs(self) -> int:
        """``first_logs`` doubled until the log that filled the splits is among them (once
        :attr:`full`)."""
        num_logs = self.first_logs
        while num_logs <= self.filling_log:
            num_logs *= 2
        return num_logs


def _log_chunks(first_logs: int, chunk_logs: int) -> Iterator[range]:
    """Consecutive ranges of at most ``chunk_logs`` logs from log 0, one of them ending at
    ``first_logs`` (the logs the splits are expected to need)."""
    start = 0
    while True:
        stop = start + chunk_logs
        if start < first_logs < stop:
            stop = first_logs
        yield range(start, stop)
        start = stop


@dataclass(frozen=True)
class ExportedScenario:
    """Where one town window went.

    Attributes:
        scenario_id: the AV2 scenario id (and folder name).
        split: ``"train"``, ``"val"`` or ``"test"``.
        town_scenario_id: the id :func:`generate_scenarios` gives the window.
        log: log index; town: town index; start: first recording step of the window.
        focal_track_id: the focal track.
    """

    scenario_id: str
    split: str
    town_scenario_id: str
    log: int
    town: int
    start: int
    focal_track_id: str


SegmentIds = dict[int, dict[str, list[int]]]
"""Town index -> :attr:`TownMap.segment_ids`."""


class _ChunkWriter:
    """Generates a chunk of logs, chooses the focal of each window and writes the windows the
    splits take (one writer per process; it maps each town once, when it first writes it).

    Args:
        out: the export folder (split folders made).
        seed: seed of the town and of the focal draws.
        config: the town, before :func:`av2_town_config`.
        withhold_test_futures: as :func:`export_town`.
    """

    def __init__(
        self, out: Path, seed: int, config: SyntheticTownConfig, withhold_test_futures: bool
    ) -> None:
        self.out = out
        self.seed = seed
        self.config = config
        self.withhold_test_futures = withhold_test_futures
        self.maps: dict[int, tuple[TownMap, bytes]] = {}
        self.logs = range(0)
        self.usable: list[list[tuple[Scenario, int, int]]] = []

    def prepare(self, logs: range) -> list[int]:
        """Generate ``logs`` and keep each log's usable windows ``(scenario, start, focal
        index)``, those with a focal candidate; returns their number per log."""
        town_config = av2_town_config(self.config, logs.stop)
        starts = town_config.window_starts.tolist()
        self.logs = logs
        self.usable = [[] for _ in logs]
        for i, scenario in enumerate(generate_scenarios(town_config, self.seed, logs)):
            row, window = divmod(i, len(starts))  # log-major order, windows by start
            tracks = scenario.tracks
            candidates = np.flatnonzero(
                focal_candidates(
                    np.stack([t.position for t in tracks]),
                    np.stack([t.valid for t in tracks]),
                    np.array([t.type == VEHICLE for t in tracks]),
                    scenario.current_index,
                )
            )
            if len(candidates):
                rng = np.random.default_rng([self.seed, logs[row], starts[window]])
                self.usable[row].append((scenario, starts[window], int(rng.choice(candidates))))
        return [len(windows) for windows in self.usable]

    def _town_map(self, town: int, lanes: dict[str, Lane]) -> bytes:
        """The map archive of ``town`` as JSON bytes (built on first use)."""
        if town not in self.maps:
            built = town_map(lanes, self.config.lane_width)
            self.maps[town] = built, json.dumps(built.archive, separators=(",", ":")).encode()
        return self.maps[town][1]

    def write(self, taken: Sequence[tuple[str, int]]) -> tuple[list[ExportedScenario], SegmentIds]:
        """Write the first ``count`` usable windows of each prepared log to ``split`` (``taken``
        per log as :func:`assign_logs` gives it) and forget the chunk; returns what went where,
        in order, and the segment ids of the towns written."""
        exported = []
        for log, windows, (split, count) in zip(self.logs, self.usable, taken, strict=True):
            town = log % self.config.towns
            slice_id = f"s{self.seed}-log{log:04d}"
            for scenario, start, focal in windows[:count]:
                archive = self._town_map(town, scenario.lanes)
                scenario_id = f"town{town}-s{self.seed}-log{log:04d}-step{start:03d}"
                categories = track_categories(
                    np.stack([t.position for t in scenario.tracks]),
                    np.stack([t.valid for t in scenario.tracks]),
                    focal,
                )
                frame = partial(
                    scenario_frame, scenario, scenario_id, categories, start, map_id=town
                )
                full = frame(SCENARIO_STEPS, slice_id=slice_id)
                if split == "test" and self.withhold_test_futures:
                    _write(self.out / FULL_TEST / scenario_id, scenario_id, full, archive)
                    observed = frame(OBSERVED_STEPS, slice_id=slice_id)
                    _write(self.out / split / scenario_id, scenario_id, observed, archive)
                else:
                    _write(self.out / split / scenario_id, scenario_id, full, archive)
                exported.append(
                    ExportedScenario(
                        scenario_id, split, scenario.id, log, town, start, scenario.tracks[focal].id
                    )
                )
        self.logs, self.usable = range(0), []
        towns = {e.town for e in exported}
        return exported, {town: self.maps[town][0].segment_ids for town in sorted(towns)}


def _write(folder: Path, scenario_id: str, frame: Any, archive: bytes) -> None:
    """The scenario parquet of ``frame`` (:func:`scenario_frame`) and the map ``archive``
    (JSON bytes) into the new ``folder``."""
    folder.mkdir(parents=True)
    frame.to_parquet(folder / f"scenario_{scenario_id}.parquet")
    (folder / f"log_map_archive_{scenario_id}.json").write_bytes(archive)


def _export_worker(pipe: Connection, writer_args: tuple[Any, ...]) -> None:
    """A worker process: for each chunk ``logs`` the pipe sends (until ``None``), sends
    ``("windows", counts)`` (:meth:`_ChunkWriter.prepare`), receives ``taken`` and sends
    ``("written", exported, segment_ids)``; on an error sends ``("failed", error, traceback)``."""
    try:
        writer = _ChunkWriter(*writer_args)
        while (logs := pipe.recv()) is not None:
            pipe.send(("windows", writer.prepare(logs)))
            pipe.send(("written", *writer.write(pipe.recv())))
    except Exception as error:
        pipe.send(("failed", error, traceback.format_exc()))


def _export_in_workers(
    workers: int,
    writer_args: tuple[Any, ...],
    chunks: Iterator[range],
    assignment: _LogAssignment,
) -> list[tuple[list[ExportedScenario], SegmentIds]]:
    """:meth:`_ChunkWriter.write`'s result for each chunk, in order, from ``workers`` spawned
    processes: each generates a chunk, the parent assigns the chunks' logs in order and the
    worker writes its chunk, then takes the next chunk until the splits are full (at most
    ``workers - 1`` chunks are generated for nothing).

    Raises:
        Exception: the error of a worker that fails (from a RuntimeError with its traceback),
            or RuntimeError if one exits without a word; the other workers are then terminated.
    """
    context = multiprocessing.get_context("spawn")
    pipes: list[Connection] = []
    processes = []
    try:
        for _ in range(workers):
            here, there = context.Pipe()
            process = context.Process(target=_export_worker, args=(there, writer_args))
            process.start()
            there.close()
            pipes.append(here)
            processes.append(process)
        chunk_logs: list[range] = []  # by chunk number
        owners: list[int] = []  # the worker of each chunk
        chunk_of_worker: dict[int, int] = {}
        windows: dict[int, Sequence[int]] = {}  # of the chunks generated but not yet assigned
        assigned = 0
        results: dict[int, tuple[list[ExportedScenario], SegmentIds]] = {}

        def hand_out(worker: int) -> None:
            chunk_of_worker[worker] = len(chunk_logs)
            chunk_logs.append(next(chunks))
            owners.append(worker)
            pipes[worker].send(chunk_logs[-1])

        for worker in range(workers):
            hand_out(worker)
        busy = set(range(workers))
        while busy:
            for pipe in wait([pipes[w] for w in busy]):
                worker = pipes.index(pipe)
                try:
                    kind, *message = pipe.recv()
                except EOFError:
                    processes[worker].join(timeout=5)
                    raise RuntimeError(
                        f"export worker {processes[worker].pid} exited with code "
                        f"{processes[worker].exitcode} before finishing its chunk"
                    ) from None
                if kind == "failed":
                    error, text = message
                    where = f"in export worker {processes[worker].pid}:\n{text}"
                    raise error from RuntimeError(where)
                if kind == "windows":
                    windows[chunk_of_worker[worker]] = message[0]
                    while assigned in windows:
                        taken = assignment.take(chunk_logs[assigned], windows.pop(assigned))
                        pipes[owners[assigned]].send(taken)
                        assigned += 1
                else:
                    results[chunk_of_worker[worker]] = (message[0], message[1])
                    if assignment.full:
                        pipe.send(None)
                        busy.discard(worker)
                    else:
                        hand_out(worker)
        for process in processes:
            process.join()
        return [results[chunk] for chunk in range(len(chunk_logs))]
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()
            process.join()


CHUNK_LOGS = 32
"""Default logs generated and written at a time (per worker): about 250 MB of memory and
140 ms per log for the default town (fewer logs per chunk cost more time per log)."""


def export_town(
    out: str | Path,
    num_scenarios: int,
    seed: int = 0,
    config: SyntheticTownConfig | None = None,
    val: float = 0.1,
    test: float = 0.1,
    withhold_test_futures: bool = True,
    workers: int = 1,
    chunk_logs: int = CHUNK_LOGS,
) -> list[ExportedScenario]:
    """Write ``num_scenarios`` town scenarios as an AV2 motion-forecasting dataset under
    ``out`` (layout and rules in the module docstring), ``chunk_logs`` logs at a time; the files
    do not depend on ``workers`` or ``chunk_logs``.

    Args:
        out: a new or empty folder.
        num_scenarios: scenarios over all splits.
        seed: seed of the town (and of the focal draws).
        config: the town (default :class:`SyntheticTownConfig` with ``window_stride``
            :data:`WINDOW_STRIDE`); ``num_logs``, ``history_steps`` and ``future_steps`` are set
            here.
        val / test: fractions of the scenarios in the val / test split.
        withhold_test_futures: test parquets with the 50 observed steps only (and the full ones
            under ``test_full/``), else with all 110.
        workers: processes that generate and write the chunks (1: this one; more: spawned
            ones, each mapping the towns it writes itself, about 1 s per default town).
        chunk_logs: logs generated at a time by each worker (memory grows with it, not with
            ``num_scenarios``).

    Returns:
        what went where, in log order (windows by start).

    Raises:
        ValueError: naming the argument that is out of range, or if ``out`` is not empty; the
            error of a worker that fails.
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"out: {out} is not empty; give a new or empty folder")
    for name, value in (("workers", workers), ("chunk_logs", chunk_logs)):
        if value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value}")
    targets = split_targets(num_scenarios, val, test)
    base = (
        config
        if config is not None
        else replace(SyntheticTownConfig(), window_stride=WINDOW_STRIDE)
    )
    per_log = len(av2_town_config(base, 1).window_starts)
    assignment = _LogAssignment(targets, first_logs=-(-num_scenarios // per_log) + 3)
    chunks = _log_chunks(assignment.first_logs, chunk_logs)
    for split in SPLITS:
        (out / split).mkdir(parents=True, exist_ok=True)
    writer_args = (out, seed, base, withhold_test_futures)
    if workers == 1:
        writer = _ChunkWriter(*writer_args)
        results = []
        while not assignment.full:
            logs = next(chunks)
            taken = assignment.take(logs, writer.prepare(logs))
            results.append(writer.write(taken))
    else:
        results = _export_in_workers(workers, writer_args, chunks, assignment)
    exported = [e for chunk_exported, _ in results for e in chunk_exported]
    segment_ids: SegmentIds = {}
    for _, chunk_segment_ids in results:
        segment_ids |= chunk_segment_ids
    manifest = {
        "seed": seed,
        "city_name": CITY_NAME,
        "withhold_test_futures": withhold_test_futures,
        "town_config": asdict(av2_town_config(base, assignment.num_logs)),
        "scenarios": [asdict(e) for e in exported],
        "lane_segments": {f"town{town}": segment_ids[town] for town in sorted(segment_ids)},
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return exported


OPTIONS: dict[str, type] = {
    "out": str,
    "scenarios": int,
    "seed": int,
    "val": float,
    "test": float,
    "withhold_test_futures": bool,
    "workers": int,
    "chunk_logs": int,
}
"""The exporter's own ``KEY=VALUE`` settings and their types (``out`` and ``scenarios`` are
required)."""


def parse_settings(settings: Sequence[str]) -> tuple[dict[str, Any], SyntheticTownConfig]:
    """The :func:`export_town` arguments (``num_scenarios`` from ``scenarios``) and the town
    configuration (``window_stride`` :data:`WINDOW_STRIDE` unless set) of ``KEY=VALUE``
    settings; later ones win.

    Raises:
        ValueError: naming the setting that is unknown, fixed, missing or does not parse.
    """
    town_types = get_type_hints(SyntheticTownConfig)
    town_fields = [item.name for item in fields(SyntheticTownConfig)]
    options: dict[str, Any] = {}
    town: dict[str, Any] = {"window_stride": WINDOW_STRIDE}
    for setting in settings:
        key, equals, text = setting.partition("=")
        if not equals:
            raise ValueError(f"{setting!r}: expected KEY=VALUE")
        if key in FIXED_FIELDS:
            raise ValueError(f"{key}: set by the exporter (AV2's grid, logs as scenarios need)")
        if key not in OPTIONS and key not in town_fields:
            close = get_close_matches(key, [*OPTIONS, *town_fields], n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ValueError(f"{key}: neither an exporter setting nor a town field{hint}")
        kind = OPTIONS.get(key) or town_types[key]
        try:
            value = parse_value(text.strip(), kind)
        except ValueError as error:
            raise ValueError(f"{key}={text}: {error}") from None
        (options if key in OPTIONS else town)[key] = value
    missing = [key for key in ("out", "scenarios") if key not in options]
    if missing:
        raise ValueError(f"missing setting(s) {', '.join(f'{k}=...' for k in missing)}")
    options["num_scenarios"] = options.pop("scenarios")
    return options, SyntheticTownConfig(**town)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m ptnet.data.sources.synthetic.export_av2",
        description=__doc__.splitlines()[0],
        epilog="settings: out=DIR scenarios=N [seed=0] [val=0.1] [test=0.1] "
        "[withhold_test_futures=true] [workers=1] (processes generating and writing chunks of "
        f"logs) [chunk_logs={CHUNK_LOGS}] (logs per chunk; memory grows with it) and any "
        "SyntheticTownConfig field (ranges as low,high)",
    )
    parser.add_argument("settings", nargs="*", metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        options, config = parse_settings(args.settings)
        exported = export_town(config=config, **options)
    except ValueError as error:
        parser.error(str(error))
    seconds = time.perf_counter() - start
    out = Path(options["out"])
    size = sum(path.stat().st_size for path in out.rglob("*") if path.is_file())
    counts = ", ".join(f"{s} {sum(e.split == s for e in exported)}" for s in SPLITS)
    logs = len({e.log for e in exported})
    print(
        f"{len(exported)} scenarios ({counts}) from {logs} logs into {out} in {seconds:.1f} s "
        f"({1000 * seconds / len(exported):.0f} ms per scenario), "
        f"{size / len(exported) / 1e3:.0f} kB per scenario on disk"
    )


if __name__ == "__main__":
    main()
