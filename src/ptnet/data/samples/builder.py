"""Sample building: actors, goal paths, labels and encoder features from scenarios.

One sample is one actor of one scenario, expressed in its actor frame (origin at its current
position, x along its current heading, y to its left). Everything an actor needs is stored as
fixed-shape arrays, goals padded to ``paths.max_paths`` with a mask, so a batch is one indexing
operation on stacked tensors. The goal paths and their labels are built by
:mod:`ptnet.data.samples.goals` (the labels follow :mod:`ptnet.data.samples.labels`), the
features follow :mod:`ptnet.data.features`.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch

from ptnet.contracts.fallback import FALLBACK_REASONS
from ptnet.contracts.goal_frame import goal_frame
from ptnet.contracts.leader import LeaderState, no_leaders
from ptnet.data.features import (
    FEATURE_SCALE,
    goal_node_features,
    interaction_columns,
)
from ptnet.data.geometry import project_onto_polylines, to_frame, wrap_angle
from ptnet.data.goal_paths import LaneIndex
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.goals import Goals, goal_labels, goal_paths
from ptnet.data.samples.interaction import (
    conflicts_on_paths,
    leaders_on_paths,
    project_onto_paths,
)
from ptnet.data.samples.labels import LABEL_KINDS
from ptnet.data.samples.population import (
    NOT_EVALUATED,
    PRIMARY,
    benchmark_group,
    category,
    history_fallback,
    lane_fallback,
    moving_exclusion,
    primary_and_secondary,
    standing,
)
from ptnet.data.samples.scene import scene_context
from ptnet.data.samples.store import SampleSet, SampleShard, stack_shards
from ptnet.data.samples.summary import PreprocessSummary
from ptnet.data.scenario import Scenario
from ptnet.metrics.feasibility import feasibility_violations


def zero_jerk_rollout(speed: np.ndarray, accel: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Constant-acceleration rollouts ``[A, T, 2]`` along +x of the actor frame.

    ``speed`` and ``accel`` are ``[A]`` (m/s, m/s^2); a decelerating actor stops and stays.
    """
    stop_time = np.where(accel < 0, speed / np.maximum(-accel, 1e-6), np.inf)
    t = np.minimum(times[None, :], stop_time[:, None])
    x = speed[:, None] * t + 0.5 * accel[:, None] * t**2
    return np.stack([x, np.zeros_like(x)], axis=-1)


class SampleBuilder:
    """Turns scenarios into actor samples (numpy), accumulating a :class:`PreprocessSummary`.

    Every scenario yields the training actors (where its future is recorded) and the
    evaluated ones (``config.population``, from the history alone; see :meth:`build`). With
    ``with_future=False`` (prediction from scenarios that end at the current step), or on a
    scenario whose future is not recorded, only the evaluated actors are built: their
    ground-truth fields (``future``, ``future_heading``, ``future_speed``) hold the current
    state or zeros and ``goal_match`` is all False.
    """

    def __init__(
        self,
        config: SampleConfig,
        history_steps: int,
        future_steps: int,
        dt: float,
        with_future: bool = True,
    ):
        self.config = config
        self.with_future = with_future
        self.history_steps = history_steps
        self.future_steps = future_steps
        self.dt = dt
        self.summary = PreprocessSummary()
        self.derivative_steps = max(1, min(history_steps, int(round(0.5 / dt))))

    def build(self, scenario: Scenario) -> tuple[dict[str, np.ndarray], list[np.ndarray]] | None:
        """Samples of one scenario and its lane centerlines near the actors, or None if it
        has no usable actor or must be skipped (counted in the summary).

        The samples are the training actors (the filter below; only where the scenario
        records the future) and the evaluated ones (:mod:`ptnet.data.samples.population`,
        chosen from the history alone); a scenario without a future yields evaluated actors
        only, for prediction."""
        self.summary.scenarios_read += 1
        self.summary.add_repairs(scenario.repairs)
        c, h, t = scenario.current_index, self.history_steps, self.future_steps
        if abs(scenario.dt - self.dt) > 1e-6:
            self.summary.skip_scenario(scenario.id, f"dt {scenario.dt} s != configured {self.dt}")
            return None
        if c - h < 0 or c >= scenario.num_steps:
            self.summary.skip_scenario(scenario.id, "window exceeds the recorded steps")
            return None
        recorded_future = self.with_future and c + t < scenario.num_steps
        if self.with_future and not recorded_future:
            self.summary.scenarios_without_future += 1
        self.summary.actors_seen += len(scenario.tracks)
        training = self._training_actors(scenario) if recorded_future else []
        groups = self._evaluated_actors(scenario)
        training_ids = {track.id for track in training}  # track ids are unique in a scenario
        rows = [t for t in scenario.tracks if t.id in training_ids or t.id in groups]
        if not rows:
            return None
        trainable = np.array([track.id in training_ids for track in rows])
        population = np.array([groups.get(track.id, NOT_EVALUATED) for track in rows], np.int8)
        has_future = np.array(
            [recorded_future and bool(np.all(track.valid[c + 1 : c + t + 1])) for track in rows]
        )
        fallback = np.array(
            [history_fallback(track, c, h, self.dt, self.config) for track in rows], np.int8
        )
        standing_now = np.array([standing(track, c, h, self.config) for track in rows])
        arrays = self._build_actors(scenario, rows, trainable, has_future, fallback, standing_now)
        arrays["trainable"] = trainable
        arrays["population"] = population
        arrays["has_future"] = has_future
        arrays["category"] = np.array([category(track) for track in rows], np.int8)
        if self.config.scene.enabled:
            scene_fields, counts = scene_context(
                scenario,
                rows,
                arrays["origin"],
                arrays["yaw"],
                h,
                self.config.scene_lane_radius,
                self.config.scene,
            )
            arrays.update(scene_fields)
            self.summary.scene.update(counts)
        self._count_population(scenario, arrays, standing_now)
        return arrays, self._scene_lanes(scenario, rows)

    def _training_actors(self, scenario: Scenario) -> list:
        """The actors the training filter keeps from a scenario whose future is recorded,
        each drop counted."""
        c, h, t = scenario.current_index, self.history_steps, self.future_steps
        window = slice(c - h, c + t + 1)
        actors = []
        for track in scenario.tracks:
            if track.type not in self.config.actor_types:
                self.summary.actors_dropped["other_type"] += 1
            elif not track.predict:
                self.summary.actors_dropped["not_to_predict"] += 1
            elif not np.all(track.valid[window]):
                self.summary.actors_dropped["incomplete_track"] += 1
            elif np.max(np.linalg.norm(np.diff(track.position[window], axis=0), axis=1)) > (
                self.config.max_step_speed * self.dt
            ):
                self.summary.actors_dropped["teleport"] += 1
            elif np.max(np.linalg.norm(track.position[window] - track.position[c], axis=1)) < (
                self.config.min_motion
            ):
                self.summary.actors_dropped["parked"] += 1
            else:
                actors.append(track)
        return self._check_ground_truth(scenario, actors)

    def _evaluated_actors(self, scenario: Scenario) -> dict[str, int]:
        """Track id -> :data:`PRIMARY` or :data:`SECONDARY` of the evaluated actors observed at
        the current step, from the history alone. Population ``moving``: the tracks
        :func:`moving_exclusion` keeps, the others counted by reason. A focal population whose
        scenario has no focal track, or whose focal track is not observed now, is counted and
        named."""
        c, population = scenario.current_index, self.config.population
        if population == "moving":
            groups = {}
            for track in scenario.tracks:
                excluded = moving_exclusion(track, c, self.history_steps, self.config)
                if excluded:
                    self.summary.not_evaluated[excluded] += 1
                else:
                    groups[track.id] = PRIMARY
            return groups
        groups = {}
        for track in scenario.tracks:
            group = benchmark_group(track, population)
            if group == NOT_EVALUATED:
                continue
            if track.valid[c]:
                groups[track.id] = group
            elif track.focal:
                self.summary.note_population(scenario.id, "focal track not observed now")
            else:
                self.summary.population_problems["track to predict not observed now"] += 1
        if population == "focal" and not any(track.focal for track in scenario.tracks):
            self.summary.note_population(scenario.id, "no focal track")
        return groups

    def _count_population(
        self, scenario: Scenario, arrays: dict[str, np.ndarray], standing_now: np.ndarray
    ) -> None:
        """Count the evaluated actors of one scenario by group and fallback reason, and those
        standing now (``standing_now [A]``) that the model serves."""
        summary, evaluated = self.summary, arrays["population"] != NOT_EVALUATED
        if not evaluated.any():
            return
        summary.evaluated_scenarios += 1
        primary, secondary = primary_and_secondary(self.config.population)
        summary.evaluated[primary] += int((arrays["population"] == PRIMARY).sum())
        if secondary:  # the second population holds the primary one (focal + scored)
            summary.evaluated[secondary] += int(evaluated.sum())
        summary.evaluated_without_future += int((evaluated & ~arrays["has_future"]).sum())
        served = evaluated & standing_now & (arrays["fallback"] == 0)
        summary.evaluated_standing_served += int(served.sum())
        for reason in arrays["fallback"][evaluated]:
            if reason:
                summary.fallbacks[FALLBACK_REASONS[reason]] += 1

    def _check_ground_truth(self, scenario: Scenario, actors: list) -> list:
        """Count the actors whose ground-truth future violates the feasibility limits, and
        drop them when the config says so."""
        if not actors:
            return actors
        c, t = scenario.current_index, self.future_steps
        origin = np.stack([a.position[c] for a in actors])
        yaw = np.array([a.heading[c] for a in actors])
        future = to_frame(
            np.stack([a.position[c + 1 : c + t + 1] for a in actors]), origin[:, None], yaw[:, None]
        )
        heading = wrap_angle(
            np.stack([a.heading[c + 1 : c + t + 1] for a in actors]) - yaw[:, None]
        )
        violations = feasibility_violations(
            torch.from_numpy(future),
            torch.from_numpy(heading),
            torch.zeros(len(actors), 2, dtype=torch.float64),
            torch.zeros(len(actors), dtype=torch.float64),
            self.dt,
        )
        violates = torch.stack(list(violations.values())).any(0).numpy()
        self.summary.ground_truth_checked += len(actors)
        for key, value in violations.items():
            self.summary.ground_truth_violations[key] += int(value.sum())
        self.summary.ground_truth_violations["any"] += int(violates.sum())
        if not self.config.drop_infeasible_ground_truth:
            return actors
        self.summary.actors_dropped["infeasible_ground_truth"] += int(violates.sum())
        return [actor for actor, bad in zip(actors, violates, strict=True) if not bad]

    def _scene_lanes(self, scenario: Scenario, actors: list) -> list[np.ndarray]:
        centre = np.stack([a.position[scenario.current_index] for a in actors])
        keep = []
        for lane in scenario.lanes.values():
            d = np.linalg.norm(lane.centerline[:, None] - centre[None], axis=-1)
            if d.min() <= self.config.scene_lane_radius:
                keep.append(lane.centerline.astype(np.float32))
        return keep

    def _build_actors(
        self,
        scenario: Scenario,
        actors: list,
        trainable: np.ndarray,
        has_future: np.ndarray,
        fallback: np.ndarray,
        standing_now: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """The sample arrays of ``actors`` (A tracks of ``scenario`` observed at the current
        step), in their actor frames: history, features, goal paths and labels.

        Args:
            trainable: ``[A]`` the training filter kept the actor (its labels are counted).
            has_future: ``[A]`` its future is recorded (else the future fields hold the
                current state, no goal matches and label ``no_future``).
            fallback: ``[A]`` :data:`FALLBACK_REASONS` indices, updated in place for the
                actors with no lane path (:func:`lane_fallback`).
            standing_now: ``[A]`` the actor stands now, by its history.
        """
        c, h, t, dt = scenario.current_index, self.history_steps, self.future_steps, self.dt
        index = LaneIndex(scenario, self.config.default_lane_width)
        position, heading, velocity = (
            np.stack(
                [
                    self._window(a, name, c, future)
                    for a, future in zip(actors, has_future, strict=True)
                ]
            )
            for name in ("position", "heading", "velocity")
        )
        origin, yaw, speed, yaw_rate = self._current_state(position, heading, velocity)
        goals = goal_paths(
            scenario, index, actors, origin, yaw, speed, yaw_rate, self.config, t * dt, self.summary
        )
        no_lane = ~(goals.mask & ~goals.map_free).any(-1)
        lane_fallback(fallback, no_lane, standing_now)
        local = to_frame(position, origin[:, None], yaw[:, None])
        history, future = local[:, : h + 1], local[:, h + 1 :]
        future_heading = wrap_angle(heading - yaw[:, None])[:, h + 1 :]
        speeds = np.linalg.norm(velocity, axis=-1)
        k = self.derivative_steps
        accel = (speeds[:, h] - speeds[:, h - k]) / (k * dt)
        rollout = zero_jerk_rollout(speed, accel, dt * np.arange(1, t + 1))
        travelled = np.linalg.norm(np.diff(local[:, h:], axis=1), axis=-1).sum(-1)
        frame = goal_frame(torch.from_numpy(goals.paths.astype(np.float32)))
        near = self._near_paths(goals.paths, np.maximum(travelled, rollout[:, -1, 0]))
        future_world = position[:, h + 1 :]
        match, label_kind = goal_labels(
            index, future_world, future, future_heading, near, goals, has_future, self.config, dt
        )
        self.summary.map_free_labels += int(
            (label_kind[trainable] >= LABEL_KINDS.index("off_map")).sum()
        )
        self.summary.label_kinds.update(LABEL_KINDS[kind] for kind in label_kind[trainable])
        a_count = len(actors)
        self.summary.actors_kept += int(trainable.sum())
        return {
            "history": history,
            "actor_features": np.concatenate(
                [
                    np.stack([speed / FEATURE_SCALE, accel, yaw_rate], -1),
                    history.reshape(a_count, -1) / FEATURE_SCALE,
                    speeds[:, : h + 1] / FEATURE_SCALE,
                ],
                axis=-1,
            ),
            "current_speed": speed,
            "current_accel": accel,
            "future": future,
            "future_exact": future,
            "future_heading": future_heading,
            "future_speed": np.where(has_future[:, None], speeds[:, h + 1 :], 0.0),
            "goal_paths": goals.paths,
            **self._goal_features(scenario, actors, origin, yaw, goals),
            "goal_mask": goals.mask,
            "goal_match": match,
            "goal_is_map_free": goals.map_free,
            "goal_is_lane_change": goals.lane_change,
            "goal_lane_width": goals.lane_width,
            "goal_normals": frame.normals.numpy(),
            "goal_stations": frame.stations.numpy(),
            "goal_start_offset": frame.start_offset.numpy(),
            "label_kind": label_kind,
            "edge_features": self._edge_features(
                rollout, self._near_paths(goals.paths, rollout[:, -1, 0]), goals.mask
            ),
            "origin": origin,
            "yaw": yaw,
            "fallback": fallback,
            "track_id": [actor.id for actor in actors],
        }

    def _current_state(
        self, position: np.ndarray, heading: np.ndarray, velocity: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position ``[A, 2]`` (metres), heading, speed and yaw rate ``[A]`` (radians, m/s,
        rad/s over the last ``derivative_steps``) at the current step, from the windows
        ``position [A, W, 2]``, ``heading [A, W]`` and ``velocity [A, W, 2]``."""
        h, k = self.history_steps, self.derivative_steps
        yaw = heading[:, h]
        yaw_rate = wrap_angle(yaw - heading[:, h - k]) / (k * self.dt)
        return position[:, h], yaw, np.linalg.norm(velocity[:, h], axis=-1), yaw_rate

    def _window(self, track, name: str, c: int, future: bool) -> np.ndarray:
        """History, current step ``c`` and future of one of ``track``'s fields ``[T, ...]``.
        A history step the track was not observed at holds the next observed state; without
        a ``future``, the current state is held."""
        h, t = self.history_steps, self.future_steps
        values = getattr(track, name)
        past = values[c - h : c + 1]
        observed = track.valid[c - h : c + 1]
        if not observed.all():
            steps = np.where(observed, np.arange(h + 1), h)
            past = past[np.minimum.accumulate(steps[::-1])[::-1]]
        ahead = values[c + 1 : c + t + 1] if future else np.repeat(values[c : c + 1], t, 0)
        return np.concatenate([past, ahead])

    def _near_paths(self, paths: np.ndarray, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``paths [A, G, P, 2]`` cut to the points a projection of what lies ``distance [A]``
        metres ahead of each actor needs (a little past it): the paths of the actor that needs
        the most, and ``[A, 1]`` how many points of them are each actor's (the
        ``num_points`` of :func:`project_onto_polylines`), so that no actor's cut depends on
        another's. Cut with the ground truth's travelled distance for the labels, with the
        rollout's alone for the edge features (inputs)."""
        cfg = self.config.paths
        reach = distance + cfg.behind + 20.0
        points = np.minimum(cfg.num_points, np.ceil(reach / cfg.spacing).astype(int) + 2)
        return paths[:, :, : points.max()], points[:, None]

    def _edge_features(
        self, rollout: np.ndarray, near: tuple[np.ndarray, np.ndarray], mask: np.ndarray
    ) -> np.ndarray:
        """``[A, G, T, 2]`` the zero-jerk ``rollout [A, T, 2]`` projected onto each goal path
        (``near``, cut to the rollout's reach by :meth:`_near_paths`; along from the path's
        actor point, across; scaled by FEATURE_SCALE), zero for padding."""
        a_count, num_goals = mask.shape
        paths, num_points = near
        edge_along, edge_cross, _ = project_onto_polylines(
            np.broadcast_to(rollout[:, None], (a_count, num_goals, rollout.shape[1], 2)),
            paths,
            num_points,
        )
        edge = np.stack([edge_along - self.config.paths.behind, edge_cross], axis=-1)
        return edge * mask[..., None, None] / FEATURE_SCALE

    def _interaction(
        self, scenario: Scenario, actors: list, origin: np.ndarray, yaw: np.ndarray, goals: Goals
    ) -> tuple[LeaderState, np.ndarray]:
        """The nearest other actor ahead on every goal path (:func:`leaders_on_paths`, ``[A, G]``
        each) and ``[A, G, 4]`` the actors about to enter its junction conflict area
        (:func:`conflicts_on_paths`), from the tracks observed at the current step. Counted in
        the summary."""
        cfg = self.config
        c, k = scenario.current_index, self.derivative_steps
        observed = [t for t in scenario.tracks if t.valid[c]]
        position = np.array([t.position[c] for t in observed]).reshape(-1, 2)
        velocity = np.array([t.velocity[c] for t in observed]).reshape(-1, 2)
        past = np.array(
            [t.velocity[c - k] if t.valid[c - k] else (np.nan, np.nan) for t in observed]
        ).reshape(-1, 2)
        zero = np.zeros(2)
        leaders, conflicts = [], []
        for i, actor in enumerate(actors):
            others = np.array([t is not actor for t in observed], bool)
            local_position = to_frame(position[others], origin[i], yaw[i])
            local_velocity = to_frame(velocity[others], zero, yaw[i])
            on_paths = project_onto_paths(goals.paths[i], local_position)
            leaders.append(
                leaders_on_paths(
                    goals.paths[i],
                    goals.mask[i],
                    on_paths,
                    local_velocity,
                    to_frame(past[others], zero, yaw[i]),
                    cfg.paths.behind,
                    cfg.leader_reach,
                    cfg.leader_lateral,
                    k * self.dt,
                )
            )
            conflicts.append(
                conflicts_on_paths(
                    goals.paths[i],
                    goals.conflict_area[i],
                    on_paths,
                    local_position,
                    local_velocity,
                    cfg.paths.behind,
                    cfg.leader_reach,
                    cfg.leader_lateral,
                    cfg.conflict_horizon,
                    cfg.conflict_radius,
                )
            )
        leaders = LeaderState(*(np.stack(values) for values in zip(*leaders, strict=True)))
        conflicts = np.stack(conflicts)
        summary = self.summary
        summary.interaction_paths += int(goals.mask.sum())
        summary.paths_with_leader += int(leaders.present.sum())
        summary.paths_with_conflict_area += int((conflicts[..., 1] > 0).sum())
        summary.paths_with_conflict += int((conflicts[..., 3] > 0).sum())
        if not any(lane.in_intersection is not None for lane in scenario.lanes.values()):
            summary.scenarios_without_intersections += 1
        return leaders, conflicts

    def _goal_features(
        self, scenario: Scenario, actors: list, origin: np.ndarray, yaw: np.ndarray, goals: Goals
    ) -> dict[str, np.ndarray]:
        """``goal_features [A, G, F_g]`` (:func:`goal_node_features`, zero for padding; with
        ``config.interaction`` the interaction columns of :meth:`_interaction`) and the leader
        fields ``leader_gap``, ``leader_speed``, ``leader_accel``, ``leader_present [A, G]``
        in physical units (no leader on any path without ``config.interaction``)."""
        if self.config.interaction:
            leaders, conflicts = self._interaction(scenario, actors, origin, yaw, goals)
            interaction = interaction_columns(leaders, conflicts)
        else:
            leaders, interaction = no_leaders(goals.mask.shape, self.config.leader_reach), None
        features = [
            goal_node_features(
                goals.paths[i],
                goals.stop_distance[i],
                goals.map_free[i],
                goals.lane_change[i],
                goals.speed_limit[i],
                self.config.goal_feature_stride,
                None if interaction is None else interaction[i],
            )
            for i in range(len(goals.mask))
        ]
        return {
            "goal_features": np.stack(features) * goals.mask[..., None],
            "leader_gap": leaders.gap,
            "leader_speed": leaders.speed,
            "leader_accel": leaders.accel,
            "leader_present": leaders.present,
        }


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


def build_shard(
    builder: SampleBuilder, scenarios: Iterable[Scenario | tuple[str, str]]
) -> SampleShard:
    """Build ``scenarios`` (or ``(name, reason)`` records) with ``builder``; failures are
    skipped and counted, never raised. The builder's summary is reset first."""
    builder.summary = PreprocessSummary()
    built = [b for b in (_build_item(builder, item) for item in scenarios) if b is not None]
    shard = SampleShard(summary=builder.summary)
    if built:
        shard.scene_ids = [b[0] for b in built]
        shard.log_ids = [b[1] for b in built]
        shard.scene_lanes = [b[3] for b in built]
        shard.track_ids = [track for b in built for track in b[2].pop("track_id")]
        shard.arrays = {key: np.concatenate([b[2][key] for b in built]) for key in built[0][2]}
        shard.arrays["scene"] = np.concatenate(
            [np.full(len(b[2]["history"]), i) for i, b in enumerate(built)]
        )
    return shard


def build_samples(
    scenarios: Iterable[Scenario | tuple[str, str]],
    config: SampleConfig,
    history_steps: int,
    future_steps: int,
    dt: float,
    with_future: bool = True,
) -> SampleSet:
    """The samples of scenarios in memory, built in this process (datasets on disk go through
    the sharded, parallel cache of :mod:`ptnet.data.cache`); ``with_future`` as in
    :class:`SampleBuilder`.

    ``scenarios`` may also yield ``(name, reason)`` pairs for records that could not be read;
    they are counted and named in the summary, as are scenarios whose building fails.
    """
    builder = SampleBuilder(config, history_steps, future_steps, dt, with_future)
    return stack_shards([build_shard(builder, scenarios)])
