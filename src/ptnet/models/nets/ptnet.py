"""PTNet: goal-graph encoder, temporal-profile head, differentiable Pure Pursuit decoder."""

from __future__ import annotations

from torch import Tensor, nn

from ptnet.contracts.goal_frame import GoalFrame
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

    def forward(self, batch: Batch, rollout_goals: Tensor | None = None) -> Prediction:
        return self.decode(batch, *self.encoder(batch), rollout_goals=rollout_goals)

    def decode(
        self,
        batch: Batch,
        actor: Tensor,
        edges: Tensor,
        goals: Tensor,
        rollout_goals: Tensor | None = None,
    ) -> Prediction:
        """Everything after the encoder (head and Pure Pursuit): ``actor [B, D]``,
        ``edges``/``goals [B, G, D]`` embeddings -> the prediction.

        Only the real goals (``batch.goal_mask``) are rolled out, and of them, with
        ``rollout_goals [B, G]`` (bool), only those: training passes the goals its loss scores
        (:meth:`ptnet.losses.goal_modes.GoalModeLoss.scored_goals`), whose modes are the only
        trajectories it reads. The modes of the other goals keep their probabilities and get
        zero trajectories, headings, speeds and accelerations. The rollout, the lateral offsets
        and the map-free paths run on the rolled-out (actor, goal) pairs alone, so their cost
        follows those pairs, not the padded goal slots."""
        head = self.head(actor, edges, goals)
        accelerations = head.accelerations
        if self.leader_cap is not None:
            accelerations = self.leader_cap(accelerations, batch.current_speed, batch.leader)
        rolled = batch.goal_mask if rollout_goals is None else rollout_goals & batch.goal_mask
        pairs = RolledPairs(rolled)
        hidden = pairs(head.hidden)
        reserve_hidden = None if head.reserve_hidden is None else pairs(head.reserve_hidden)
        goal_paths = paths = pairs(batch.goal_paths)
        if self.lateral_offset is not None or self.map_free_path is not None:
            frame = GoalFrame(*(pairs(field) for field in batch.goal_frame))
        if self.lateral_offset is not None:
            paths = self.lateral_offset(
                paths, frame, pairs(batch.goal_lane_width), hidden, reserve_hidden
            )
        if self.map_free_path is not None:
            paths = self.map_free_path(
                paths,
                goal_paths,
                pairs(batch.goal_is_map_free),
                frame.stations,
                hidden,
                reserve_hidden,
            )
        rollout = self.decoder(paths, pairs(accelerations), pairs.of_actors(batch.current_speed))
        return Prediction.from_goal_modes(
            pairs.placed(rollout.positions),
            head.logits,
            batch.goal_mask,
            headings=pairs.placed(rollout.headings),
            speeds=pairs.placed(rollout.speeds),
            accelerations=pairs.placed(rollout.accelerations),
        )


class RolledPairs:
    """The (actor, goal) pairs a decode rolls out, ``rolled [B, G]`` (bool), and the moves
    between the batch's layout ``[B, G, ...]`` and theirs, ``[S, 1, ...]`` (S pairs, each
    one "actor" with one goal for the modules after the head). Where every pair is rolled out
    the batch's own layout serves, with no copies."""

    def __init__(self, rolled: Tensor):
        self.shape = rolled.shape
        self.every = bool(rolled.all())
        self.actor, self.goal = (None, None) if self.every else rolled.nonzero(as_tuple=True)
        self.rows = None if self.every else self.actor * rolled.shape[1] + self.goal

    def __call__(self, value: Tensor) -> Tensor:
        """The pairs' rows ``[S, 1, ...]`` of a per-goal ``value [B, G, ...]``: data by
        ``index_select`` on the flattened pairs (several times faster than two index tensors
        on these shapes), values with a gradient by indexing, whose backward is the faster."""
        if self.every:
            return value
        if value.requires_grad:
            return value[self.actor, self.goal][:, None]
        return value.flatten(0, 1).index_select(0, self.rows)[:, None]

    def of_actors(self, value: Tensor) -> Tensor:
        """The pairs' actors' rows ``[S, ...]`` of a per-actor ``value [B, ...]``."""
        return value if self.every else value[self.actor]

    def placed(self, value: Tensor) -> Tensor:
        """``[B, G, ...]``: the pairs' ``value [S, 1, ...]`` in their rows, zero elsewhere."""
        if self.every:
            return value
        full = value.new_zeros(*self.shape, *value.shape[2:])
        return full.index_put((self.actor, self.goal), value[:, 0])
