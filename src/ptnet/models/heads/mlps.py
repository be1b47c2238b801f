"""The per-goal MLPs both goal heads share: regression outputs and mode logits.

Modes per goal: the paper's N temporal modes, then *reserve profiles* up to ``fill_modes`` (the
benchmark's K, ``metrics.modes``), so that an actor with a single goal path still has K modes
(:func:`profiles_per_goal`). The reserve profiles are an add-on that cannot change the paper's
net: an MLP of their own reads the embeddings detached and gives their regression outputs and a
*gate* per goal, ``q(temporal | goal), q(reserve j | goal)``. The paper's logits keep ranking
the goals and temporal modes (:func:`goal_mode_outputs`):

    p(goal, temporal n) = p_paper(goal, n) q(temporal | goal)
    p(goal, reserve j)  = p_paper(goal) q(reserve j | goal)

With one temporal mode the paper's logits get exactly the paper's classification gradient and
the encoder and temporal modes the paper's regression; the reserve profiles compete for the
futures winner-takes-all among themselves and the gate learns how often each one is the best
(:class:`ptnet.losses.goal_modes.GoalModeLoss`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor, nn

from ptnet.config_checks import require_at_least, require_count
from ptnet.models.fallback import acceleration_ladder
from ptnet.models.layers import MLP


def profiles_per_goal(temporal_modes: int, fill_modes: int | None) -> int:
    """Modes per goal: the ``temporal_modes`` N and enough reserve profiles that a single goal
    fills ``fill_modes`` K (``max(N, K)``; None or 0: N, the paper's layout)."""
    require_at_least("temporal_modes", temporal_modes, 1)
    if fill_modes is None:
        return temporal_modes
    fill_modes = require_count("fill_modes", fill_modes, 0, noun="mode count")
    return max(temporal_modes, fill_modes)


def reserve_ladder(temporal_modes: int, modes: int) -> list[float]:
    """The constant accelerations (m/s^2) the reserve profiles of a goal start from, one per
    mode past the ``temporal_modes``: ``+a, -a, +2a, ...`` around the temporal modes' zero
    start (:func:`ptnet.models.fallback.acceleration_ladder`), so that winner-takes-all
    training sees distinct profiles from the first step."""
    return acceleration_ladder("constant_velocity", modes - temporal_modes + 1)[1:]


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


def reserve_mlp(hidden_dim: int, values: int, starts: list[Tensor]) -> MLP | None:
    """The MLP of the reserve profiles (None without any): ``values`` regression outputs per
    reserve profile, then the goal's gate logits (temporal modes first). Zero last-layer
    weights; as biases each profile's start ``[V]`` (V <= ``values``: its leading outputs, the
    rest zero) and a gate of one half on the temporal modes, the rest shared evenly."""
    if not starts:
        return None
    reserves = len(starts)
    mlp = MLP(3 * hidden_dim, hidden_dim, reserves * values + reserves + 1)
    nn.init.zeros_(mlp[-1].weight)
    with torch.no_grad():
        bias = torch.zeros(reserves, values)
        for mode, start in enumerate(starts):
            bias[mode, : len(start)] = start
        gate = torch.zeros(reserves + 1)
        gate[0] = math.log(reserves)
        mlp[-1].bias.copy_(torch.cat([bias.flatten(), gate]))
    return mlp


class GoalModeOutputs(NamedTuple):
    """What :func:`goal_mode_outputs` returns."""

    values: Tensor  # [B, G, P, values] regression outputs per mode
    logits: Tensor  # [B, G, P], unnormalised
    hidden: Tensor  # [B, G, hidden_dim], the regression MLP's last hidden layer
    reserve_hidden: Tensor | None  # [B, G, hidden_dim], the reserve MLP's (None without it)


def goal_mode_outputs(
    mlp: MLP,
    mode_mlp: MLP | None,
    reserve: MLP | None,
    features: Tensor,
    temporal_modes: int,
    values: int,
) -> GoalModeOutputs:
    """Regression outputs ``[B, G, P, values]`` and logits ``[B, G, P]`` of ``features
    [B, G, 3 D]``: the N ``temporal_modes`` from ``mlp`` (and ``mode_mlp``, see
    :func:`profile_and_mode_mlps`), then the reserve profiles from ``reserve`` on the detached
    features (:func:`reserve_mlp`), their logits gated as the module docstring says. The logits
    are unnormalised: a softmax over the valid goals' modes gives ``p(goal, mode)``. The two
    MLPs' last hidden layers come with them, for further per-mode outputs read from the same
    features (PTNet's lateral offsets and map-free curvatures)."""
    extra = mode_mlp is None
    hidden = mlp.hidden(features)
    out = mlp[-1](hidden).unflatten(-1, (temporal_modes, values + extra))
    if extra:
        out, logits = out[..., :-1], out[..., -1]
    else:
        logits = mode_mlp(features)
    if reserve is None:
        return GoalModeOutputs(out, logits, hidden, None)
    reserve_hidden = reserve.hidden(features.detach())
    raw = reserve[-1](reserve_hidden)
    reserves = (raw.shape[-1] - 1) // (values + 1)
    profiles = raw[..., : reserves * values].unflatten(-1, (reserves, values))
    log_gate = raw[..., reserves * values :].log_softmax(-1)
    logits = torch.cat(
        [
            logits + log_gate[..., :1],
            logits.logsumexp(-1, keepdim=True) + log_gate[..., 1:],
        ],
        -1,
    )
    return GoalModeOutputs(torch.cat([out, profiles], -2), logits, hidden, reserve_hidden)


def zero_layer(hidden_dim: int, outputs: int) -> nn.Linear:
    """A linear layer from a hidden layer to ``outputs`` values, weights and bias zero."""
    layer = nn.Linear(hidden_dim, outputs)
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def mode_values(
    out: nn.Linear,
    reserve_out: nn.Linear | None,
    hidden: Tensor,
    reserve_hidden: Tensor | None,
    values: int,
) -> Tensor:
    """``[..., M, values]``: ``out``'s values of each temporal mode from ``hidden [...,
    hidden_dim]``, then ``reserve_out``'s of each reserve mode from ``reserve_hidden``."""
    raw = out(hidden).unflatten(-1, (-1, values))
    if reserve_out is None:
        return raw
    if reserve_hidden is None:
        raise ValueError("reserve modes' values need the head's reserve hidden layer, got None")
    return torch.cat([raw, reserve_out(reserve_hidden).unflatten(-1, (-1, values))], -2)


def goal_inputs(actor: Tensor, edges: Tensor, goals: Tensor) -> Tensor:
    """The per-goal input ``[B, G, 3 D]`` of the goal heads' MLPs: the actor embedding
    ``[B, D]`` beside each goal's edge and goal embeddings ``[B, G, D]``."""
    return torch.cat([actor[:, None].expand_as(edges), edges, goals], dim=-1)
