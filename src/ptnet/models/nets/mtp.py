"""Multiple Trajectory Prediction (MTP, Cui et al. 2019) on the pooled, goal-free context."""

from __future__ import annotations

import torch
from torch import nn

from ptnet.config_checks import require_at_least
from ptnet.data.batch import Batch
from ptnet.data.features import FEATURE_SCALE
from ptnet.models.encoders.pooled_context import PooledContext
from ptnet.models.layers import MLP
from ptnet.models.prediction import Prediction


class MTP(nn.Module):
    """Regresses M free-form trajectories and a logit per mode from the scene context.

    One MLP head maps the ``[B, 2 D]`` context to, per mode, T positions, T headings and a
    logit. Positions are emitted in units of :data:`ptnet.data.features.FEATURE_SCALE` (10 m),
    the scale of the inputs, and returned in metres; headings (radians) are predicted
    independently of the positions, as in the original model, so nothing ties them to the
    direction of motion. Modes are not anchored to goals: every mode is valid.

    Args:
        context: the scene encoder, ``Batch -> [B, context.out_dim]``.
        hidden_dim: hidden size of the head.
        future_steps: T, predicted steps per mode.
        num_modes: M, trajectories per actor.
    """

    def __init__(
        self, context: PooledContext, hidden_dim: int, future_steps: int, num_modes: int = 3
    ):
        super().__init__()
        require_at_least("num_modes", num_modes, 1)
        require_at_least("future_steps", future_steps, 1)
        require_at_least("hidden_dim", hidden_dim, 1)
        self.context = context
        self.future_steps = future_steps
        self.num_modes = num_modes
        self.head = MLP(context.out_dim, hidden_dim, num_modes * (3 * future_steps + 1))

    def forward(self, batch: Batch) -> Prediction:
        """``batch`` -> Prediction with trajectories ``[B, M, T, 2]`` (m), headings
        ``[B, M, T]`` (rad), log-probabilities ``[B, M]`` and an all-True mode mask."""
        t = self.future_steps
        out = self.head(self.context(batch)).unflatten(-1, (self.num_modes, 3 * t + 1))
        trajectories = FEATURE_SCALE * out[..., : 2 * t].unflatten(-1, (t, 2))
        headings = out[..., 2 * t : 3 * t]
        logits = out[..., -1]
        return Prediction(
            trajectories=trajectories,
            log_probs=torch.log_softmax(logits, dim=-1),
            mode_mask=torch.ones_like(logits, dtype=torch.bool),
            headings=headings,
        )
