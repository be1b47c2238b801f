"""GoalNet's head: N trajectories per goal regressed in the path frame, and their logits."""

from __future__ import annotations

from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.models.heads.mlps import goal_inputs, profile_and_mode_mlps, profiles_and_logits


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
        require_at_least("temporal_modes", temporal_modes, 1)
        self.future_steps = future_steps
        self.temporal_modes = temporal_modes
        self.position_scale = position_scale
        self.mlp, self.mode_mlp = profile_and_mode_mlps(
            hidden_dim, temporal_modes, 3 * future_steps, separate_mode_network
        )

    def forward(
        self, actor: Tensor, edges: Tensor, goals: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``actor [B, D]``, ``edges``/``goals [B, G, D]`` -> along and cross residuals
        ``[B, G, N, T]`` (metres), heading residuals ``[B, G, N, T]`` (radians) and logits
        ``[B, G, N]``."""
        features = goal_inputs(actor, edges, goals)
        t = self.future_steps
        out, logits = profiles_and_logits(
            self.mlp, self.mode_mlp, features, self.temporal_modes, 3 * t
        )
        along, cross, heading = out[..., :t], out[..., t : 2 * t], out[..., 2 * t :]
        return along * self.position_scale, cross * self.position_scale, heading, logits
