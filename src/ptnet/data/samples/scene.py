"""Scene context of each actor: the other actors' histories and the lane polylines near it.

The paper's nets see one actor, its past and its own goal paths. A scene encoder also needs
who else is around and the lanes beyond the goal paths; :func:`scene_context` builds them per
actor, in the actor's frame at the current step, from the history alone (steps ``c - h ..
c``: nothing of any track's future enters, so the leak tests of the protocol hold):

- **neighbours**: the other tracks (any type) with a usable history step whose last usable
  position lies within ``agent_radius`` of the actor, nearest first, at most ``max_agents``;
  per history step x, y (metres), heading (radians) and velocity x, y (m/s), and whether the
  step is usable. A step the track does not record (a gap) or whose state is not finite (a
  NaN from a tracker) is unusable, zeroed and counted, never passed on.
- **lanes**: every lane centreline cut into pieces of at most ``lane_piece_length`` metres,
  each resampled to ``lane_points`` points; the pieces with a point within
  ``scene_lane_radius`` (:class:`~ptnet.data.samples.config.SampleConfig`) of the actor,
  nearest first, at most ``max_lanes``.

An actor with no neighbour and no lane in range gets all-False masks (counted): the encoder
attends to nothing and keeps the actor's own embedding.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ptnet.data.geometry import arc_length, resample_polyline, to_frame, wrap_angle
from ptnet.data.scenario import Scenario, Track

AGENT_TYPES = ("vehicle", "bus", "motorcyclist", "cyclist", "pedestrian", "other")
"""Neighbour types, by index in ``neighbour_type``: a type outside the first five is
``other`` (AV2's static, background, construction and unknown objects, nuScenes' barriers)."""

AGENT_COLUMNS = ("x", "y", "heading", "velocity_x", "velocity_y")
"""The per-step columns of ``neighbours``, all in the actor's frame (metres, radians, m/s)."""


@dataclass(frozen=True)
class SceneConfig:
    """What :func:`scene_context` keeps (metres).

    Attributes:
        enabled: build the scene fields (:data:`ptnet.data.batch.SCENE_FIELDS`); off, the
            samples hold none.
        agent_radius: a neighbour counts when its last usable history position lies within
            this distance of the actor's current position.
        max_agents: the nearest this many neighbours are kept.
        max_lanes: the nearest this many lane pieces are kept.
        lane_piece_length: lane centrelines are cut into pieces at most this long.
        lane_points: points per lane piece, evenly spaced along it.
    """

    enabled: bool = False
    agent_radius: float = 50.0
    max_agents: int = 16
    max_lanes: int = 32
    lane_piece_length: float = 20.0
    lane_points: int = 10

    def __post_init__(self) -> None:
        for name in ("agent_radius", "lane_piece_length"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"data.samples.scene.{name} must be > 0 m, got {value}")
        for name, least in (("max_agents", 1), ("max_lanes", 1), ("lane_points", 2)):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= least):
                raise ValueError(
                    f"data.samples.scene.{name} must be an integer >= {least}, got {value}"
                )


def agent_type(track: Track) -> int:
    """The index of ``track``'s type in :data:`AGENT_TYPES`."""
    known = AGENT_TYPES[:-1]
    return AGENT_TYPES.index(track.type) if track.type in known else len(AGENT_TYPES) - 1


def lane_pieces(scenario: Scenario, config: SceneConfig) -> np.ndarray:
    """``[Q, S, 2]`` every lane centreline of ``scenario`` (world frame, metres) cut into
    pieces of equal length at most ``lane_piece_length``, ``S = lane_points`` points each."""
    pieces = []
    for lane in scenario.lanes.values():
        line = np.asarray(lane.centerline, dtype=np.float64)
        length = arc_length(line)[-1]
        if len(line) < 2 or not length > 0:
            continue
        count = max(1, math.ceil(length / config.lane_piece_length))
        stations = np.linspace(0.0, length, count * (config.lane_points - 1) + 1)
        points = resample_polyline(line, stations)
        starts = np.arange(count) * (config.lane_points - 1)
        pieces.append(points[starts[:, None] + np.arange(config.lane_points)])
    if not pieces:
        return np.zeros((0, config.lane_points, 2))
    return np.concatenate(pieces)


def _history(tracks: list[Track], c: int, h: int) -> tuple[np.ndarray, ...]:
    """Window ``c - h .. c`` of every track: positions ``[K, H, 2]``, headings ``[K, H]``,
    velocities ``[K, H, 2]`` and usable steps ``[K, H]`` (recorded and finite), with the
    unusable steps zeroed, and the counts of recorded steps that were not finite."""
    window = slice(c - h, c + 1)
    position = np.stack([t.position[window] for t in tracks]).astype(np.float64)
    heading = np.stack([t.heading[window] for t in tracks]).astype(np.float64)
    velocity = np.stack([t.velocity[window] for t in tracks]).astype(np.float64)
    recorded = np.stack([t.valid[window] for t in tracks]).astype(bool)
    finite = np.isfinite(position).all(-1) & np.isfinite(heading) & np.isfinite(velocity).all(-1)
    usable = recorded & finite
    position[~usable] = 0.0
    heading[~usable] = 0.0
    velocity[~usable] = 0.0
    return position, heading, velocity, usable, int((recorded & ~finite).sum())


def scene_context(
    scenario: Scenario,
    actors: list[Track],
    origin: np.ndarray,
    yaw: np.ndarray,
    history_steps: int,
    lane_radius: float,
    config: SceneConfig,
) -> tuple[dict[str, np.ndarray], Counter]:
    """The scene fields of ``actors`` (A tracks of ``scenario``, current positions
    ``origin [A, 2]`` and headings ``yaw [A]``) and what was counted on the way.

    Returns:
        ``neighbours [A, N, H, 5]`` float32 (:data:`AGENT_COLUMNS`, actor frame),
        ``neighbour_valid [A, N, H]``, ``neighbour_type [A, N]`` int8
        (:data:`AGENT_TYPES`), ``lane_pieces [A, L, S, 2]`` float32 (actor frame, metres) and
        ``lane_piece_valid [A, L]``, with ``N = max_agents``, ``H = history_steps + 1``,
        ``L = max_lanes``, ``S = lane_points``; and a Counter of ``neighbours`` (kept),
        ``neighbours_beyond_cap``, ``neighbour_steps_missing`` (gaps of kept neighbours),
        ``neighbour_steps_not_finite`` (of every track) and ``actors_alone`` (no neighbour and
        no lane in range).
    """
    c, h = scenario.current_index, history_steps
    a_count, steps = len(actors), h + 1
    n_cap = config.max_agents
    counts: Counter = Counter()
    agents = np.zeros((a_count, n_cap, steps, len(AGENT_COLUMNS)), np.float32)
    agent_valid = np.zeros((a_count, n_cap, steps), bool)
    agent_types = np.zeros((a_count, n_cap), np.int8)
    tracks = scenario.tracks
    position, heading, velocity, usable, not_finite = _history(tracks, c, h)
    counts["neighbour_steps_not_finite"] += not_finite
    has_history = usable.any(-1)
    last = np.where(has_history, steps - 1 - np.argmax(usable[:, ::-1], axis=-1), 0)
    last_position = position[np.arange(len(tracks)), last]  # [K, 2]
    distance = np.linalg.norm(last_position[None] - origin[:, None], axis=-1)  # [A, K]
    distance = np.where(has_history[None], distance, np.inf)
    row_of = {id(track): k for k, track in enumerate(tracks)}
    distance[np.arange(a_count), [row_of[id(actor)] for actor in actors]] = np.inf  # not itself
    types = np.array([agent_type(track) for track in tracks], np.int8)
    for i in range(a_count):
        near = np.flatnonzero(distance[i] <= config.agent_radius)
        near = near[np.argsort(distance[i, near], kind="stable")]
        counts["neighbours_beyond_cap"] += max(0, len(near) - n_cap)
        near = near[:n_cap]
        if not len(near):
            continue
        cos, sin = np.cos(yaw[i]), np.sin(yaw[i])
        local = to_frame(position[near], origin[i], yaw[i])
        vx, vy = velocity[near, :, 0], velocity[near, :, 1]
        columns = (
            local[..., 0],
            local[..., 1],
            wrap_angle(heading[near] - yaw[i]),
            cos * vx + sin * vy,
            -sin * vx + cos * vy,
        )
        valid = usable[near]
        agents[i, : len(near)] = np.where(valid[..., None], np.stack(columns, -1), 0.0)
        agent_valid[i, : len(near)] = valid
        agent_types[i, : len(near)] = types[near]
        counts["neighbours"] += len(near)
        counts["neighbour_steps_missing"] += int((~valid).sum())
    lanes, lane_valid = _near_lanes(
        lane_pieces(scenario, config), origin, yaw, lane_radius, config.max_lanes
    )
    counts["actors_alone"] += int((~agent_valid.any((1, 2)) & ~lane_valid.any(1)).sum())
    return {
        "neighbours": agents,
        "neighbour_valid": agent_valid,
        "neighbour_type": agent_types,
        "lane_pieces": lanes.astype(np.float32),
        "lane_piece_valid": lane_valid,
    }, counts


def _near_lanes(
    pieces: np.ndarray, origin: np.ndarray, yaw: np.ndarray, radius: float, cap: int
) -> tuple[np.ndarray, np.ndarray]:
    """The ``cap`` nearest lane ``pieces [Q, S, 2]`` (world) within ``radius`` of each actor
    (``origin [A, 2]``, ``yaw [A]``), in its frame: ``[A, cap, S, 2]`` and the mask
    ``[A, cap]``."""
    a_count, s_count = len(origin), pieces.shape[1]
    lanes = np.zeros((a_count, cap, s_count, 2))
    valid = np.zeros((a_count, cap), bool)
    if not len(pieces):
        return lanes, valid
    distance = np.linalg.norm(pieces[None] - origin[:, None, None], axis=-1).min(-1)  # [A, Q]
    for i in range(a_count):
        near = np.flatnonzero(distance[i] <= radius)
        near = near[np.argsort(distance[i, near], kind="stable")][:cap]
        lanes[i, : len(near)] = to_frame(pieces[near], origin[i], yaw[i])
        valid[i, : len(near)] = True
    return lanes, valid
