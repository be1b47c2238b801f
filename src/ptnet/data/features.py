"""The feature contract between the sample builder and the nets: sizes, layout and scales of
``actor_features``, ``goal_features`` and ``edge_features``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ptnet.contracts.leader import LeaderState
from ptnet.data.geometry import polyline_curvature
from ptnet.data.samples.config import SampleConfig

NO_STOP_DISTANCE = -1.0
"""Stop distance (metres) of a path with no stop control ahead (its ``has_stop`` flag is 0)."""

FEATURE_SCALE = 10.0
"""Net features (``actor_features``, ``goal_features``, ``edge_features``) carry lengths in
units of 10 m, speeds in 10 m/s and curvature in 0.1 1/m, so that they are of order one; the
physical tensors (``history``, ``future``, ``goal_paths``, speeds) stay in metres and m/s."""

LEADER_FEATURES = 4
"""Goal features of the nearest actor ahead (``data.samples.interaction``): gap, speed,
acceleration, has-leader."""
CONFLICT_FEATURES = 4
"""Goal features of the junction conflict area (``data.samples.interaction``): distance to it,
has-area, time until another actor enters it, has-conflicting-actor."""
INTERACTION_FEATURES = LEADER_FEATURES + CONFLICT_FEATURES
"""Goal columns added by ``data.samples.interaction``, the leader's first."""
INTERACTION_SCALE = np.array(
    [1 / FEATURE_SCALE, 1 / FEATURE_SCALE, 1.0, 1.0, 1 / FEATURE_SCALE, 1.0, 1.0, 1.0]
)
"""Scales of those eight: metres and m/s in units of 10; m/s^2, seconds and flags as they are."""


def interaction_columns(leaders: LeaderState, conflicts: np.ndarray) -> np.ndarray:
    """``[..., G, 8]`` the unscaled interaction columns of ``goal_node_features`` from the
    ``[..., G]`` leaders and the ``[..., G, 4]`` conflict columns
    (:func:`ptnet.data.samples.interaction.conflicts_on_paths`)."""
    leader = np.stack([leaders.gap, leaders.speed, leaders.accel, leaders.present], axis=-1)
    return np.concatenate([leader, conflicts], axis=-1)


def hide_leader_features(goal_features: Tensor, reach: float) -> Tensor:
    """A copy of ``goal_features [..., F_g]`` built with ``data.samples.interaction`` whose
    leader columns say "no leader" (gap ``reach`` metres, speed and acceleration 0), scaled as
    :func:`goal_node_features` scales them."""
    no_leader = np.array([reach, 0.0, 0.0, 0.0]) * INTERACTION_SCALE[:LEADER_FEATURES]
    start = goal_features.shape[-1] - INTERACTION_FEATURES
    hidden = goal_features.clone()
    hidden[..., start : start + LEADER_FEATURES] = torch.as_tensor(no_leader, dtype=hidden.dtype)
    return hidden


def goal_node_features(
    paths: np.ndarray,
    stop_distance: np.ndarray,
    is_map_free: np.ndarray,
    is_lane_change: np.ndarray,
    speed_limit: np.ndarray,
    stride: int,
    interaction: np.ndarray | None = None,
) -> np.ndarray:
    """``[G, F_g]`` goal-node features (scaled by :data:`FEATURE_SCALE`): sampled geometry,
    curvature, distance to the next stop control, has-stop, map-free, lane-change, speed limit,
    has-limit; with ``interaction [G, 8]`` then the gap to the nearest actor ahead, its speed and
    acceleration along the path and has-leader
    (:func:`ptnet.data.samples.interaction.leaders_on_paths`), the distance to the junction
    conflict area, has-area, the time until another actor enters it and has-conflicting-actor
    (:func:`ptnet.data.samples.interaction.conflicts_on_paths`; :data:`INTERACTION_FEATURES`
    columns in all)."""
    sampled = paths[:, ::stride]
    curvature = polyline_curvature(paths)[:, ::stride]
    has_stop = stop_distance >= 0
    added = [] if interaction is None else [interaction * INTERACTION_SCALE]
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
            *added,
        ],
        axis=-1,
    )


def goal_feature_dim(config: SampleConfig) -> int:
    """Number of goal-node features produced for ``config``."""
    points = len(range(0, config.paths.num_points, config.goal_feature_stride))
    return 3 * points + 6 + (INTERACTION_FEATURES if config.interaction else 0)


def actor_feature_dim(history_steps: int) -> int:
    """Number of actor-node features for ``history_steps`` past steps."""
    return 3 + 3 * (history_steps + 1)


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
