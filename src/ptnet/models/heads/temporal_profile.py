"""PTNet's temporal-profile head: N acceleration profiles per goal and their logits."""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.models.heads.mlps import (
    goal_inputs,
    goal_mode_outputs,
    profile_and_mode_mlps,
    profiles_per_goal,
    reserve_ladder,
    reserve_mlp,
)


class TemporalProfileHead(nn.Module):
    """For every goal, N acceleration profiles over the horizon and one logit per profile.

    A profile is predicted at ``knots`` evenly spaced times over the horizon, squashed by a
    scaled tanh into ``(-max_accel, max_accel)`` m/s^2, and interpolated linearly to the T
    steps (a convex combination, so the bound holds at every step). Knots keep the profiles
    free of step-to-step jitter that the positions barely see; ``knots >= T`` predicts every
    step directly (on coarse grids such as nuScenes' 2 Hz the steps themselves are the knots).

    The logits come from a mode network of their own, as in the paper, so that the profile
    regression (whose gradients are much larger) does not drown the classification in shared
    layers; ``separate_mode_network=False`` predicts both with one MLP.

    Args:
        hidden_dim: size of the actor, edge and goal embeddings.
        future_steps: T, steps per profile.
        temporal_modes: N, the paper's profiles per goal.
        fill_modes: K; profiles per goal are ``max(N, K)``, the ones past N reserve profiles
            (:mod:`ptnet.models.heads.mlps`, an MLP of their own on the detached embeddings)
            starting from constant accelerations; None: N.
        max_accel: bound of the scaled tanh, m/s^2 (the paper's 8).
        knots: profile values predicted per mode, at least 2; capped at T.
        separate_mode_network: logits from their own MLP (True) or from the profiles' MLP.
    """

    def __init__(
        self,
        hidden_dim: int,
        future_steps: int,
        temporal_modes: int = 1,
        max_accel: float = 8.0,
        knots: int = 13,
        separate_mode_network: bool = True,
        fill_modes: int | None = None,
    ):
        super().__init__()
        require_at_least("knots", knots, 2)
        knots = min(knots, future_steps)
        if not max_accel > 0:
            raise ValueError(f"max_accel must be > 0 m/s^2, got {max_accel}")
        self.future_steps = future_steps
        self.temporal_modes = temporal_modes
        self.modes = profiles_per_goal(temporal_modes, fill_modes)
        self.max_accel = max_accel
        self.knots = knots
        self.mlp, self.mode_mlp = profile_and_mode_mlps(
            hidden_dim, temporal_modes, knots, separate_mode_network
        )
        ladder = torch.tensor(reserve_ladder(temporal_modes, self.modes)) / max_accel
        self.reserve_mlp = reserve_mlp(
            hidden_dim,
            knots,
            [torch.atanh(a).expand(knots) for a in ladder],
        )

    def forward(self, actor: Tensor, edges: Tensor, goals: Tensor) -> ProfileOutputs:
        """``actor [B, D]``, ``edges`` and ``goals [B, G, D]`` -> the :class:`ProfileOutputs`:
        accelerations ``[B, G, N, T]`` (m/s^2) and logits ``[B, G, N]``, N the modes per goal,
        and the MLPs' last hidden layers."""
        outputs = goal_mode_outputs(
            self.mlp, self.mode_mlp, self.reserve_mlp, goal_inputs(actor, edges, goals),
            self.temporal_modes, self.knots,
        )  # fmt: skip
        knots = self.max_accel * torch.tanh(outputs.values)
        if self.knots != self.future_steps:
            knots = F.interpolate(
                knots.flatten(0, -2)[:, None],
                size=self.future_steps,
                mode="linear",
                align_corners=True,
            ).view(*knots.shape[:-1], -1)
        return ProfileOutputs(knots, outputs.logits, outputs.hidden, outputs.reserve_hidden)


class ProfileOutputs(NamedTuple):
    """What :class:`TemporalProfileHead` returns."""

    accelerations: Tensor  # [B, G, N, T], m/s^2
    logits: Tensor  # [B, G, N], unnormalised
    hidden: Tensor  # [B, G, hidden_dim]: the profile MLP's last hidden layer, which PTNet's
    # lateral offsets and map-free curvatures read too (one per-goal trajectory MLP)
    reserve_hidden: Tensor | None  # [B, G, hidden_dim]: the reserve profiles' MLP's, or None
