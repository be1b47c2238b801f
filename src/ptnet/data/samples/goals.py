"""The goal paths of the actors of one scenario, in their actor frames, padded to
``paths.max_paths`` with a mask (:func:`~ptnet.data.goal_paths.generate_goal_paths`), with each
path's attributes (map-free, lane change, entry, the stop control and speed limit ahead, its
lanes' width over the actor's reach, its junction conflict area) and the labels: which of them
the future follows (:func:`goal_labels`, by the rule of :mod:`ptnet.data.samples.labels`)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ptnet.data.features import NO_STOP_DISTANCE
from ptnet.data.geometry import project_onto_polylines, to_frame, wrap_angle
from ptnet.data.goal_paths import LaneIndex, actor_reach, generate_goal_paths
from ptnet.data.path_config import GoalPath
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.labels import END_SECONDS, LABEL_KINDS, future_off_map, label_goals
from ptnet.data.samples.summary import PreprocessSummary
from ptnet.data.scenario import Scenario

MAP_FREE_MIN_SPEED = 2.0
"""m/s: the map-free arc's curvature is the yaw rate over the speed, the speed taken at least
this (a slow actor's yaw rate says little about its path)."""


class Goals(NamedTuple):
    """The goal paths of A actors, padded to G = ``paths.max_paths``, in each actor's frame.

    Attributes:
        paths: ``[A, G, P, 2]`` polylines, metres (zeros for padding).
        mask: ``[A, G]`` True for real paths.
        map_free / lane_change / entry: ``[A, G]`` the path leaves the lane graph / changes
            lanes / enters a lane from off it (not a sample field).
        stop_distance: ``[A, G]`` metres along the path to the next stop control ahead
            (:data:`NO_STOP_DISTANCE` for none).
        speed_limit: ``[A, G]`` m/s of the path's first lane (NaN where unknown or map-free).
        lane_width: ``[A, G]`` metres, the mean width of the path's lanes over the actor's
            reach (:func:`lane_width`); ``default_lane_width`` for the map-free
            path and padding.
        conflict_area: ``[A, G, 2]`` start and end (metres along the path from its first
            point) of its first stretch over intersection lanes that ends ahead of the actor and
            starts within ``leader_reach``; NaN where there is none or interaction is off.
        lane_ids: ``[A]`` lists of each path's lane sequence (empty for the map-free path and
            padding; not a sample field).
    """

    paths: np.ndarray
    mask: np.ndarray
    map_free: np.ndarray
    lane_change: np.ndarray
    entry: np.ndarray
    stop_distance: np.ndarray
    speed_limit: np.ndarray
    lane_width: np.ndarray
    conflict_area: np.ndarray
    lane_ids: list[list[tuple[str, ...]]]


def goal_paths(
    scenario: Scenario,
    index: LaneIndex,
    actors: list,
    origin: np.ndarray,
    yaw: np.ndarray,
    speed: np.ndarray,
    yaw_rate: np.ndarray,
    config: SampleConfig,
    horizon: float,
    summary: PreprocessSummary,
) -> Goals:
    """The goal paths of every actor (current state ``origin [A, 2]``, ``yaw``, ``speed``,
    ``yaw_rate [A]``) in its frame, padded to ``paths.max_paths``, with their attributes;
    ``horizon``: the seconds of the future they reach; counted in ``summary``."""
    cfg, c = config.paths, scenario.current_index
    stops: dict[str, list[np.ndarray]] = {}
    for control in scenario.traffic_controls:
        stops.setdefault(control.lane_id, []).append(np.asarray(control.position, float))
    shape = (len(actors), cfg.max_paths)
    goals = Goals(
        paths=np.zeros((*shape, cfg.num_points, 2)),
        mask=np.zeros(shape, bool),
        map_free=np.zeros(shape, bool),
        lane_change=np.zeros(shape, bool),
        entry=np.zeros(shape, bool),
        stop_distance=np.full(shape, NO_STOP_DISTANCE),
        speed_limit=np.full(shape, np.nan),
        lane_width=np.full(shape, config.default_lane_width),
        conflict_area=np.full((*shape, 2), np.nan),
        lane_ids=[[()] * cfg.max_paths for _ in actors],
    )
    for i, actor in enumerate(actors):
        vel = actor.velocity[c]
        direction = np.arctan2(vel[1], vel[0]) if speed[i] > 1.0 else yaw[i]
        goal_paths, counts = generate_goal_paths(
            index,
            origin[i],
            yaw[i],
            direction,
            speed[i],
            horizon,
            cfg,
            curvature=yaw_rate[i] / max(speed[i], MAP_FREE_MIN_SPEED),
        )
        summary.paths.add(counts)
        reach = actor_reach(speed[i], horizon, cfg)
        for j, goal in enumerate(goal_paths):
            goals.paths[i, j] = to_frame(goal.points, origin[i], yaw[i])
            goals.mask[i, j] = True
            goals.map_free[i, j] = goal.is_map_free
            goals.lane_change[i, j] = goal.is_lane_change
            goals.entry[i, j] = goal.is_entry
            goals.lane_ids[i][j] = goal.lane_ids
            if goal.lane_ids:
                goals.lane_width[i, j] = lane_width(index, goal, reach, config, summary)
                limit = scenario.lanes[goal.lane_ids[0]].speed_limit
                goals.speed_limit[i, j] = np.nan if limit is None else limit
                positions = [p for lane in goal.lane_ids for p in stops.get(lane, [])]
                if positions:
                    local = to_frame(np.stack(positions), origin[i], yaw[i])
                    goals.stop_distance[i, j] = _stop_distance(local, goals.paths[i, j], cfg.behind)
                if config.interaction:
                    goals.conflict_area[i, j] = _conflict_area(
                        scenario, goal.lane_ids, goals.paths[i, j], origin[i], yaw[i], config
                    )
    return goals


def lane_width(
    index: LaneIndex, goal: GoalPath, reach: float, config: SampleConfig, summary: PreprocessSummary
) -> float:
    """The width (metres) of a map path's lanes over its first stretch ahead of the actor:
    from the actor's projection onto the path's first lane (for a lane-change path, onto
    the lane it changes into) to ``reach`` (:func:`~ptnet.data.goal_paths.actor_reach`, metres)
    along its lane sequence, each lane weighted by its length there;
    ``default_lane_width`` stands in for a lane the map gives no width, counted in the
    summary (``paths_without_lane_width``)."""
    width, known = index.mean_width(
        goal.lane_ids, goal.start_along, reach, config.default_lane_width
    )
    summary.paths_without_lane_width += int(not known)
    return width


def _conflict_area(
    scenario: Scenario,
    lane_ids: tuple[str, ...],
    path: np.ndarray,
    origin: np.ndarray,
    yaw: float,
    config: SampleConfig,
) -> np.ndarray:
    """``[2]`` start and end (metres along ``path [P, 2]``, actor frame, from its first
    point) of the first run of consecutive intersection lanes of ``lane_ids`` that ends
    ahead of the actor and starts within ``leader_reach`` of it; NaN for none."""
    behind, reach = config.paths.behind, config.leader_reach
    run: list[float] = []
    for lane_id in lane_ids:
        lane = scenario.lanes[lane_id]
        if not lane.in_intersection:
            if run and run[1] > behind:
                break
            run = []
            continue
        ends = to_frame(lane.centerline[[0, -1]], origin, yaw)
        along, _, _ = project_onto_polylines(ends, path)
        run = [run[0] if run else along[0], along[1]]
    if run and run[1] > behind and run[0] - behind <= reach:
        return np.array(run)
    return np.full(2, np.nan)


def _stop_distance(stops: np.ndarray, path: np.ndarray, behind: float) -> float:
    """Metres along ``path [P, 2]`` (which starts ``behind`` metres behind the actor) from the
    actor to the nearest of the stop controls ``stops [S, 2]`` ahead of it, both in the actor
    frame; :data:`NO_STOP_DISTANCE` when none is ahead."""
    along, _, _ = project_onto_polylines(stops, path)
    ahead = along - behind
    ahead = ahead[ahead > 1e-6]  # float noise: a control at the actor is behind it
    return ahead.min() if len(ahead) else NO_STOP_DISTANCE


def goal_labels(
    index: LaneIndex,
    future_world: np.ndarray,
    future: np.ndarray,
    future_heading: np.ndarray,
    near: tuple[np.ndarray, np.ndarray],
    goals: Goals,
    has_future: np.ndarray,
    config: SampleConfig,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Goal match ``[A, G]`` and label kind ``[A]`` (:func:`label_goals`) of the future
    (``[A, T, 2]`` world and actor frame, metres; heading ``[A, T]`` radians; ``dt`` seconds a
    step) against the ``near`` goal paths (the paths cut to the reach of the future and each
    actor's point count, :meth:`~ptnet.data.samples.builder.SampleBuilder._near_paths`); for
    actors without a future (``has_future [A]`` False), no match and "no_future"."""
    a_count, num_goals = goals.mask.shape
    match = np.zeros_like(goals.mask)
    label_kind = np.full(a_count, LABEL_KINDS.index("no_future"))
    rows = np.flatnonzero(has_future)
    if not len(rows):
        return match, label_kind
    mask, map_free = goals.mask[rows], goals.map_free[rows]
    steps = future.shape[1]
    paths, num_points = near
    _, cross, path_heading = project_onto_polylines(
        np.broadcast_to(future[rows, None], (len(rows), num_goals, steps, 2)),
        paths[rows],
        num_points[rows],
    )
    heading_error = np.abs(wrap_angle(future_heading[rows, None] - path_heading))
    lane_paths = mask & ~map_free
    on_lanes = lane_paths & ~goals.entry[rows]  # an entry path starts off the lanes
    near_lane = ((np.abs(cross) <= config.off_map_margin) & on_lanes[..., None]).any(1)
    rows_match, label_kind[rows] = label_goals(
        cross,
        heading_error,
        lane_paths,
        goals.lane_change[rows],
        goals.lane_width[rows],
        *future_off_map(index, future_world[rows], near_lane, config.off_map_margin),
        config,
        max(1, int(round(END_SECONDS / dt))),
        lambda candidates: _inside_lane_areas(
            index, future_world[rows], goals, rows, candidates & on_lanes, config.match_allowance
        ),
        entry=goals.entry[rows],
    )
    match[rows] = rows_match | (map_free & ~rows_match.any(-1, keepdims=True))
    return match, label_kind


def _inside_lane_areas(
    index: LaneIndex,
    future_world: np.ndarray,
    goals: Goals,
    rows: np.ndarray,
    candidates: np.ndarray,
    match_allowance: float,
) -> np.ndarray:
    """``[R, G]`` True for the ``candidates [R, G]`` (paths of the actors ``rows``) whose
    lanes' areas (:attr:`LaneIndex.lane_areas`, their real boundaries where the map has
    them) hold every point of the future ``future_world [R, T, 2]`` (world, metres) within
    ``match_allowance``: a lane wider on one side than its mean width says (a turn pocket,
    a merge, a ring lanelet) holds a future that its centreline corridor does not."""
    inside = np.zeros_like(candidates)
    polygon = {lane_id: k for k, lane_id in enumerate(index.lane_ids)}
    for r, g in zip(*np.nonzero(candidates), strict=True):
        lanes = np.array([polygon[lane_id] for lane_id in goals.lane_ids[rows[r]][g]])
        gaps = index.lane_areas.distances(future_world[r], lanes)  # [T, L]
        inside[r, g] = gaps.min(-1).max() <= match_allowance
    return inside
