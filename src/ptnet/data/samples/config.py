"""Which actors become samples and how they are labelled: :class:`SampleConfig`."""

from __future__ import annotations

from dataclasses import dataclass, field

from ptnet.data.path_config import PathConfig
from ptnet.data.samples.scene import SceneConfig

POPULATIONS = ("moving", "predict", "focal")
"""Evaluation populations (:attr:`SampleConfig.population`)."""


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
        match_allowance: metres; the lane corridor, the largest distance of the future from
            a fitting path of the actor's own lanes, is half the path's lane width plus this
            (:func:`ptnet.data.samples.labels.lane_corridor`; 2.5 m on a 3.5 m lane).
        match_heading: largest heading difference of the future from a fitting path.
        lane_change_end_distance: metres; largest end offset of the future from a fitting
            lane-change path, on lanes up to ``2 (lane_change_end_distance +
            match_allowance)`` wide; on wider ones the future need only end
            ``match_allowance`` inside the lane's edge
            (:func:`ptnet.data.samples.labels.lane_change_end_reach`).
        match_margin: the labels are the fitting paths whose end offset is within this of the
            best fitting path's.
        off_map_margin: metres; a future point outside every lane area and every drivable
            area (:mod:`ptnet.data.lane_areas`) by more than this has left the map. 2.25 m
            keeps the former rule (4 m from every lane centreline) on 3.5 m lanes, the town's,
            and leaves room for tracking noise and a wheel on the kerb.
        default_lane_width: metres; the ``goal_lane_width`` of the map-free path, of padded
            goals, and of a map path's lanes the map gives no width (counted in the summary).
        goal_feature_stride: every this many path points enter the goal-node features.
        scene_lane_radius: lanes within this distance of a scenario's actors are kept for plots,
            and the lane pieces within it of an actor enter its scene context.
        drop_infeasible_ground_truth: drop (and count) actors whose ground-truth future
            violates a feasibility limit (:data:`ptnet.metrics.feasibility.DEFAULT_LIMITS`), as
            the paper did for noisy real tracks; the rates are counted in the summary either way.
        interaction: add, per goal path, the nearest other actor ahead on it at the current
            step (:func:`ptnet.data.samples.interaction.leaders_on_paths`) and the other
            actors about to enter its junction conflict area
            (:func:`ptnet.data.samples.interaction.conflicts_on_paths`) to the goal features;
            False gives the paper's inputs (the actor, its past and the map).
        leader_reach: metres along a path within which an actor ahead, or the start of a
            junction conflict area, counts.
        leader_lateral: largest distance (metres) of an actor from the path to be on it.
        conflict_horizon: seconds of constant-velocity motion within which another actor
            entering a path's junction conflict area counts.
        conflict_radius: an actor is in a conflict area when it is within this distance
            (metres) of the path's centerline there.
        population: who is evaluated, chosen from the history alone (never with the future):
            ``"moving"``, every track to predict of a type in ``actor_types`` that is observed
            now and not standing by its history (the town and the sensor logs, which have no
            benchmark population; :func:`ptnet.data.samples.population.moving_exclusion`);
            ``"predict"``, every track the dataset asks to predict
            (nuScenes: every instance-sample token of the challenge split); ``"focal"``, the
            focal track of every scenario (AV2's single-agent benchmark), with the focal and
            scored tracks together as a second population (``scored``, the multi-agent one).
            An evaluated actor the model cannot serve is counted under a fallback reason
            (:data:`ptnet.contracts.fallback.FALLBACK_REASONS`).
        stationary_speed: m/s; an actor slower than this at the current step whose observed
            history stays within ``min_motion`` of its current position is standing (fallback
            reason ``stationary``; population ``"moving"`` leaves it out).
        paths: goal-path generation.
        scene: the scene context of each actor (:mod:`ptnet.data.samples.scene`: the other
            actors' histories and the lane pieces within ``scene_lane_radius``), for the scene
            encoder; off by default.
    """

    actor_types: tuple[str, ...] = ("vehicle",)
    min_motion: float = 2.0
    max_step_speed: float = 70.0
    match_allowance: float = 0.75
    match_heading: float = 0.6
    lane_change_end_distance: float = 1.5
    match_margin: float = 0.5
    off_map_margin: float = 2.25
    default_lane_width: float = 3.5
    goal_feature_stride: int = 5
    scene_lane_radius: float = 60.0
    drop_infeasible_ground_truth: bool = False
    interaction: bool = False
    leader_reach: float = 60.0
    leader_lateral: float = 1.5
    conflict_horizon: float = 3.0
    conflict_radius: float = 2.0
    population: str = "moving"
    stationary_speed: float = 0.5
    paths: PathConfig = field(default_factory=PathConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "actor_types", tuple(self.actor_types))
        if self.min_motion < 0:
            raise ValueError(f"min_motion must be >= 0, got {self.min_motion}")
        if not self.max_step_speed > 0:
            raise ValueError(f"max_step_speed must be > 0 m/s, got {self.max_step_speed}")
        for name in (
            "match_heading",
            "lane_change_end_distance",
            "leader_reach",
            "leader_lateral",
            "conflict_horizon",
            "conflict_radius",
            "default_lane_width",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("match_allowance", "match_margin", "off_map_margin"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.population not in POPULATIONS:
            raise ValueError(
                f"population must be one of {list(POPULATIONS)}, got {self.population!r}"
            )
        if not self.stationary_speed >= 0:
            raise ValueError(f"stationary_speed must be >= 0 m/s, got {self.stationary_speed}")
        if self.goal_feature_stride < 1:
            raise ValueError(f"goal_feature_stride must be >= 1, got {self.goal_feature_stride}")
