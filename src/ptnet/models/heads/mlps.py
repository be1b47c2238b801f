"""The per-goal MLPs both goal heads share: regression outputs and mode logits."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ptnet.models.layers import MLP


def profile_and_mode_mlps(
    hidden_dim: int, modes: int, values: int, separate_mode_network: bool
) -> tuple[MLP, MLP | None]:
    """The MLP of ``modes * values`` regression outputs per goal and, with
    ``separate_mode_network``, the mode network of ``modes`` logits (without it the regression
    MLP has one more output per mode, the logit). Every last layer starts at zero: zero
    residuals (constant speed along every path) and uniform modes; random initial profiles
    would brake some rollouts to a standstill from the first step."""
    per_mode = values if separate_mode_network else values + 1
    mlps = [MLP(3 * hidden_dim, hidden_dim, modes * per_mode)]
    if separate_mode_network:
        mlps.append(MLP(3 * hidden_dim, hidden_dim, modes))
    for mlp in mlps:
        nn.init.zeros_(mlp[-1].weight)
        nn.init.zeros_(mlp[-1].bias)
    return mlps[0], mlps[1] if separate_mode_network else None


def profiles_and_logits(
    mlp: MLP, mode_mlp: MLP | None, features: Tensor, modes: int, values: int
) -> tuple[Tensor, Tensor]:
    """Regression outputs ``[B, G, N, values]`` and logits ``[B, G, N]`` of ``features
    [B, G, 3 D]`` (see :func:`profile_and_mode_mlps`)."""
    if mode_mlp is None:
        out = mlp(features).unflatten(-1, (modes, values + 1))
        return out[..., :-1], out[..., -1]
    return mlp(features).unflatten(-1, (modes, values)), mode_mlp(features)


def goal_inputs(actor: Tensor, edges: Tensor, goals: Tensor) -> Tensor:
    """The per-goal input ``[B, G, 3 D]`` of the goal heads' MLPs: the actor embedding
    ``[B, D]`` beside each goal's edge and goal embeddings ``[B, G, D]``."""
    return torch.cat([actor[:, None].expand_as(edges), edges, goals], dim=-1)
