"""GoalNet's graph encoder: one actor node, one node per goal path, one edge per pair."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.data.features import FeatureDims
from ptnet.models.layers import MLP, masked_mean


class GoalGraphEncoder(nn.Module):
    """Encodes each actor's mini graph with ``num_layers`` graph-network layers

        e_ij <- phi_e(v_i, e_ij, g_j)        v_i <- phi_v(v_i, mean_j e_ij)

    (the paper's update: the node update averages the edges of the previous layer). Goal
    nodes have no incoming edges and are not updated. Padded goals are excluded from the mean,
    and their edge embeddings are zeroed.

    Args:
        dims: input feature sizes (actor, goal, flattened edge = T * 2).
        hidden_dim: embedding size of nodes and edges.
        num_layers: graph-network layers (the paper uses 2).
    """

    def __init__(self, dims: FeatureDims, hidden_dim: int = 128, num_layers: int = 2):
        super().__init__()
        self.hidden_dim = hidden_dim
        self.actor_in = MLP(dims.actor, hidden_dim, hidden_dim)
        self.goal_in = MLP(dims.goal, hidden_dim, hidden_dim)
        self.edge_in = MLP(dims.edge, hidden_dim, hidden_dim)
        self.edge_updates = nn.ModuleList(
            MLP(3 * hidden_dim, hidden_dim, hidden_dim) for _ in range(num_layers)
        )
        self.node_updates = nn.ModuleList(
            MLP(2 * hidden_dim, hidden_dim, hidden_dim) for _ in range(num_layers)
        )

    def forward(self, batch: Batch) -> tuple[Tensor, Tensor, Tensor]:
        """Returns actor ``[B, D]``, edge ``[B, G, D]`` and goal ``[B, G, D]`` embeddings."""
        mask = batch.goal_mask[..., None]
        actor = self.actor_in(batch.actor_features)
        goals = self.goal_in(batch.goal_features) * mask
        edges = self.edge_in(batch.edge_features.flatten(-2)) * mask
        for edge_update, node_update in zip(self.edge_updates, self.node_updates, strict=True):
            pooled = masked_mean(edges, mask, dim=1)
            expanded = actor[:, None].expand_as(edges)
            edges = edge_update(torch.cat([expanded, edges, goals], dim=-1)) * mask
            actor = node_update(torch.cat([actor, pooled], dim=-1))
        return actor, edges, goals
