"""Procedural road networks: an irregular grid town with curved roads, turn connectors and stops.

The town is a grid of ``grid_x`` x ``grid_y`` intersections with irregular spacing. Every
horizontal and vertical street has one or two lanes per direction and its own speed limit. Road
lanes run between the boxes of adjacent intersections (straight, or gently curved as a bump or an
S-bend that meets both boxes on the grid line and along it); inside every intersection box,
connector lanes join each incoming lane to the outgoing lanes of the other arms:

* straight connectors keep the lane index (a street has the same lane count along its length);
* right turns (circular arcs of radius ``right_turn_radius``) leave from the rightmost lane into
  the rightmost lane, left turns (radius ``left_turn_radius``) from the leftmost into the
  leftmost;
* an incoming lane that would get no connector that way (at the corners of the grid only one turn
  exists) turns from its own lane too (a dual turn lane), so every lane has a successor and routes
  continue forever without U-turns. Border intersections simply have fewer arms.

Some intersections are all-way stops: a :data:`~ptnet.data.scenario.STOP_SIGN` stands at the end
point (the stop line) of each incoming lane. Coordinates are metres, headings radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ptnet.data.scenario import STOP_SIGN, Lane, TrafficControl
from ptnet.data.sources.synthetic.config import SyntheticTownConfig

ROAD = "road"
LEFT = "left"
STRAIGHT = "straight"
RIGHT = "right"

STOP_LINE_SETBACK = 1.5
"""Distance (metres) between the crossing street's outer lane edge and the box boundary."""

MIN_ROAD_LENGTH = 15.0
"""Shortest road lane (metres) between two intersection boxes."""

MIN_TURN_RADIUS = 4.5
"""No connector arc is tighter than this (metres)."""

CONFLICT_DISTANCE = 2.5
"""Two connectors of an intersection conflict where their centerlines come this close (metres)."""

_ARMS = {"E": (1.0, 0.0), "N": (0.0, 1.0), "W": (-1.0, 0.0), "S": (0.0, -1.0)}


@dataclass(frozen=True)
class Town:
    """A road network and its stop signs.

    Attributes:
        index: town number within the generated dataset.
        lanes: lane id -> lane (centerlines are read-only ``[P, 2]`` arrays in metres).
        traffic_controls: one stop sign per incoming lane of every all-way-stop intersection.
        kinds: lane id -> :data:`ROAD`, :data:`LEFT`, :data:`STRAIGHT` or :data:`RIGHT`.
        conflicts: connector id -> the connectors of the same intersection whose centerlines
            cross or merge with it (within :data:`CONFLICT_DISTANCE`), except those leaving from
            the same lane (vehicles there follow each other instead).
    """

    index: int
    lanes: dict[str, Lane]
    traffic_controls: tuple[TrafficControl, ...]
    kinds: dict[str, str]
    conflicts: dict[str, frozenset[str]]

    @cached_property
    def stop_lanes(self) -> frozenset[str]:
        """Ids of the lanes that end at a stop line."""
        return frozenset(control.lane_id for control in self.traffic_controls)

    @cached_property
    def road_lane_ids(self) -> tuple[str, ...]:
        """Ids of the road (non-connector) lanes, in a fixed order."""
        return tuple(lane_id for lane_id, kind in self.kinds.items() if kind == ROAD)

    @cached_property
    def rightmost_road_lane_ids(self) -> tuple[str, ...]:
        """Ids of the road lanes next to the kerb (no right neighbour), in a fixed order."""
        return tuple(i for i in self.road_lane_ids if not self.lanes[i].right_neighbours)

    @cached_property
    def max_speed_limit(self) -> float:
        """Highest speed limit in the town, metres per second."""
        return max(float(lane.speed_limit or 0.0) for lane in self.lanes.values())


def polyline_normals(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents and right normals ``[P, 2]`` of a polyline ``[P, 2]`` (central differences)."""
    tangent = np.gradient(points, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return tangent, np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)


def _right(direction: np.ndarray) -> np.ndarray:
    return np.array([direction[1], -direction[0]])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def readonly(values: np.ndarray) -> np.ndarray:
    """``values`` as a C-contiguous array that cannot be written (copied only if needed)."""
    values = np.ascontiguousarray(values)
    values.setflags(write=False)
    return values


def _segment(start: np.ndarray, end: np.ndarray, spacing: float) -> np.ndarray:
    """Straight polyline ``[P, 2]`` from ``start`` to ``end`` with spacing <= ``spacing``."""
    count = max(int(np.ceil(np.linalg.norm(end - start) / spacing)), 1) + 1
    return start + np.linspace(0.0, 1.0, count)[:, None] * (end - start)


def turn_connector(
    entry: np.ndarray,
    entry_direction: np.ndarray,
    exit_point: np.ndarray,
    exit_direction: np.ndarray,
    radius: float,
    spacing: float,
) -> np.ndarray:
    """Centerline ``[P, 2]`` of a 90-degree turn: straight, circular arc, straight.

    The arc of ``radius`` metres is tangent to the incoming line (``entry`` + t
    ``entry_direction``) and the outgoing line (through ``exit_point`` along ``exit_direction``);
    the straight pieces fill the rest. ``radius`` must not exceed either leg to the corner.
    Points closer than half the ``spacing`` (metres) to the previous one are dropped.
    """
    to_corner = float(np.dot(exit_point - entry, entry_direction))
    corner = entry + to_corner * entry_direction
    from_corner = float(np.dot(exit_point - corner, exit_direction))
    if radius > min(to_corner, from_corner) + 1e-9:
        raise ValueError(
            f"turn radius {radius:.2f} m does not fit legs {to_corner:.2f}, {from_corner:.2f} m"
        )
    arc_start = corner - radius * entry_direction
    arc_end = corner + radius * exit_direction
    left = _cross(entry_direction, exit_direction) > 0.0
    normal = -_right(entry_direction) if left else _right(entry_direction)
    centre = arc_start + radius * normal
    start_angle = np.arctan2(*(arc_start - centre)[::-1])
    sweep = np.pi / 2 if left else -np.pi / 2
    count = max(int(np.ceil(radius * np.pi / 2 / spacing)), 2) + 1
    angles = start_angle + np.linspace(0.0, sweep, count)
    arc = centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    arc[0], arc[-1] = arc_start, arc_end
    pieces = [
        _segment(entry, arc_start, spacing)[:-1],
        arc,
        _segment(arc_end, exit_point, spacing)[1:],
    ]
    points = np.concatenate(pieces)
    kept = [0]
    for index in range(1, len(points) - 1):
        if np.linalg.norm(points[index] - points[kept[-1]]) >= 0.5 * spacing:
            kept.append(index)
    if np.linalg.norm(points[-1] - points[kept[-1]]) < 0.5 * spacing and len(kept) > 1:
        kept.pop()
    return points[kept + [len(points) - 1]]


def _road_profile(
    rng: np.random.Generator, length: float, config: SyntheticTownConfig, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Lateral offset (metres) and its derivative d offset / du along a road at parameters ``u``.

    ``u`` in [0, 1] runs along a road of ``length`` metres. Curved roads are a bump or an S-bend
    whose peak curvature is drawn up to ``config.curve_max_curvature`` (the offset and its slope
    vanish at both ends); straight roads have zero offset.
    """
    if length < config.curve_min_length or rng.random() >= config.curve_probability:
        return np.zeros_like(u), np.zeros_like(u)
    two_pi = 2.0 * np.pi
    if rng.random() < 0.5:
        shape, slope = 0.5 * (1.0 - np.cos(two_pi * u)), np.pi * np.sin(two_pi * u)
        peak_second = 2.0 * np.pi**2
    else:
        shape = np.sin(two_pi * u) - 0.5 * np.sin(2 * two_pi * u)
        slope = two_pi * (np.cos(two_pi * u) - np.cos(2 * two_pi * u))
        grid = np.linspace(0.0, 1.0, 401)
        second = two_pi**2 * (np.sin(2 * two_pi * grid) * 2.0 - np.sin(two_pi * grid))
        peak_second = float(np.abs(second).max())
    curvature = rng.uniform(0.4, 1.0) * config.curve_max_curvature
    amplitude = min(curvature * length**2 / peak_second, config.curve_max_offset)
    amplitude *= rng.choice([-1.0, 1.0])
    return amplitude * shape, amplitude * slope


def _road_lanes(
    start: np.ndarray,
    end: np.ndarray,
    lanes_per_direction: int,
    rng: np.random.Generator,
    config: SyntheticTownConfig,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Centerlines of a two-way road from ``start`` to ``end`` (on its reference line).

    Returns the forward lanes (``start`` -> ``end``) and the backward lanes, each indexed from
    the inner lane (next to the reference line) outwards. Lanes of one direction share their
    sampling, so point i of one lies abreast of point i of the other.
    """
    length = float(np.linalg.norm(end - start))
    direction = (end - start) / length
    left = -_right(direction)
    count = max(int(np.ceil(length / config.centerline_spacing)), 2) + 1
    u = np.linspace(0.0, 1.0, count)
    offset, slope = _road_profile(rng, length, config, u)
    reference = start + u[:, None] * (end - start) + offset[:, None] * left
    tangent = length * direction + slope[:, None] * left
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    right = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    offsets = config.lane_width * (np.arange(lanes_per_direction) + 0.5)
    forward, backward = [], []
    for lateral in offsets:
        lane = reference + lateral * right
        lane[0] = start + lateral * _right(direction)
        lane[-1] = end + lateral * _right(direction)
        forward.append(lane)
        back = reference - lateral * right
        back[0] = start - lateral * _right(direction)
        back[-1] = end - lateral * _right(direction)
        backward.append(back[::-1].copy())
    return forward, backward


@dataclass(frozen=True)
class _Grid:
    """The drawn layout of a town (``nx`` x ``ny`` intersections; metres, m/s).

    Attributes:
        xs / ys: ``[nx]`` / ``[ny]`` intersection centres along x / y.
        half: ``[nx, ny]`` half side of each intersection box (room for the stop lines and
            the turn arcs of the widest crossing streets).
        lanes_h / lanes_v: ``[ny]`` / ``[nx]`` lanes per direction of each horizontal /
            vertical street.
        limit_h / limit_v: ``[ny]`` / ``[nx]`` speed limit of each street.
        right_radius / left_radius: ``[nx, ny]`` desired turn radius at each intersection.
    """

    xs: np.ndarray
    ys: np.ndarray
    half: np.ndarray
    lanes_h: np.ndarray
    lanes_v: np.ndarray
    limit_h: np.ndarray
    limit_v: np.ndarray
    right_radius: np.ndarray
    left_radius: np.ndarray


@dataclass
class _LaneGraph:
    """A town's lanes while they are built, by lane id in the order added (roads first).

    Attributes:
        centerlines: ``[P, 2]`` polyline of each lane, metres.
        limits: speed limit of each lane, m/s.
        kinds: :data:`ROAD`, :data:`LEFT`, :data:`STRAIGHT` or :data:`RIGHT`.
        successors: the lanes each lane leads into.
        neighbours: (left lane, right lane) pairs of adjacent same-direction road lanes.
        incoming / outgoing: ``(i, j, arm)`` -> the road lanes arriving at / leaving
            intersection ``(i, j)`` on that arm, inner lane first.
        connectors_at: ``(i, j)`` -> the connector lanes of that intersection.
        sources: connector id -> the road lane it leaves from.
    """

    centerlines: dict[str, np.ndarray] = field(default_factory=dict)
    limits: dict[str, float] = field(default_factory=dict)
    kinds: dict[str, str] = field(default_factory=dict)
    successors: dict[str, list[str]] = field(default_factory=dict)
    neighbours: list[tuple[str, str]] = field(default_factory=list)
    incoming: dict[tuple[int, int, str], list[str]] = field(default_factory=dict)
    outgoing: dict[tuple[int, int, str], list[str]] = field(default_factory=dict)
    connectors_at: dict[tuple[int, int], list[str]] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)

    def add(self, lane_id: str, line: np.ndarray, limit: float, kind: str) -> None:
        """Add lane ``lane_id`` (centerline ``[P, 2]`` metres, limit m/s) without successors."""
        self.centerlines[lane_id] = line
        self.limits[lane_id] = limit
        self.kinds[lane_id] = kind
        self.successors[lane_id] = []


def build_town(index: int, config: SyntheticTownConfig, rng: np.random.Generator) -> Town:
    """Draw one town from ``config`` (grid size, block sizes, lane counts, curves, stops).

    Args:
        index: the town number, used in nothing but :attr:`Town.index`.
        config: the generator configuration.
        rng: source of all randomness (the town is a function of its state).
    """
    grid = _draw_grid(config, rng)
    graph = _LaneGraph()
    _add_roads(graph, grid, rng, config)
    stop_at = _draw_stops(rng, config)
    controls = []
    for i in range(config.grid_x):
        for j in range(config.grid_y):
            controls.extend(_add_intersection(graph, grid, i, j, bool(stop_at[i, j]), config))
    return Town(
        index=index,
        lanes=_lanes(graph, config.lane_width),
        traffic_controls=tuple(controls),
        kinds=graph.kinds,
        conflicts=_conflicts(graph),
    )


def _draw_grid(config: SyntheticTownConfig, rng: np.random.Generator) -> _Grid:
    """Lane counts and speed limits of the streets, turn radii, and intersection spacing wide
    enough for every box (at least ``block_size`` and :data:`MIN_ROAD_LENGTH` of road between
    adjacent boxes)."""
    nx, ny, width = config.grid_x, config.grid_y, config.lane_width
    lanes_h = np.where(rng.random(ny) < config.two_lane_probability, 2, 1)
    lanes_v = np.where(rng.random(nx) < config.two_lane_probability, 2, 1)
    limit_h = np.round(rng.uniform(*config.speed_limit, size=ny), 1)
    limit_v = np.round(rng.uniform(*config.speed_limit, size=nx), 1)
    right_radius = rng.uniform(*config.right_turn_radius, size=(nx, ny))
    left_radius = rng.uniform(*config.left_turn_radius, size=(nx, ny))
    most = np.maximum(lanes_v[:, None], lanes_h[None, :])
    half = np.maximum.reduce(
        [
            most * width + STOP_LINE_SETBACK,
            right_radius + width * (most - 0.5),
            left_radius - 0.5 * width,
        ]
    )
    gaps_x = np.maximum(
        rng.uniform(*config.block_size, size=nx - 1),
        (half[:-1, :] + half[1:, :]).max(axis=1) + MIN_ROAD_LENGTH,
    )
    gaps_y = np.maximum(
        rng.uniform(*config.block_size, size=ny - 1),
        (half[:, :-1] + half[:, 1:]).max(axis=0) + MIN_ROAD_LENGTH,
    )
    return _Grid(
        xs=np.concatenate([[0.0], np.cumsum(gaps_x)]),
        ys=np.concatenate([[0.0], np.cumsum(gaps_y)]),
        half=half,
        lanes_h=lanes_h,
        lanes_v=lanes_v,
        limit_h=limit_h,
        limit_v=limit_v,
        right_radius=right_radius,
        left_radius=left_radius,
    )


def _add_roads(
    graph: _LaneGraph, grid: _Grid, rng: np.random.Generator, config: SyntheticTownConfig
) -> None:
    """Add the two-way road between every pair of adjacent intersections: horizontal streets
    (lanes ``h{j}.{i}e{k}`` / ``...w{k}``) row by row, then vertical ones (``v{i}.{j}n{k}`` /
    ``...s{k}``)."""
    nx, ny = config.grid_x, config.grid_y
    for j in range(ny):
        for i in range(nx - 1):
            ends = ((i, j), "E", (i + 1, j), "W")
            count, limit = int(grid.lanes_h[j]), float(grid.limit_h[j])
            _add_road(graph, grid, f"h{j}.{i}", ends, count, limit, ("e", "w"), rng, config)
    for i in range(nx):
        for j in range(ny - 1):
            ends = ((i, j), "N", (i, j + 1), "S")
            count, limit = int(grid.lanes_v[i]), float(grid.limit_v[i])
            _add_road(graph, grid, f"v{i}.{j}", ends, count, limit, ("n", "s"), rng, config)


def _add_road(
    graph: _LaneGraph,
    grid: _Grid,
    prefix: str,
    ends: tuple[tuple[int, int], str, tuple[int, int], str],
    count: int,
    limit: float,
    tags: tuple[str, str],
    rng: np.random.Generator,
    config: SyntheticTownConfig,
) -> None:
    """Add the ``count`` lanes per direction of the road from intersection ``a`` (its arm
    ``arm_a``) to ``b`` (arm ``arm_b``), ``ends = (a, arm_a, b, arm_b)``, between the two
    boxes; lane ids are ``prefix`` + the direction's tag (forward, backward) + the lane index."""
    a, arm_a, b, arm_b = ends
    centre_a = np.array([grid.xs[a[0]], grid.ys[a[1]]])
    centre_b = np.array([grid.xs[b[0]], grid.ys[b[1]]])
    direction = (centre_b - centre_a) / np.linalg.norm(centre_b - centre_a)
    start = centre_a + grid.half[a] * direction
    end = centre_b - grid.half[b] * direction
    forward, backward = _road_lanes(start, end, count, rng, config)
    for tag, points, source, target in (
        (tags[0], forward, (a, arm_a), (b, arm_b)),
        (tags[1], backward, (b, arm_b), (a, arm_a)),
    ):
        ids = [f"{prefix}{tag}{k}" for k in range(count)]
        for lane_id, line in zip(ids, points, strict=True):
            graph.add(lane_id, line, limit, ROAD)
        graph.neighbours.extend(zip(ids[:-1], ids[1:], strict=True))
        graph.outgoing[(*source[0], source[1])] = ids
        graph.incoming[(*target[0], target[1])] = ids


def _draw_stops(rng: np.random.Generator, config: SyntheticTownConfig) -> np.ndarray:
    """``[nx, ny]`` True at the all-way-stop intersections (at least one)."""
    nx, ny = config.grid_x, config.grid_y
    stop_at = rng.random((nx, ny)) < config.stop_sign_probability
    if not stop_at.any():
        stop_at[rng.integers(nx), rng.integers(ny)] = True
    return stop_at


def _add_intersection(
    graph: _LaneGraph, grid: _Grid, i: int, j: int, stop: bool, config: SyntheticTownConfig
) -> list[TrafficControl]:
    """Add the connectors of intersection ``(i, j)`` (see :func:`_moves`) and link them to
    their road lanes; returns the stop signs at the end of its incoming lanes if ``stop``."""
    arms = [arm for arm in _ARMS if (i, j, arm) in graph.incoming]
    controls = []
    for arm_in in arms:
        lanes_in = graph.incoming[(i, j, arm_in)]
        moves = _moves(
            arms,
            arm_in,
            len(lanes_in),
            {arm: len(graph.outgoing[(i, j, arm)]) for arm in arms},
            grid.left_radius[i, j],
            grid.right_radius[i, j],
            config.lane_width,
        )
        for kind, arm_out, k_in, k_out, radius in moves:
            source = lanes_in[k_in]
            target = graph.outgoing[(i, j, arm_out)][k_out]
            entry, exit_point = graph.centerlines[source][-1], graph.centerlines[target][0]
            line = _connector_line(
                kind, entry, arm_in, exit_point, arm_out, radius, f"intersection ({i}, {j})", config
            )
            lane_id = f"x{i}.{j}:{arm_in}{k_in}>{arm_out}{k_out}"
            graph.connectors_at.setdefault((i, j), []).append(lane_id)
            graph.sources[lane_id] = source
            graph.add(lane_id, line, min(graph.limits[source], graph.limits[target]), kind)
            graph.successors[lane_id].append(target)
            graph.successors[source].append(lane_id)
        if stop:
            controls.extend(
                TrafficControl(STOP_SIGN, readonly(graph.centerlines[lane_id][-1]), lane_id)
                for lane_id in lanes_in
            )
    return controls


def _connector_line(
    kind: str,
    entry: np.ndarray,
    arm_in: str,
    exit_point: np.ndarray,
    arm_out: str,
    radius: float,
    name: str,
    config: SyntheticTownConfig,
) -> np.ndarray:
    """Centerline ``[P, 2]`` (metres) of a connector from ``entry`` (end of the lane arriving
    on ``arm_in``) to ``exit_point`` (start of the lane leaving on ``arm_out``): a segment for
    :data:`STRAIGHT`, else a :func:`turn_connector` of the desired ``radius`` shrunk to fit
    its legs; raises ValueError naming intersection ``name`` when that is below
    :data:`MIN_TURN_RADIUS`."""
    if kind == STRAIGHT:
        return _segment(entry, exit_point, config.connector_spacing)
    d_in = -np.array(_ARMS[arm_in])
    d_out = np.array(_ARMS[arm_out])
    to_corner = float(np.dot(exit_point - entry, d_in))
    from_corner = float(np.dot(exit_point - (entry + to_corner * d_in), d_out))
    radius = min(radius, to_corner, from_corner)
    if radius < MIN_TURN_RADIUS:
        raise ValueError(f"{name}: turn radius {radius:.2f} m")
    return turn_connector(entry, d_in, exit_point, d_out, radius, config.connector_spacing)


def _conflicts(graph: _LaneGraph) -> dict[str, frozenset[str]]:
    """Connector id -> the connectors of its intersection whose centerlines come within
    :data:`CONFLICT_DISTANCE` of it, except those leaving from the same lane."""
    conflicts: dict[str, set[str]] = {}
    for members in graph.connectors_at.values():
        for a, first in enumerate(members):
            conflicts.setdefault(first, set())
            for second in members[a + 1 :]:
                if graph.sources[first] == graph.sources[second]:
                    continue
                gaps = graph.centerlines[first][:, None, :] - graph.centerlines[second][None, :, :]
                if np.min(np.einsum("ijk,ijk->ij", gaps, gaps)) < CONFLICT_DISTANCE**2:
                    conflicts[first].add(second)
                    conflicts.setdefault(second, set()).add(first)
    return {lane_id: frozenset(others) for lane_id, others in conflicts.items()}


def _lanes(graph: _LaneGraph, width: float) -> dict[str, Lane]:
    """The finished lanes: read-only centerlines, successors, predecessors and neighbours,
    every lane ``width`` metres wide (``lane_width``)."""
    predecessors: dict[str, list[str]] = {lane_id: [] for lane_id in graph.centerlines}
    for lane_id, targets in graph.successors.items():
        for target in targets:
            predecessors[target].append(lane_id)
    left_of = {right: left for left, right in graph.neighbours}
    right_of = {left: right for left, right in graph.neighbours}
    connectors = {lane_id for members in graph.connectors_at.values() for lane_id in members}
    return {
        lane_id: Lane(
            id=lane_id,
            centerline=readonly(line),
            successors=tuple(graph.successors[lane_id]),
            predecessors=tuple(predecessors[lane_id]),
            left_neighbours=(left_of[lane_id],) if lane_id in left_of else (),
            right_neighbours=(right_of[lane_id],) if lane_id in right_of else (),
            speed_limit=graph.limits[lane_id],
            in_intersection=lane_id in connectors,
            width=width,
        )
        for lane_id, line in graph.centerlines.items()
    }


def _moves(
    arms: list[str],
    arm_in: str,
    n_in: int,
    n_out: dict[str, int],
    left_radius: float,
    right_radius: float,
    width: float,
) -> list[tuple[str, str, int, int, float]]:
    """Connectors from the ``n_in`` incoming lanes of ``arm_in`` as (kind, arm out, lane in,
    lane out, desired radius in metres; 0 for straight), lanes indexed from the inner one.

    Straight keeps the lane, right turns leave from the rightmost lane, left turns from the
    leftmost; a lane left without a connector (grid corners) becomes a dual turn lane of the one
    turn there, concentric with the primary turn.
    """
    d_in = -np.array(_ARMS[arm_in])
    moves: list[tuple[str, str, int, int, float]] = []
    for arm_out in arms:
        if arm_out == arm_in:
            continue
        turn = _cross(d_in, np.array(_ARMS[arm_out]))
        if abs(turn) < 0.5:
            moves.extend((STRAIGHT, arm_out, k, k, 0.0) for k in range(n_in))
        elif turn > 0:
            moves.append((LEFT, arm_out, 0, 0, left_radius))
        else:
            moves.append((RIGHT, arm_out, n_in - 1, n_out[arm_out] - 1, right_radius))
    served = {move[2] for move in moves}
    for k in sorted(set(range(n_in)) - served):
        kind, arm_out, _, _, radius = moves[0]
        if kind == LEFT:
            moves.append((LEFT, arm_out, k, min(k, n_out[arm_out] - 1), radius + width * k))
        else:
            k_out = max(n_out[arm_out] - n_in + k, 0)
            moves.append((RIGHT, arm_out, k, k_out, radius + width * (n_in - 1 - k)))
    return moves
