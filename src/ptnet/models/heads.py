"""Output heads on top of the goal-graph encoding."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ptnet.models.layers import MLP


class TemporalProfileHead(nn.Module):
    """For every goal, N acceleration profiles over the horizon and one logit per profile.

    Each profile is squashed by a scaled tanh into ``(-max_accel, max_accel)`` m/s^2.

    Args:
        hidden_dim: size of the actor, edge and goal embeddings.
        future_steps: T, steps per profile.
        temporal_modes: N, profiles per goal.
        max_accel: bound of the scaled tanh, m/s^2 (the paper's 8).
    """

    def __init__(
        self, hidden_dim: int, future_steps: int, temporal_modes: int = 1, max_accel: float = 8.0
    ):
        super().__init__()
        if temporal_modes < 1:
            raise ValueError(f"model.temporal_modes must be >= 1, got {temporal_modes}")
        if not max_accel > 0:
            raise ValueError(f"model.max_accel must be > 0 m/s^2, got {max_accel}")
        self.future_steps = future_steps
        self.temporal_modes = temporal_modes
        self.max_accel = max_accel
        self.mlp = MLP(3 * hidden_dim, hidden_dim, temporal_modes * (future_steps + 1))

    def forward(self, actor: Tensor, edges: Tensor, goals: Tensor) -> tuple[Tensor, Tensor]:
        """``actor [B, D]``, ``edges`` and ``goals [B, G, D]`` -> accelerations
        ``[B, G, N, T]`` (m/s^2) and logits ``[B, G, N]``."""
        features = torch.cat([actor[:, None].expand_as(edges), edges, goals], dim=-1)
        out = self.mlp(features).unflatten(-1, (self.temporal_modes, self.future_steps + 1))
        return self.max_accel * torch.tanh(out[..., :-1]), out[..., -1]
