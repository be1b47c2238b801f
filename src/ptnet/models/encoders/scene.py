"""A scene encoder: the goal graph, then relative-pose attention over neighbours and lanes.

The goal-graph encoder (:mod:`ptnet.models.encoders.goal_graph`) sees one actor and its goal
paths. :class:`SceneEncoder` runs it, then lets the actor, its neighbours, the lane pieces
near it and its goal paths attend to each other (the scene fields of
:mod:`ptnet.data.samples.scene`), and returns the same three embeddings, so every net that
takes an encoder takes this one (``model/encoder=scene``).

Every token has a pose (x, y, heading in the actor's frame) and is encoded in its own frame: a
neighbour's history relative to its last observed pose, a lane piece's points relative to its
midpoint and direction. What ties tokens together is the relative pose of each pair in the
query's frame (position of the key, the heading difference, the distance), embedded by an MLP
and added to the key and the value, as QCNet and HPTR do; so the scene's encoding does not
depend on where the actor stands, only on what surrounds it. The attention stages, each a
pre-norm residual block with a feed-forward layer:

1. lane <- lanes (the ``lane_neighbours`` nearest pieces): the map's own context;
2. agents <- lanes (the ``lane_neighbours`` nearest to each agent), agents being the actor
   (pose 0) and its neighbours;
3. agents <- agents (the ``lane_neighbours`` nearest);
4. goals <- agents and lanes (the ``2 lane_neighbours`` nearest), the goal path's pose its
   point ``goal_pose_station`` metres ahead of the actor.

Each query sees only its nearest keys where a stage names a count: the pair embeddings are
most of the encoder's cost, and far keys carry the least.

Masked tokens (padding, a neighbour without a usable step) take no part, as keys or as
queries (they pass every stage unchanged, so the pair tensors are built for the valid queries
alone, and keys are projected for the valid tokens alone); a query with no key gets nothing
from the attention (only its feed-forward update), so an actor alone is still encoded. The
edges of the goal graph pass unchanged.

The attention core (the pairs' dot products, the softmax, the weighted values) has two
implementations of the same arithmetic, as the decoder's rollout
(``model.encoder.implementation``): numba kernels for the CPU
(:mod:`ptnet.models.encoders.attention_fused`) and the torch operations of
:meth:`RelativePoseAttention._attend`, their reference (any device).
"""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.data.features import FEATURE_SCALE
from ptnet.data.samples.scene import AGENT_TYPES
from ptnet.models.decoders.pure_pursuit import check_implementation, fused_kernels
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.layers import MLP

AGENT_STEP_FEATURES = 7
"""Per history step of a neighbour: x, y (10 m), cos and sin of the heading, velocity x, y
(10 m/s), all in the neighbour's own last pose, and whether the step is usable."""

POSE_FEATURES = 5
"""Relative pose of a key in its query's frame: x, y (10 m), cos and sin of the heading
difference, distance (10 m)."""


POSE_HIDDEN = 32
"""Hidden size of the relative-pose MLP (it runs once per query-key pair)."""

ATTENTION_KERNELS = "ptnet.models.encoders.attention_fused"
"""The attention core's fused kernels' module, which
:func:`~ptnet.models.decoders.pure_pursuit.fused_kernels` picks or not."""

IMPLEMENTATION_SETTING = "model.encoder.implementation"
"""The setting that picks the attention core's implementation (named in its errors)."""


def relative_pose(query: Tensor, key: Tensor) -> Tensor:
    """``[..., 5]`` the poses ``key [..., 3]`` (x, y, heading) seen from ``query [..., 3]``
    (broadcast): :data:`POSE_FEATURES`."""
    dx, dy = key[..., 0] - query[..., 0], key[..., 1] - query[..., 1]
    along, across = rotate_into(dx, dy, query[..., 2])
    turn = key[..., 2] - query[..., 2]
    distance = torch.sqrt(dx * dx + dy * dy + 1e-12)
    return torch.stack(
        [along, across, torch.cos(turn), torch.sin(turn), distance], -1
    ) / torch.tensor([FEATURE_SCALE, FEATURE_SCALE, 1.0, 1.0, FEATURE_SCALE], device=key.device)


def to_pose_frame(points: Tensor, pose: Tensor) -> Tensor:
    """``points [..., S, 2]`` in the frame of ``pose [..., 3]``."""
    rel = points - pose[..., None, :2]
    return torch.stack(rotate_into(rel[..., 0], rel[..., 1], pose[..., 2:3]), -1)


def rotate_into(x: Tensor, y: Tensor, heading: Tensor) -> tuple[Tensor, Tensor]:
    """The vectors ``(x, y)`` in a frame turned by ``heading`` (radians, broadcast): their
    components along and across it."""
    cos, sin = torch.cos(heading), torch.sin(heading)
    return cos * x + sin * y, -sin * x + cos * y


class RelativePoseAttention(nn.Module):
    """Queries attend to keys with each pair's relative pose added to the key and the value:
    ``q + W_o softmax(q_h . (k_j + r_ij)_h / sqrt(d_h)) (v_j + r_ij)``, then a feed-forward
    residual; pre-norm. The attention runs at half the embedding size (the pair tensors are
    most of the cost). ``nearest``: each query sees only its this many nearest valid keys.
    ``implementation``: the attention core's (``model.encoder.implementation``): ``fused``
    (:mod:`ptnet.models.encoders.attention_fused`, CPU), ``reference`` (the torch operations
    here, any device) or ``auto`` (fused on CPU)."""

    def __init__(
        self, dim: int, heads: int, nearest: int | None = None, implementation: str = "auto"
    ):
        super().__init__()
        self.implementation = check_implementation(implementation, IMPLEMENTATION_SETTING)
        if dim % (2 * heads):
            raise ValueError(
                f"model.encoder.hidden_dim {dim} must be a multiple of twice the heads {heads}"
            )
        self.heads, self.nearest, self.inner = heads, nearest, dim // 2
        self.query_norm, self.key_norm, self.out_norm = (nn.LayerNorm(dim) for _ in range(3))
        self.query, self.key, self.value = (nn.Linear(dim, self.inner) for _ in range(3))
        self.pose = MLP(POSE_FEATURES, POSE_HIDDEN, self.inner)
        self.out = nn.Linear(self.inner, dim)
        self.feed_forward = MLP(dim, 2 * dim, dim)

    def forward(
        self,
        query: Tensor,
        query_pose: Tensor,
        key: Tensor,
        key_pose: Tensor,
        key_mask: Tensor,
        query_mask: Tensor | None = None,
    ) -> Tensor:
        """``query [B, Q, D]`` (poses ``[B, Q, 3]``) after attending to ``key [B, K, D]``
        (poses ``[B, K, 3]``, valid where ``key_mask [B, Q, K]`` or ``[B, K]``). With
        ``query_mask [B, Q]`` only those queries are updated and the others pass unchanged
        (padding that no valid token reads): the pair tensors, most of the cost, are built for
        the valid queries alone."""
        b, q_count, k_count = *query.shape[:2], key.shape[1]
        dim = self.inner
        if query_mask is None:
            query_mask = torch.ones(b, q_count, dtype=torch.bool, device=query.device)
        batch_row, query_row = query_mask.nonzero(as_tuple=True)  # [S] each
        mask = key_mask[batch_row, query_row] if key_mask.ndim == 3 else key_mask[batch_row]
        seen_from = query_pose[batch_row, query_row][:, None]  # [S, 1, 3]
        seen = key_pose[batch_row]  # [S, K, 3]
        if self.nearest is not None and k_count > self.nearest:
            offset = seen[..., :2] - seen_from[..., :2]
            distance = torch.sqrt((offset * offset).sum(-1) + 1e-12).masked_fill(~mask, math.inf)
            index = distance.topk(self.nearest, dim=-1, largest=False).indices  # [S, k]
            seen = seen.gather(1, index[..., None].expand(-1, -1, 3))
            mask = mask.gather(1, index)
        else:
            index = torch.arange(k_count, device=key.device).expand(len(batch_row), -1)
        rel = relative_pose(seen_from, seen)  # [S, k, 5]: the selected pairs only
        # keys and values for the keys some query reads (padding is most of an agent stage's);
        # a pair with a masked key reads a zero row that its zero weight ignores
        used = (key_mask.any(1) if key_mask.ndim == 3 else key_mask).flatten()  # [B K]
        normed = self.key_norm(key.flatten(0, 1)[used])
        padding = normed.new_zeros(1, dim)
        keys = torch.cat([self.key(normed), padding])
        values = torch.cat([self.value(normed), padding])
        compact = (used.cumsum(0) - 1).masked_fill(~used, len(keys) - 1)  # [B K] -> row
        rows = compact[index + k_count * batch_row[:, None]]  # [S, k]
        pose = self.pose(rel)  # [S, k, D / 2]
        heads, width = self.heads, dim // self.heads
        selected = query[batch_row, query_row]  # [S, D]
        q = self.query(self.query_norm(selected)).view(-1, heads, width)
        fused = fused_kernels(
            self.implementation, query.device, ATTENTION_KERNELS, setting=IMPLEMENTATION_SETTING
        )
        if fused is not None:
            attended = fused.FusedRelativePoseAttention.apply(q, keys, values, pose, rows, mask)
        else:
            attended = self._attend(q, keys, values, pose, rows, mask)
        updated = selected + self.out(attended)
        updated = updated + self.feed_forward(self.out_norm(updated))
        return query.index_put((batch_row, query_row), updated)

    @staticmethod
    def _attend(
        q: Tensor, keys: Tensor, values: Tensor, pose: Tensor, rows: Tensor, mask: Tensor
    ) -> Tensor:
        """The attention core in torch operations (the fused kernels' reference): queries
        ``q [S, H, D / H]`` over their pairs, key and value the rows ``rows [S, k]`` of ``keys``
        and ``values [R, D]`` plus the pairs' pose embeddings ``pose [S, k, D]``, where ``mask
        [S, k]``; returns ``[S, D]`` (zeros for a query with no valid pair)."""
        pairs, (heads, width) = rows.shape, q.shape[1:]
        # a row copy per pair (and its backward a row sum)
        keys = keys.index_select(0, rows.flatten()).view_as(pose)
        values = values.index_select(0, rows.flatten()).view_as(pose)
        k = (keys + pose).view(*pairs, heads, width)
        v = (values + pose).view(*pairs, heads, width)
        logits = (q[:, None] * k).sum(-1) / math.sqrt(width)  # [S, k, h]
        logits = logits.masked_fill(~mask[..., None], -math.inf)
        weights = torch.softmax(logits, dim=1).nan_to_num(0.0)  # a query with no key: zeros
        return (weights[..., None] * v).sum(1).flatten(-2)


class SceneEncoder(nn.Module):
    """The goal graph, then attention over the scene (module docstring).

    Args:
        graph: the goal-graph encoder whose actor, edge and goal embeddings this refines.
        hidden_dim: embedding size (the graph's).
        history_steps: ``data.history_steps``: a neighbour has ``history_steps + 1`` steps.
        lane_points: points per lane piece (``data.samples.scene.lane_points``).
        heads: attention heads.
        lane_neighbours: lane pieces each lane piece and each agent attends to, and agents
            each agent attends to (nearest first); a goal path attends to twice as many tokens
            of the scene.
        goal_pose_station: metres along a goal path to its pose.
        implementation: the attention core's, ``model.encoder.implementation``
            (:class:`RelativePoseAttention`).
    """

    def __init__(
        self,
        graph: GoalGraphEncoder,
        hidden_dim: int,
        history_steps: int,
        lane_points: int,
        heads: int = 4,
        lane_neighbours: int = 8,
        goal_pose_station: float = 20.0,
        implementation: str = "auto",
    ):
        super().__init__()
        if hidden_dim != graph.hidden_dim:
            raise ValueError(
                f"model.encoder.hidden_dim {hidden_dim} must equal the goal graph's "
                f"{graph.hidden_dim}"
            )
        self.graph, self.hidden_dim = graph, hidden_dim
        self.implementation = implementation  # checked by the stages; propose_refine's follow it
        agent_steps = history_steps + 1
        self.goal_pose_station = goal_pose_station
        self.agent_in = MLP(agent_steps * AGENT_STEP_FEATURES, hidden_dim, hidden_dim)
        self.agent_type = nn.Embedding(len(AGENT_TYPES), hidden_dim)
        self.lane_in = MLP(2 * lane_points, hidden_dim, hidden_dim)
        stage = functools.partial(
            RelativePoseAttention, hidden_dim, heads, implementation=implementation
        )
        self.lane_lane = stage(lane_neighbours)
        self.agent_lane = stage(lane_neighbours)
        self.agent_agent = stage(lane_neighbours)
        self.goal_scene = stage(2 * lane_neighbours)

    def forward(self, batch: Batch) -> tuple[Tensor, Tensor, Tensor]:
        """Returns actor ``[B, D]``, edge ``[B, G, D]`` and goal ``[B, G, D]`` embeddings."""
        return self.encode_scene(batch)[:3]

    def encode_scene(self, batch: Batch) -> tuple[Tensor, ...]:
        """:meth:`forward`'s three embeddings, then the scene memory for decoders that attend
        to it themselves: tokens ``[B, 1 + N + L + G, D]`` (the actor, its neighbours, the lane
        pieces, the goal paths), their poses ``[B, 1 + N + L + G, 3]`` and masks."""
        if batch.neighbours is None:
            raise ValueError(
                "model/encoder=scene needs the scene fields: set data.samples.scene.enabled=true"
            )
        actor, edges, goals = self.graph(batch)
        agents, agent_pose, agent_mask = self._agents(batch)
        lanes, lane_pose, lane_mask = self._lanes(batch)
        lanes = self.lane_lane(lanes, lane_pose, lanes, lane_pose, lane_mask, lane_mask)
        origin = torch.zeros_like(agent_pose[:, :1])
        tokens = torch.cat([actor[:, None], agents], 1)
        poses = torch.cat([origin, agent_pose], 1)
        masks = torch.cat([torch.ones_like(agent_mask[:, :1]), agent_mask], 1)
        tokens = self.agent_lane(tokens, poses, lanes, lane_pose, lane_mask, masks)
        tokens = self.agent_agent(tokens, poses, tokens, poses, masks, masks)
        memory = torch.cat([tokens, lanes], 1)
        memory_pose = torch.cat([poses, lane_pose], 1)
        memory_mask = torch.cat([masks, lane_mask], 1)
        goal_pose = self._goal_pose(batch)
        goals = self.goal_scene(goals, goal_pose, memory, memory_pose, memory_mask, batch.goal_mask)
        goals = goals * batch.goal_mask[..., None]
        return (
            tokens[:, 0],
            edges,
            goals,
            torch.cat([memory, goals], 1),
            torch.cat([memory_pose, goal_pose], 1),
            torch.cat([memory_mask, batch.goal_mask], 1),
        )

    def _agents(self, batch: Batch) -> tuple[Tensor, Tensor, Tensor]:
        """Neighbour tokens ``[B, N, D]``, their last usable poses ``[B, N, 3]`` and masks."""
        states, valid = batch.neighbours, batch.neighbour_valid  # [B, N, H, 5], [B, N, H]
        steps = valid.shape[-1]
        last = steps - 1 - valid.flip(-1).to(torch.int8).argmax(-1)  # [B, N]
        pose = states.gather(2, last[..., None, None].expand(-1, -1, 1, 5))[:, :, 0, :3]
        mask = valid.any(-1)
        # the MLP runs on the neighbours with a usable step only (most slots are padding)
        states, valid, seen = states[mask], valid[mask], pose[mask]  # [V, H, 5], [V, H], [V, 3]
        local = to_pose_frame(states[..., :2], seen)
        turn = states[..., 2] - seen[..., 2:3]
        velocity = torch.stack(rotate_into(states[..., 3], states[..., 4], seen[..., 2:3]), -1)
        features = (
            torch.cat(
                [
                    local / FEATURE_SCALE,
                    torch.stack([torch.cos(turn), torch.sin(turn)], -1),
                    velocity / FEATURE_SCALE,
                    valid[..., None].to(states.dtype),
                ],
                -1,
            )
            * valid[..., None]
        )
        encoded = self.agent_in(features.flatten(-2)) + self.agent_type(
            batch.neighbour_type[mask].long()
        )
        tokens = encoded.new_zeros(*mask.shape, encoded.shape[-1]).index_put((mask,), encoded)
        return tokens, pose * mask[..., None], mask

    def _lanes(self, batch: Batch) -> tuple[Tensor, Tensor, Tensor]:
        """Lane tokens ``[B, L, D]``, poses ``[B, L, 3]`` (midpoint, first-to-last direction)
        and masks."""
        points, mask = batch.lane_pieces, batch.lane_piece_valid  # [B, L, S, 2], [B, L]
        middle = points[:, :, points.shape[2] // 2]
        direction = points[:, :, -1] - points[:, :, 0]
        pose = torch.cat([middle, torch.atan2(direction[..., 1], direction[..., 0])[..., None]], -1)
        local = to_pose_frame(points, pose) / FEATURE_SCALE
        tokens = self.lane_in(local.flatten(-2)) * mask[..., None]
        return tokens, pose * mask[..., None], mask

    def _goal_pose(self, batch: Batch) -> Tensor:
        """``[B, G, 3]`` each goal path's point ``goal_pose_station`` metres ahead of the
        actor's projection and the path's direction there."""
        stations = batch.goal_stations  # [B, G, P]
        index = (stations - self.goal_pose_station).abs().argmin(-1)  # [B, G]
        last = batch.goal_paths.shape[2] - 1
        at = batch.goal_paths.gather(2, index[..., None, None].expand(-1, -1, 1, 2))[:, :, 0]
        ahead = batch.goal_paths.gather(
            2, index.clamp(max=last - 1)[..., None, None].expand(-1, -1, 1, 2) + 1
        )[:, :, 0]
        behind = batch.goal_paths.gather(
            2, index.clamp(max=last - 1)[..., None, None].expand(-1, -1, 1, 2)
        )[:, :, 0]
        direction = ahead - behind
        heading = torch.atan2(direction[..., 1], direction[..., 0])
        return torch.cat([at, heading[..., None]], -1) * batch.goal_mask[..., None]
