"""PTNet: goal-graph encoder, temporal-profile head, differentiable Pure Pursuit decoder."""

from __future__ import annotations

from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.models.decoders.lateral_offset import LateralOffset
from ptnet.models.decoders.leader_cap import LeaderCap
from ptnet.models.decoders.map_free_path import MapFreePath
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.encoders.scene import SceneEncoder
from ptnet.models.heads.temporal_profile import TemporalProfileHead
from ptnet.models.prediction import Prediction


class PTNet(nn.Module):
    """Predicts N acceleration profiles per goal path and executes each along its path with
    Pure Pursuit, so every trajectory is feasible by construction.

    Modes are ordered goal-major: mode ``g * N + n`` is temporal mode n of goal g. Mode
    probabilities are a softmax over all valid (goal, temporal mode) pairs of an actor.
    With a ``leader_cap`` (:mod:`ptnet.models.decoders.leader_cap`) the profiles are capped
    behind each path's leader (``batch.leader``) before Pure Pursuit executes them. With a
    ``lateral_offset`` (:mod:`ptnet.models.decoders.lateral_offset`) every mode also predicts
    where in its lane it drives, and Pure Pursuit tracks the mode's offset path instead of the
    goal path. With a ``map_free_path`` (:mod:`ptnet.models.decoders.map_free_path`) every mode
    of a map-free goal bends the map-free path by its own curvature profile and Pure Pursuit
    tracks that path (lane goals are untouched); without it (older checkpoints too) the modes
    track the sample's fixed map-free arc.
    """

    def __init__(
        self,
        encoder: GoalGraphEncoder | SceneEncoder,
        head: TemporalProfileHead,
        decoder: PurePursuitDecoder,
        leader_cap: LeaderCap | None = None,
        lateral_offset: LateralOffset | None = None,
        map_free_path: MapFreePath | None = None,
    ):
        super().__init__()
        self.encoder = encoder
        self.head = head
        self.decoder = decoder
        self.leader_cap = leader_cap
        self.lateral_offset = lateral_offset
        self.map_free_path = map_free_path

    def forward(self, batch: Batch) -> Prediction:
        return self.decode(batch, *self.encoder(batch))

    def decode(self, batch: Batch, actor: Tensor, edges: Tensor, goals: Tensor) -> Prediction:
        """Everything after the encoder (head and Pure Pursuit): ``actor [B, D]``,
        ``edges``/``goals [B, G, D]`` embeddings -> the prediction."""
        accelerations, logits = self.head(actor, edges, goals)
        if self.leader_cap is not None:
            accelerations = self.leader_cap(accelerations, batch.current_speed, batch.leader)
        paths = batch.goal_paths
        if self.lateral_offset is not None:
            paths = self.lateral_offset(
                paths, batch.goal_frame, batch.goal_lane_width, actor, edges, goals
            )
        if self.map_free_path is not None:
            paths = self.map_free_path(
                paths,
                batch.goal_paths,
                batch.goal_is_map_free & batch.goal_mask,
                batch.goal_stations,
                actor,
                edges,
                goals,
            )
        rollout = self.decoder(paths, accelerations, batch.current_speed)
        return Prediction.from_goal_modes(
            rollout.positions,
            logits,
            batch.goal_mask,
            headings=rollout.headings,
            speeds=rollout.speeds,
            accelerations=rollout.accelerations,
        )
