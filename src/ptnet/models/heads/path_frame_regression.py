"""GoalNet's head: N trajectories per goal regressed in the path frame, and their logits."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ptnet.models.heads.mlps import (
    goal_inputs,
    goal_mode_outputs,
    profile_and_mode_mlps,
    profiles_per_goal,
    reserve_ladder,
    reserve_mlp,
)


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
        temporal_modes: N, the paper's trajectories per goal.
        fill_modes: K; trajectories per goal are ``max(N, K)``, the ones past N reserve
            trajectories (:mod:`ptnet.models.heads.mlps`, an MLP of their own on the detached
            embeddings) starting from constant accelerations along the path; None: N.
        dt: seconds between steps (places the reserve trajectories' start).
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
        fill_modes: int | None = None,
        dt: float = 0.1,
    ):
        super().__init__()
        self.future_steps = future_steps
        self.temporal_modes = temporal_modes
        self.modes = profiles_per_goal(temporal_modes, fill_modes)
        self.position_scale = position_scale
        self.mlp, self.mode_mlp = profile_and_mode_mlps(
            hidden_dim, temporal_modes, 3 * future_steps, separate_mode_network
        )
        times = dt * torch.arange(1, future_steps + 1)
        self.reserve_mlp = reserve_mlp(
            hidden_dim,
            3 * future_steps,
            [
                0.5 * accel * times.square() / position_scale
                for accel in reserve_ladder(temporal_modes, self.modes)
            ],
        )

    def forward(
        self, actor: Tensor, edges: Tensor, goals: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``actor [B, D]``, ``edges``/``goals [B, G, D]`` -> along and cross residuals
        ``[B, G, N, T]`` (metres), heading residuals ``[B, G, N, T]`` (radians) and logits
        ``[B, G, N]``, N the modes per goal."""
        features = goal_inputs(actor, edges, goals)
        t = self.future_steps
        out, logits = goal_mode_outputs(
            self.mlp, self.mode_mlp, self.reserve_mlp, features, self.temporal_modes, 3 * t
        )[:2]
        along, cross, heading = out[..., :t], out[..., t : 2 * t], out[..., 2 * t :]
        return along * self.position_scale, cross * self.position_scale, heading, logits
