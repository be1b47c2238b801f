"""A goal-free scene context for nets without goal anchoring (MTP, MultiPath, CoverNet)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.encoders.scene import SceneEncoder
from ptnet.models.layers import masked_mean


class PooledContext(nn.Module):
    """The encoder's actor embedding next to a masked mean of its goal-path embeddings: the
    same actor encoding and map information PTNet sees (the goal graph's, or the scene
    encoder's), without anchoring any output to a goal. Output ``[B, 2 D]`` with
    ``D = encoder.hidden_dim``."""

    def __init__(self, encoder: GoalGraphEncoder | SceneEncoder):
        super().__init__()
        self.encoder = encoder
        self.out_dim = 2 * encoder.hidden_dim

    def forward(self, batch: Batch) -> Tensor:
        actor, _, goals = self.encoder(batch)
        pooled = masked_mean(goals, batch.goal_mask[..., None], dim=1)
        return torch.cat([actor, pooled], dim=-1)
