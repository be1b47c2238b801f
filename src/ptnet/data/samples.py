"""Sample building: actors, goal paths, labels and encoder features from scenarios.

One sample is one actor of one scenario, expressed in its actor frame (origin at its current
position, x along its current heading, y to its left). Everything an actor needs is stored as
fixed-shape arrays, goals padded to ``paths.max_paths`` with a mask, so a batch is one indexing
operation on stacked tensors.

Labels (the paper takes GoalNet's labelling; this rule deviates from a plain lateral threshold
so that it fits how real drivers keep their lanes, see ``python -m ptnet.calibrate``): a lane path
*fits* the future when

* the future heading agrees with the path's direction within ``match_heading`` at every step,
* and, for a path of the actor's own lanes, every future point stays within ``match_distance``
  of it (a corridor wide enough for a driver who cuts a corner by 2 m or drifts within the
  lane, narrower than the 3.5 m to the next lane's centreline), or, for a lane-change path, the
  future ends on it: its mean distance over the last second is within
  ``lane_change_end_distance``.

The labels are the fitting paths whose end offset (mean distance over the last second) is within
``match_margin`` of the best fitting path's: branches that share their geometry over the horizon
are all labelled, and a vehicle that changes lanes is labelled with the lane it enters, not the
one it leaves. The map-free path is the label only when no lane path fits; each such actor is
counted under one reason (:data:`LABEL_KINDS`): its future leaves the map (a point farther than
``off_map_distance`` from every lane centreline), it has no lane nearby, or its lanes fail the
heading or the lateral test.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import torch

from ptnet.data.geometry import (
    polyline_curvature,
    project_onto_polylines,
    to_frame,
    wrap_angle,
)
from ptnet.data.paths import LaneIndex, PathConfig, PathCounts, generate_goal_paths
from ptnet.data.scenario import Repair, Scenario
from ptnet.metrics.feasibility import VIOLATION_KEYS, feasibility_violations

log = logging.getLogger(__name__)

LABEL_KINDS = ("lane", "lane_change", "off_map", "no_lane", "heading", "lateral", "no_future")
"""What labels an actor (``label_kind`` of a sample indexes this): a lane path of its own lanes,
a lane-change path, or the map-free path, because the future leaves the map, no lane is near
the actor, the lanes' directions disagree with the future's heading, or the future strays
laterally from them; ``no_future`` for samples built without a future."""


def lane_label_share_on_map(counts: Mapping[str, int]) -> tuple[int, float | None]:
    """From actor counts per label kind: the actors with a future that stays on the map, and
    the share of them with a lane label, lane changes included (None when there are none)."""
    on_map = sum(counts[k] for k in LABEL_KINDS if k not in ("no_future", "off_map"))
    lane = counts["lane"] + counts["lane_change"]
    return on_map, (lane / on_map if on_map else None)


END_SECONDS = 1.0
"""The end offset of a future from a path is its mean distance over this last stretch (s)."""

MAP_FREE_MIN_SPEED = 2.0
"""m/s: the map-free arc's curvature is the yaw rate over the speed, the speed taken at least
this (a slow actor's yaw rate says little about its path)."""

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
        max_step_speed: an actor that moves faster than this (m/s) between two consecutive
            steps of the window has a teleport jump (a tracking error: an id switch, a bad
            detection) and is dropped, counted as ``teleport``; 70 m/s is 7 m per 0.1 s step.
        match_distance: largest distance of the future from a fitting path of the actor's own
            lanes (the lane corridor; see the module docstring).
        match_heading: largest heading difference of the future from a fitting path.
        lane_change_end_distance: largest end offset of the future from a fitting
            lane-change path.
        match_margin: the labels are the fitting paths whose end offset is within this of the
            best fitting path's.
        off_map_distance: a future point farther than this from every lane centreline has
            left the map.
        goal_feature_stride: every this many path points enter the goal-node features.
        scene_lane_radius: lanes within this distance of a scenario's actors are kept for plots.
        drop_infeasible_ground_truth: drop (and count) actors whose ground-truth future
            violates a feasibility limit (:data:`ptnet.metrics.feasibility.DEFAULT_LIMITS`), as
            the paper did for noisy real tracks; the rates are counted in the summary either way.
        paths: goal-path generation.
    """

    actor_types: tuple[str, ...] = ("vehicle",)
    min_motion: float = 2.0
    max_step_speed: float = 70.0
    match_distance: float = 2.5
    match_heading: float = 0.6
    lane_change_end_distance: float = 1.5
    match_margin: float = 0.5
    off_map_distance: float = 4.0
    goal_feature_stride: int = 5
    scene_lane_radius: float = 60.0
    drop_infeasible_ground_truth: bool = False
    paths: PathConfig = field(default_factory=PathConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "actor_types", tuple(self.actor_types))
        if self.min_motion < 0:
            raise ValueError(f"data.samples.min_motion must be >= 0, got {self.min_motion}")
        if not self.max_step_speed > 0:
            raise ValueError(
                f"data.samples.max_step_speed must be > 0 m/s, got {self.max_step_speed}"
            )
        for name in ("match_distance", "match_heading", "lane_change_end_distance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"data.samples.{name} must be > 0, got {getattr(self, name)}")
        for name in ("match_margin", "off_map_distance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"data.samples.{name} must be >= 0, got {getattr(self, name)}")
        if self.goal_feature_stride < 1:
            raise ValueError("data.samples.goal_feature_stride must be >= 1")


@dataclass
class PreprocessSummary:
    """What preprocessing read, kept and dropped, and why. Logged after every build.

    ``map_repairs`` maps the detail of each :class:`~ptnet.data.scenario.Repair` the converters
    reported to ``(kind, count)``; keyed by detail, a map file shared by many scenarios counts
    once.
    """

    scenarios_read: int = 0
    scenarios_skipped: Counter = field(default_factory=Counter)
    skipped_names: list[str] = field(default_factory=list)
    actors_seen: int = 0
    actors_kept: int = 0
    actors_dropped: Counter = field(default_factory=Counter)
    paths: PathCounts = field(default_factory=PathCounts)
    map_free_labels: int = 0
    label_kinds: Counter = field(default_factory=Counter)
    ground_truth_checked: int = 0
    ground_truth_violations: Counter = field(default_factory=Counter)
    map_repairs: dict[str, tuple[str, int]] = field(default_factory=dict)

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
        self.label_kinds.update(other.label_kinds)
        self.ground_truth_checked += other.ground_truth_checked
        self.ground_truth_violations.update(other.ground_truth_violations)
        self.map_repairs.update(other.map_repairs)

    def add_repairs(self, repairs: Iterable[Repair]) -> None:
        """Note the map repairs of a scenario (a detail seen before is not counted again)."""
        for repair in repairs:
            self.map_repairs[repair.detail] = (repair.kind, repair.count)

    def skip_scenario(self, name: str, reason: str) -> None:
        self.scenarios_skipped[reason] += 1
        self.skipped_names.append(f"{name}: {reason}")

    def lines(self) -> list[str]:
        repaired = Counter()
        for kind, count in self.map_repairs.values():
            repaired[kind] += count
        out = [
            f"scenarios read: {self.scenarios_read}, "
            f"skipped: {sum(self.scenarios_skipped.values())}"
            + "".join(f", {k}: {v}" for k, v in sorted(self.scenarios_skipped.items())),
            f"actors seen: {self.actors_seen}, kept: {self.actors_kept}"
            + "".join(f", dropped {k}: {v}" for k, v in sorted(self.actors_dropped.items())),
            f"map-based paths: {self.paths.map_paths} (lane changes: "
            f"{self.paths.lane_change_paths}), capped: {self.paths.capped_paths}, "
            f"degenerate dropped: {self.paths.degenerate_paths}, actors with no lane nearby "
            f"(map-free path only): {self.paths.actors_without_lane}, "
            f"map-free labels: {self.map_free_labels}",
            self.label_line(),
            f"ground truth of {self.ground_truth_checked} moving actors violating the "
            "feasibility limits: "
            + ", ".join(
                f"{key} {self.ground_truth_violation_rate(key):.2%}"
                for key in (*VIOLATION_KEYS, "any")
            ),
            f"map elements dropped by the converter: {sum(repaired.values())}"
            + "".join(f", {k}: {v}" for k, v in sorted(repaired.items())),
        ]
        out += [f"skipped {name}" for name in self.skipped_names[:20]]
        if len(self.skipped_names) > 20:
            out.append(f"... and {len(self.skipped_names) - 20} more skipped scenarios")
        details = sorted(self.map_repairs)
        out += [f"repaired {detail}" for detail in details[:20]]
        if len(details) > 20:
            out.append(f"... and {len(details) - 20} more repairs")
        return out

    def label_line(self) -> str:
        """Shares of the labelled actors by :data:`LABEL_KINDS`, and the lane-label share of
        the actors whose future stays on the map."""
        total = sum(self.label_kinds[k] for k in LABEL_KINDS if k != "no_future")
        on_map, lane_share = lane_label_share_on_map(self.label_kinds)
        shares = ", ".join(
            f"{kind} {self.label_kinds[kind] / max(1, total):.1%}"
            for kind in LABEL_KINDS
            if kind != "no_future"
        )
        return (
            f"labels of {total} actors: {shares}; lane labels (lane changes included) of the "
            f"{on_map} whose future stays on the map: {lane_share or 0.0:.1%}"
        )

    def ground_truth_violation_rate(self, key: str) -> float:
        """Share of checked ground-truth futures violating limit ``key`` (or ``"any"``)."""
        return self.ground_truth_violations[key] / max(1, self.ground_truth_checked)

    def log(self) -> None:
        for line in self.lines():
            log.info("preprocessing: %s", line)


def _goal_features(
    paths: np.ndarray,
    stop_distance: np.ndarray,
    is_map_free: np.ndarray,
    is_lane_change: np.ndarray,
    speed_limit: np.ndarray,
    stride: int,
) -> np.ndarray:
    """``[G, F_g]`` goal-node features (scaled by :data:`FEATURE_SCALE`): sampled geometry,
    curvature, distance to the next stop control, has-stop, map-free, lane-change, speed limit,
    has-limit."""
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
                    is_lane_change,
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
    return 3 * points + 6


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


def label_goals(
    cross: np.ndarray,
    heading_error: np.ndarray,
    lane_mask: np.ndarray,
    lane_change: np.ndarray,
    off_map: np.ndarray,
    config: SampleConfig,
    end_steps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The lane-path labels of A actors with G goals by the module's rule, and what labels
    each actor.

    Args:
        cross: ``[A, G, T]`` signed distance of every future point from every path, metres.
        heading_error: ``[A, G, T]`` absolute heading difference, radians.
        lane_mask: ``[A, G]`` the real lane paths (no padding, no map-free path).
        lane_change: ``[A, G]`` the lane-change paths among them.
        off_map: ``[A]`` the futures that leave the map.
        config: the thresholds.
        end_steps: steps of the last stretch the end offset is averaged over.

    Returns:
        ``match [A, G]`` (lane paths only; the caller adds the map-free label) and
        ``label_kind [A]`` indices into :data:`LABEL_KINDS`.
    """
    distance = np.abs(cross)
    heading_fits = (heading_error.max(-1) <= config.match_heading) & lane_mask
    end_offset = distance[..., -end_steps:].mean(-1)
    lateral_fits = np.where(
        lane_change,
        end_offset <= config.lane_change_end_distance,
        distance.max(-1) <= config.match_distance,
    )
    fits = heading_fits & lateral_fits
    best = np.where(fits, end_offset, np.inf).min(-1, keepdims=True)
    match = fits & (end_offset <= best + config.match_margin)
    kind = np.select(
        [
            (match & ~lane_change).any(-1),
            match.any(-1),
            off_map,
            ~lane_mask.any(-1),
            (lateral_fits & lane_mask).any(-1),
        ],
        [LABEL_KINDS.index(k) for k in ("lane", "lane_change", "off_map", "no_lane", "heading")],
        LABEL_KINDS.index("lateral"),
    )
    return match, kind


OFF_MAP_SEGMENT_CHUNK = 4096
"""Lane segments measured at once by :func:`future_off_map`."""


def future_off_map(
    index: LaneIndex, future: np.ndarray, near_lane: np.ndarray, off_map_distance: float
) -> np.ndarray:
    """``[A]`` True where a future ``[A, T, 2]`` (world, metres) has a point farther than
    ``off_map_distance`` from every lane centreline of the scenario (any direction).

    ``near_lane [A, T]`` marks the points already known to be that close to a lane (to one of
    the actor's lane paths); only the others are measured against the whole map.
    """
    far = np.zeros(future.shape[:2], bool)
    points = future[~near_lane]
    if len(points) == 0:
        return far.any(-1)
    if len(index.seg_lane) == 0:
        far[~near_lane] = True
        return far.any(-1)
    start, delta = index.seg_start, index.seg_end - index.seg_start
    length2 = np.maximum(np.einsum("sk,sk->s", delta, delta), 1e-12)
    gap = np.full(len(points), np.inf)
    for chunk in range(0, len(start), OFF_MAP_SEGMENT_CHUNK):  # bounds the [Q, S, 2] arrays
        rows = slice(chunk, chunk + OFF_MAP_SEGMENT_CHUNK)
        rel = points[:, None] - start[None, rows]
        t = np.clip(np.einsum("qsk,sk->qs", rel, delta[rows]) / length2[rows], 0.0, 1.0)
        gap = np.minimum(gap, np.linalg.norm(rel - t[..., None] * delta[rows], axis=-1).min(-1))
    far[~near_lane] = gap > off_map_distance
    return far.any(-1)


class SampleBuilder:
    """Turns scenarios into actor samples (numpy), accumulating a :class:`PreprocessSummary`.

    With ``with_future=False`` (prediction from scenarios that end at the current step) an
    actor needs only its history: every actor of a predicted type with a complete history
    becomes a sample (parked ones too), and the ground-truth fields (``future``,
    ``future_heading``, ``future_speed``) are zeros and ``goal_match`` is all False.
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
        has no usable actor or must be skipped (counted in the summary)."""
        self.summary.scenarios_read += 1
        self.summary.add_repairs(scenario.repairs)
        c, h, t = scenario.current_index, self.history_steps, self.future_steps
        if abs(scenario.dt - self.dt) > 1e-6:
            self.summary.skip_scenario(scenario.id, f"dt {scenario.dt} s != configured {self.dt}")
            return None
        last = c + t if self.with_future else c
        if c - h < 0 or last >= scenario.num_steps:
            self.summary.skip_scenario(scenario.id, "window exceeds the recorded steps")
            return None
        window = slice(c - h, last + 1)
        actors = []
        for track in scenario.tracks:
            self.summary.actors_seen += 1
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
            elif self.with_future and np.max(
                np.linalg.norm(track.position[window] - track.position[c], axis=1)
            ) < (self.config.min_motion):
                self.summary.actors_dropped["parked"] += 1
            else:
                actors.append(track)
        if self.with_future:
            actors = self._check_ground_truth(scenario, actors)
        if not actors:
            return None
        return self._build_actors(scenario, actors), self._scene_lanes(scenario, actors)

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
        lane_change = np.zeros((a_count, num_goals), bool)
        stop_distance = np.full((a_count, num_goals), NO_STOP_DISTANCE)
        speed_limit = np.full((a_count, num_goals), np.nan)
        origin = np.stack([a.position[c] for a in actors])
        yaw = np.array([a.heading[c] for a in actors])
        speed = np.array([np.linalg.norm(a.velocity[c]) for a in actors])
        yaw_rate = np.array([wrap_angle(a.heading[c] - a.heading[c - k]) for a in actors]) / (
            k * dt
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
                t * dt,
                cfg.paths,
                curvature=yaw_rate[i] / max(speed[i], MAP_FREE_MIN_SPEED),
            )
            self.summary.paths.add(counts)
            for j, goal in enumerate(goal_paths):
                paths[i, j] = to_frame(goal.points, origin[i], yaw[i])
                mask[i, j] = True
                map_free[i, j] = goal.is_map_free
                lane_change[i, j] = goal.is_lane_change
                if goal.lane_ids:
                    limit = scenario.lanes[goal.lane_ids[0]].speed_limit
                    speed_limit[i, j] = np.nan if limit is None else limit
                    positions = [p for lane in goal.lane_ids for p in stops.get(lane, [])]
                    if positions:
                        local = to_frame(np.stack(positions), origin[i], yaw[i])
                        along, _, _ = project_onto_polylines(local, paths[i, j])
                        ahead = along - cfg.paths.behind
                        ahead = ahead[
                            ahead > 1e-6
                        ]  # float noise: a control at the actor is behind it
                        if len(ahead):
                            stop_distance[i, j] = ahead.min()

        def frame(values: np.ndarray) -> np.ndarray:
            return to_frame(values, origin[:, None], yaw[:, None])

        def window(values: np.ndarray) -> np.ndarray:
            """History, current step and future; without a future, the current state held."""
            if self.with_future:
                return values[c - h : c + t + 1]
            return np.concatenate([values[c - h : c + 1], np.repeat(values[c : c + 1], t, 0)])

        position = np.stack([window(a.position) for a in actors])
        heading = np.stack([window(a.heading) for a in actors])
        velocity = np.stack([window(a.velocity) for a in actors])
        local = frame(position)
        history, future = local[:, : h + 1], local[:, h + 1 :]
        rel_heading = wrap_angle(heading - yaw[:, None])
        speeds = np.linalg.norm(velocity, axis=-1)
        accel = (speeds[:, h] - speeds[:, h - k]) / (k * dt)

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
        if self.with_future:
            lane_paths = mask & ~map_free
            near_lane = ((np.abs(cross) <= cfg.off_map_distance) & lane_paths[..., None]).any(1)
            match, label_kind = label_goals(
                cross,
                heading_error,
                lane_paths,
                lane_change,
                future_off_map(index, position[:, h + 1 :], near_lane, cfg.off_map_distance),
                cfg,
                max(1, int(round(END_SECONDS / dt))),
            )
            match |= map_free & ~match.any(-1, keepdims=True)
            self.summary.map_free_labels += int((label_kind >= LABEL_KINDS.index("off_map")).sum())
            self.summary.label_kinds.update(LABEL_KINDS[kind] for kind in label_kind)
        else:
            match = np.zeros_like(mask)
            label_kind = np.full(a_count, LABEL_KINDS.index("no_future"))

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
                        lane_change[i],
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
            "future_speed": speeds[:, h + 1 :] if self.with_future else np.zeros((a_count, t)),
            "goal_paths": paths,
            "goal_features": goal_features,
            "goal_mask": mask,
            "goal_match": match,
            "goal_is_map_free": map_free,
            "goal_is_lane_change": lane_change,
            "label_kind": label_kind,
            "edge_features": edge,
            "origin": origin,
            "yaw": yaw,
            "track_id": [actor.id for actor in actors],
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


@dataclass
class SampleShard:
    """The samples of some scenes as numpy arrays (first dim = sample), and how they went.

    Attributes:
        scene_ids / log_ids / scene_lanes: per scene that kept at least one sample.
        track_ids: per sample, the track id of its actor.
        arrays: name -> ``[N, ...]``, or None when no scene kept a sample.
        summary: what was read, kept and dropped.
    """

    scene_ids: list[str] = field(default_factory=list)
    log_ids: list[str] = field(default_factory=list)
    scene_lanes: list[list[np.ndarray]] = field(default_factory=list)
    track_ids: list[str] = field(default_factory=list)
    arrays: dict[str, np.ndarray] | None = None
    summary: PreprocessSummary = field(default_factory=PreprocessSummary)

    @classmethod
    def build(
        cls, builder: SampleBuilder, scenarios: Iterable[Scenario | tuple[str, str]]
    ) -> SampleShard:
        """Build ``scenarios`` (or ``(name, reason)`` records) with ``builder``; failures are
        skipped and counted, never raised. The builder's summary is reset first."""
        builder.summary = PreprocessSummary()
        built = [b for b in (_build_item(builder, item) for item in scenarios) if b is not None]
        shard = cls(summary=builder.summary)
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


def stack_shards(shards: list[SampleShard]) -> SampleSet:
    """One :class:`SampleSet` from shards (in order); float64 arrays become float32.

    Raises:
        ValueError: no shard kept a sample (the message holds the summary).
    """
    summary = PreprocessSummary()
    for shard in shards:
        summary.merge(shard.summary)
    summary.log()
    kept = [shard for shard in shards if shard.arrays is not None]
    if not kept:
        raise ValueError("preprocessing kept no sample: " + "; ".join(summary.lines()))
    offsets = np.cumsum([0] + [len(shard.scene_ids) for shard in kept])
    tensors = {}
    for key in kept[0].arrays:
        parts = [shard.arrays[key] for shard in kept]
        if key == "scene":
            parts = [part + offset for part, offset in zip(parts, offsets, strict=False)]
        stacked = np.concatenate(parts)
        if stacked.dtype == np.float64:
            stacked = stacked.astype(np.float32)
        tensors[key] = torch.from_numpy(stacked)
    return SampleSet(
        tensors,
        [i for shard in kept for i in shard.scene_ids],
        [i for shard in kept for i in shard.log_ids],
        [lanes for shard in kept for lanes in shard.scene_lanes],
        summary,
        [track for shard in kept for track in shard.track_ids],
    )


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
    return stack_shards([SampleShard.build(builder, scenarios)])


@dataclass
class SampleSet:
    """All samples of a dataset as stacked tensors (first dim = sample), plus per-scene data.

    Attributes:
        tensors: name -> tensor ``[N, ...]`` (see :class:`ptnet.data.batch.Batch` for fields).
        scene_ids / log_ids: per scene; ``tensors["scene"]`` indexes them.
        scene_lanes: per scene, lane centerlines near its actors (world frame) for plots.
        summary: how preprocessing went.
        track_ids: per sample, the track id of its actor.
    """

    tensors: dict[str, torch.Tensor]
    scene_ids: list[str]
    log_ids: list[str]
    scene_lanes: list[list[np.ndarray]]
    summary: PreprocessSummary
    track_ids: list[str]

    def __len__(self) -> int:
        return len(self.tensors["history"])

    def subset(self, index: torch.Tensor) -> SampleSet:
        """The samples at ``index`` ``[K]`` (scenes, lanes and summary are shared)."""
        return SampleSet(
            {key: value[index] for key, value in self.tensors.items()},
            self.scene_ids,
            self.log_ids,
            self.scene_lanes,
            self.summary,
            [self.track_ids[i] for i in index.tolist()],
        )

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
