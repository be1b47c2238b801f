"""Sample building: actors, goal paths, labels and encoder features from scenarios.

One sample is one actor of one scenario, expressed in its actor frame (origin at its current
position, x along its current heading, y to its left). Everything an actor needs is stored as
fixed-shape arrays, goals padded to ``paths.max_paths`` with a mask, so a batch is one indexing
operation on stacked tensors.

Labels: a goal path matches the future when every future point stays within ``match_distance``
of the path and the future heading agrees with the path's direction within ``match_heading``.
The map-free path is the label only when no map-based path matches.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import torch

from ptnet.data.geometry import polyline_curvature, project_onto_polylines, to_frame, wrap_angle
from ptnet.data.paths import LaneIndex, PathConfig, PathCounts, generate_goal_paths
from ptnet.data.scenario import Scenario

log = logging.getLogger(__name__)

NO_STOP_DISTANCE = -1.0
"""Stop distance (metres) of a path with no stop control ahead (its ``has_stop`` flag is 0)."""

FEATURE_SCALE = 10.0
"""Net features (``actor_features``, ``goal_features``, ``edge_features``) carry lengths in
units of 10 m, speeds in 10 m/s and curvature in 0.1 1/m, so that they are of order one; the
physical tensors (``history``, ``future``, ``goal_paths``, speeds) stay in metres and m/s."""


@dataclass(frozen=True)
class SampleConfig:
    """Which actors become samples and how they are labelled (metres, radians).

    Attributes:
        actor_types: track types that are predicted.
        min_motion: an actor whose positions over the window all stay within this distance of
            its current position is parked and skipped.
        match_distance: largest cross-track distance of the future from a matching path.
        match_heading: largest heading difference of the future from a matching path.
        goal_feature_stride: every this many path points enter the goal-node features.
        scene_lane_radius: lanes within this distance of a scenario's actors are kept for plots.
        paths: goal-path generation.
    """

    actor_types: tuple[str, ...] = ("vehicle",)
    min_motion: float = 2.0
    match_distance: float = 1.5
    match_heading: float = 0.6
    goal_feature_stride: int = 5
    scene_lane_radius: float = 60.0
    paths: PathConfig = field(default_factory=PathConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "actor_types", tuple(self.actor_types))
        if self.min_motion < 0:
            raise ValueError(f"data.samples.min_motion must be >= 0, got {self.min_motion}")
        if not self.match_distance > 0:
            raise ValueError(f"data.samples.match_distance must be > 0, got {self.match_distance}")
        if self.goal_feature_stride < 1:
            raise ValueError("data.samples.goal_feature_stride must be >= 1")


@dataclass
class PreprocessSummary:
    """What preprocessing read, kept and dropped, and why. Logged after every build."""

    scenarios_read: int = 0
    scenarios_skipped: Counter = field(default_factory=Counter)
    skipped_names: list[str] = field(default_factory=list)
    actors_seen: int = 0
    actors_kept: int = 0
    actors_dropped: Counter = field(default_factory=Counter)
    paths: PathCounts = field(default_factory=PathCounts)
    map_free_labels: int = 0

    def merge(self, other: PreprocessSummary) -> None:
        """Add the counts of ``other`` (from another worker) into this summary."""
        self.scenarios_read += other.scenarios_read
        self.scenarios_skipped.update(other.scenarios_skipped)
        self.skipped_names += other.skipped_names
        self.actors_seen += other.actors_seen
        self.actors_kept += other.actors_kept
        self.actors_dropped.update(other.actors_dropped)
        self.paths.add(other.paths)
        self.map_free_labels += other.map_free_labels

    def skip_scenario(self, name: str, reason: str) -> None:
        self.scenarios_skipped[reason] += 1
        self.skipped_names.append(f"{name}: {reason}")

    def lines(self) -> list[str]:
        out = [
            f"scenarios read: {self.scenarios_read}, "
            f"skipped: {sum(self.scenarios_skipped.values())}"
            + "".join(f", {k}: {v}" for k, v in sorted(self.scenarios_skipped.items())),
            f"actors seen: {self.actors_seen}, kept: {self.actors_kept}"
            + "".join(f", dropped {k}: {v}" for k, v in sorted(self.actors_dropped.items())),
            f"map-based paths: {self.paths.map_paths}, capped: {self.paths.capped_paths}, "
            f"degenerate dropped: {self.paths.degenerate_paths}, actors with no lane nearby "
            f"(map-free path only): {self.paths.actors_without_lane}, "
            f"map-free labels: {self.map_free_labels}",
        ]
        out += [f"skipped {name}" for name in self.skipped_names[:20]]
        if len(self.skipped_names) > 20:
            out.append(f"... and {len(self.skipped_names) - 20} more skipped scenarios")
        return out

    def log(self) -> None:
        for line in self.lines():
            log.info("preprocessing: %s", line)


def _goal_features(
    paths: np.ndarray,
    stop_distance: np.ndarray,
    is_map_free: np.ndarray,
    speed_limit: np.ndarray,
    stride: int,
) -> np.ndarray:
    """``[G, F_g]`` goal-node features (scaled by :data:`FEATURE_SCALE`): sampled geometry,
    curvature, distance to the next stop control, has-stop, map-free, speed limit, has-limit."""
    sampled = paths[:, ::stride]
    curvature = polyline_curvature(paths)[:, ::stride]
    has_stop = stop_distance >= 0
    return np.concatenate(
        [
            sampled.reshape(len(paths), -1) / FEATURE_SCALE,
            curvature * FEATURE_SCALE,
            np.stack(
                [
                    np.where(has_stop, stop_distance, NO_STOP_DISTANCE) / FEATURE_SCALE,
                    has_stop,
                    is_map_free,
                    np.nan_to_num(speed_limit) / FEATURE_SCALE,
                    np.isfinite(speed_limit),
                ],
                axis=-1,
            ),
        ],
        axis=-1,
    )


def goal_feature_dim(config: SampleConfig) -> int:
    """Number of goal-node features produced for ``config``."""
    points = len(range(0, config.paths.num_points, config.goal_feature_stride))
    return 3 * points + 5


def actor_feature_dim(history_steps: int) -> int:
    """Number of actor-node features for ``history_steps`` past steps."""
    return 3 + 3 * (history_steps + 1)


def zero_jerk_rollout(speed: np.ndarray, accel: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Constant-acceleration rollouts ``[A, T, 2]`` along +x of the actor frame.

    ``speed`` and ``accel`` are ``[A]`` (m/s, m/s^2); a decelerating actor stops and stays.
    """
    stop_time = np.where(accel < 0, speed / np.maximum(-accel, 1e-6), np.inf)
    t = np.minimum(times[None, :], stop_time[:, None])
    x = speed[:, None] * t + 0.5 * accel[:, None] * t**2
    return np.stack([x, np.zeros_like(x)], axis=-1)


class SampleBuilder:
    """Turns scenarios into actor samples (numpy), accumulating a :class:`PreprocessSummary`."""

    def __init__(self, config: SampleConfig, history_steps: int, future_steps: int, dt: float):
        self.config = config
        self.history_steps = history_steps
        self.future_steps = future_steps
        self.dt = dt
        self.summary = PreprocessSummary()
        self.derivative_steps = max(1, min(history_steps, int(round(0.5 / dt))))

    def build(self, scenario: Scenario) -> tuple[dict[str, np.ndarray], list[np.ndarray]] | None:
        """Samples of one scenario and its lane centerlines near the actors, or None if it
        has no usable actor or must be skipped (counted in the summary)."""
        self.summary.scenarios_read += 1
        c, h, t = scenario.current_index, self.history_steps, self.future_steps
        if abs(scenario.dt - self.dt) > 1e-6:
            self.summary.skip_scenario(scenario.id, f"dt {scenario.dt} s != configured {self.dt}")
            return None
        if c - h < 0 or c + t >= scenario.num_steps:
            self.summary.skip_scenario(scenario.id, "window exceeds the recorded steps")
            return None
        window = slice(c - h, c + t + 1)
        actors = []
        for track in scenario.tracks:
            self.summary.actors_seen += 1
            if track.type not in self.config.actor_types:
                self.summary.actors_dropped["other_type"] += 1
            elif not np.all(track.valid[window]):
                self.summary.actors_dropped["incomplete_track"] += 1
            elif np.max(np.linalg.norm(track.position[window] - track.position[c], axis=1)) < (
                self.config.min_motion
            ):
                self.summary.actors_dropped["parked"] += 1
            else:
                actors.append(track)
        if not actors:
            return None
        return self._build_actors(scenario, actors), self._scene_lanes(scenario, actors)

    def _scene_lanes(self, scenario: Scenario, actors: list) -> list[np.ndarray]:
        centre = np.stack([a.position[scenario.current_index] for a in actors])
        keep = []
        for lane in scenario.lanes.values():
            d = np.linalg.norm(lane.centerline[:, None] - centre[None], axis=-1)
            if d.min() <= self.config.scene_lane_radius:
                keep.append(lane.centerline.astype(np.float32))
        return keep

    def _build_actors(self, scenario: Scenario, actors: list) -> dict[str, np.ndarray]:
        cfg, c, h, t, dt = (
            self.config,
            scenario.current_index,
            self.history_steps,
            self.future_steps,
            self.dt,
        )
        k = self.derivative_steps
        index = LaneIndex(scenario)
        stops: dict[str, list[np.ndarray]] = {}
        for control in scenario.traffic_controls:
            stops.setdefault(control.lane_id, []).append(np.asarray(control.position, float))
        num_goals, num_points = cfg.paths.max_paths, cfg.paths.num_points
        a_count = len(actors)
        paths = np.zeros((a_count, num_goals, num_points, 2))
        mask = np.zeros((a_count, num_goals), bool)
        map_free = np.zeros((a_count, num_goals), bool)
        stop_distance = np.full((a_count, num_goals), NO_STOP_DISTANCE)
        speed_limit = np.full((a_count, num_goals), np.nan)
        origin = np.stack([a.position[c] for a in actors])
        yaw = np.array([a.heading[c] for a in actors])
        speed = np.array([np.linalg.norm(a.velocity[c]) for a in actors])
        for i, actor in enumerate(actors):
            vel = actor.velocity[c]
            direction = np.arctan2(vel[1], vel[0]) if speed[i] > 1.0 else yaw[i]
            goal_paths, counts = generate_goal_paths(
                index, origin[i], yaw[i], direction, speed[i], t * dt, cfg.paths
            )
            self.summary.paths.add(counts)
            for j, goal in enumerate(goal_paths):
                paths[i, j] = to_frame(goal.points, origin[i], yaw[i])
                mask[i, j] = True
                map_free[i, j] = goal.is_map_free
                if goal.lane_ids:
                    limit = scenario.lanes[goal.lane_ids[0]].speed_limit
                    speed_limit[i, j] = np.nan if limit is None else limit
                    positions = [p for lane in goal.lane_ids for p in stops.get(lane, [])]
                    if positions:
                        local = to_frame(np.stack(positions), origin[i], yaw[i])
                        along, _, _ = project_onto_polylines(local, paths[i, j])
                        ahead = along - cfg.paths.behind
                        ahead = ahead[ahead > 0]
                        if len(ahead):
                            stop_distance[i, j] = ahead.min()

        def frame(values: np.ndarray) -> np.ndarray:
            return to_frame(values, origin[:, None], yaw[:, None])

        position = np.stack([a.position[c - h : c + t + 1] for a in actors])
        heading = np.stack([a.heading[c - h : c + t + 1] for a in actors])
        velocity = np.stack([a.velocity[c - h : c + t + 1] for a in actors])
        local = frame(position)
        history, future = local[:, : h + 1], local[:, h + 1 :]
        rel_heading = wrap_angle(heading - yaw[:, None])
        speeds = np.linalg.norm(velocity, axis=-1)
        accel = (speeds[:, h] - speeds[:, h - k]) / (k * dt)
        yaw_rate = wrap_angle(heading[:, h] - heading[:, h - k]) / (k * dt)

        future_heading = rel_heading[:, h + 1 :]
        times = dt * np.arange(1, t + 1)
        rollout = zero_jerk_rollout(speed, accel, times)
        # Both projections only need the paths up to a little past the farthest point.
        travelled = np.linalg.norm(np.diff(local[:, h:], axis=1), axis=-1).sum(-1)
        reach = max(travelled.max(), rollout[:, -1, 0].max()) + cfg.paths.behind + 20.0
        near = paths[:, :, : min(num_points, int(np.ceil(reach / cfg.paths.spacing)) + 2)]
        along, cross, path_heading = project_onto_polylines(
            np.broadcast_to(future[:, None], (a_count, num_goals, t, 2)), near
        )
        heading_error = np.abs(wrap_angle(future_heading[:, None] - path_heading))
        fits = (np.abs(cross).max(-1) <= cfg.match_distance) & (
            heading_error.max(-1) <= cfg.match_heading
        )
        match = fits & mask & ~map_free
        no_lane_match = ~match.any(-1)
        match |= map_free & no_lane_match[:, None]
        self.summary.map_free_labels += int(no_lane_match.sum())

        edge_along, edge_cross, _ = project_onto_polylines(
            np.broadcast_to(rollout[:, None], (a_count, num_goals, t, 2)), near
        )
        edge = np.stack([edge_along - cfg.paths.behind, edge_cross], axis=-1)
        edge = edge * mask[..., None, None] / FEATURE_SCALE
        goal_features = (
            np.stack(
                [
                    _goal_features(
                        paths[i],
                        stop_distance[i],
                        map_free[i],
                        speed_limit[i],
                        cfg.goal_feature_stride,
                    )
                    for i in range(a_count)
                ]
            )
            * mask[..., None]
        )
        actor_features = np.concatenate(
            [
                np.stack([speed / FEATURE_SCALE, accel, yaw_rate], -1),
                history.reshape(a_count, -1) / FEATURE_SCALE,
                speeds[:, : h + 1] / FEATURE_SCALE,
            ],
            axis=-1,
        )
        self.summary.actors_kept += a_count
        return {
            "history": history,
            "actor_features": actor_features,
            "current_speed": speed,
            "current_accel": accel,
            "future": future,
            "future_heading": future_heading,
            "future_speed": speeds[:, h + 1 :],
            "goal_paths": paths,
            "goal_features": goal_features,
            "goal_mask": mask,
            "goal_match": match,
            "goal_is_map_free": map_free,
            "edge_features": edge,
            "origin": origin,
            "yaw": yaw,
        }


_worker_builder: SampleBuilder | None = None


def _init_worker(config: SampleConfig, history_steps: int, future_steps: int, dt: float) -> None:
    global _worker_builder
    _worker_builder = SampleBuilder(config, history_steps, future_steps, dt)


def _build_item(builder: SampleBuilder, item: Scenario | tuple[str, str]):
    """``(scene id, log id, arrays, lanes)`` of one record, or None if it yields nothing; a
    record that cannot be read or built is counted and named in the builder's summary."""
    if isinstance(item, tuple):
        builder.summary.scenarios_read += 1
        builder.summary.skip_scenario(*item)
        return None
    try:
        built = builder.build(item)
    except Exception as error:  # one bad record must never stop a long preprocessing run
        builder.summary.skip_scenario(item.id, f"{type(error).__name__}: {error}")
        return None
    return None if built is None else (item.id, item.log_id, *built)


def _build_in_worker(item: Scenario | tuple[str, str]):
    _worker_builder.summary = PreprocessSummary()
    return _build_item(_worker_builder, item), _worker_builder.summary


def build_samples(
    scenarios: Iterable[Scenario | tuple[str, str]],
    config: SampleConfig,
    history_steps: int,
    future_steps: int,
    dt: float,
    workers: int = 0,
    progress: bool = True,
) -> SampleSet:
    """Build the samples of all ``scenarios``, in ``workers`` processes when ``workers > 1``.

    ``scenarios`` may also yield ``(name, reason)`` pairs for records a dataset could not read;
    they are counted and named in the summary. A scenario whose sample building fails is
    skipped the same way, never a crash.
    """
    from tqdm.auto import tqdm

    summary = PreprocessSummary()
    if workers > 1:
        pool = mp.get_context("spawn").Pool(
            workers, _init_worker, (config, history_steps, future_steps, dt)
        )
        results = pool.imap(_build_in_worker, scenarios, chunksize=4)
    else:
        builder = SampleBuilder(config, history_steps, future_steps, dt)
        builder.summary = summary
        pool = None
        results = ((_build_item(builder, item), None) for item in scenarios)
    built = []
    try:
        for result, part in tqdm(
            results, desc="preprocessing scenarios", disable=not progress, mininterval=2.0
        ):
            if part is not None:
                summary.merge(part)
            if result is not None:
                built.append(result)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    summary.log()
    if not built:
        raise ValueError("preprocessing kept no sample: " + "; ".join(summary.lines()))
    tensors = {}
    for key in built[0][2]:
        stacked = np.concatenate([arrays[key] for _, _, arrays, _ in built])
        if stacked.dtype == np.float64:
            stacked = stacked.astype(np.float32)
        tensors[key] = torch.from_numpy(stacked)
    tensors["scene"] = torch.cat(
        [torch.full((len(arrays["history"]),), i) for i, (_, _, arrays, _) in enumerate(built)]
    )
    return SampleSet(
        tensors, [b[0] for b in built], [b[1] for b in built], [b[3] for b in built], summary
    )


@dataclass
class SampleSet:
    """All samples of a dataset as stacked tensors (first dim = sample), plus per-scene data.

    Attributes:
        tensors: name -> tensor ``[N, ...]`` (see :class:`ptnet.data.batch.Batch` for fields).
        scene_ids / log_ids: per scene; ``tensors["scene"]`` indexes them.
        scene_lanes: per scene, lane centerlines near its actors (world frame) for plots.
        summary: how preprocessing went.
    """

    tensors: dict[str, torch.Tensor]
    scene_ids: list[str]
    log_ids: list[str]
    scene_lanes: list[list[np.ndarray]]
    summary: PreprocessSummary

    def __len__(self) -> int:
        return len(self.tensors["history"])

    def sample_logs(self) -> np.ndarray:
        """Log id of every sample ``[N]``."""
        return np.asarray(self.log_ids, dtype=object)[self.tensors["scene"].numpy()]


@dataclass(frozen=True)
class FeatureDims:
    """Sizes of the net inputs: actor ``F_a``, goal ``F_g`` and flattened edge ``T * 2``."""

    actor: int
    goal: int
    edge: int


def feature_dims(samples: SampleConfig, history_steps: int, future_steps: int) -> FeatureDims:
    """The feature sizes the sample builder produces for this data config."""
    return FeatureDims(
        actor_feature_dim(history_steps), goal_feature_dim(samples), 2 * future_steps
    )
