"""Output heads on top of the goal-graph encoding."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.models.layers import MLP
from ptnet.validation import require_at_least


def _profile_and_mode_mlps(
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


def _profiles_and_logits(
    mlp: MLP, mode_mlp: MLP | None, features: Tensor, modes: int, values: int
) -> tuple[Tensor, Tensor]:
    """Regression outputs ``[B, G, N, values]`` and logits ``[B, G, N]`` of ``features
    [B, G, 3 D]`` (see :func:`_profile_and_mode_mlps`)."""
    if mode_mlp is None:
        out = mlp(features).unflatten(-1, (modes, values + 1))
        return out[..., :-1], out[..., -1]
    return mlp(features).unflatten(-1, (modes, values)), mode_mlp(features)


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
        temporal_modes: N, profiles per goal.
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
    ):
        super().__init__()
        require_at_least("model.temporal_modes", temporal_modes, 1)
        require_at_least("model.profile_knots", knots, 2)
        knots = min(knots, future_steps)
        if not max_accel > 0:
            raise ValueError(f"model.max_accel must be > 0 m/s^2, got {max_accel}")
        self.future_steps = future_steps
        self.temporal_modes = temporal_modes
        self.max_accel = max_accel
        self.knots = knots
        self.mlp, self.mode_mlp = _profile_and_mode_mlps(
            hidden_dim, temporal_modes, knots, separate_mode_network
        )

    def forward(self, actor: Tensor, edges: Tensor, goals: Tensor) -> tuple[Tensor, Tensor]:
        """``actor [B, D]``, ``edges`` and ``goals [B, G, D]`` -> accelerations
        ``[B, G, N, T]`` (m/s^2) and logits ``[B, G, N]``."""
        features = torch.cat([actor[:, None].expand_as(edges), edges, goals], dim=-1)
        profiles, logits = _profiles_and_logits(
            self.mlp, self.mode_mlp, features, self.temporal_modes, self.knots
        )
        knots = self.max_accel * torch.tanh(profiles)
        if self.knots != self.future_steps:
            knots = F.interpolate(
                knots.flatten(0, -2)[:, None],
                size=self.future_steps,
                mode="linear",
                align_corners=True,
            ).view(*knots.shape[:-1], -1)
        return knots, logits


class PathFrameHead(nn.Module):
    """GoalNet's trajectory head: for every goal, N trajectories regressed directly in that
    path's frame (along-track and cross-track offsets per step), a heading offset per step
    and one logit per trajectory.

    Outputs are residuals; the net adds them to a constant-speed motion along the path, the
    same starting point PTNet's zero-acceleration profiles give (the residual layer starts at
    zero). The logits come from a separate mode network as in
    :class:`TemporalProfileHead`, so both goal nets classify alike.

    Args:
        hidden_dim: size of the actor, edge and goal embeddings.
        future_steps: T.
        temporal_modes: N trajectories per goal.
        position_scale: metres per unit of the along/cross outputs.
        separate_mode_network: logits from their own MLP (True) or from the trajectories' MLP.
    """

    def __init__(
        self,
        hidden_dim: int,
        future_steps: int,
        temporal_modes: int = 1,
        position_scale: float = 10.0,
        separate_mode_network: bool = True,
    ):
        super().__init__()
        require_at_least("model.temporal_modes", temporal_modes, 1)
        self.future_steps = future_steps
        self.temporal_modes = temporal_modes
        self.position_scale = position_scale
        self.mlp, self.mode_mlp = _profile_and_mode_mlps(
            hidden_dim, temporal_modes, 3 * future_steps, separate_mode_network
        )

    def forward(
        self, actor: Tensor, edges: Tensor, goals: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``actor [B, D]``, ``edges``/``goals [B, G, D]`` -> along and cross residuals
        ``[B, G, N, T]`` (metres), heading residuals ``[B, G, N, T]`` (radians) and logits
        ``[B, G, N]``."""
        features = torch.cat([actor[:, None].expand_as(edges), edges, goals], dim=-1)
        t = self.future_steps
        out, logits = _profiles_and_logits(
            self.mlp, self.mode_mlp, features, self.temporal_modes, 3 * t
        )
        along, cross, heading = out[..., :t], out[..., t : 2 * t], out[..., 2 * t :]
        return along * self.position_scale, cross * self.position_scale, heading, logits
