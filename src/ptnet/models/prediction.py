"""The prediction structure every net returns."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class Prediction:
    """Multi-modal predictions for B actors with M modes over T future steps (actor frame).

    Attributes:
        trajectories: ``[B, M, T, 2]`` positions, metres.
        log_probs: ``[B, M]`` mode log-probabilities; ``-inf`` where ``mode_mask`` is False.
        mode_mask: ``[B, M]`` True for real modes (modes of padded goals are False).
        headings: ``[B, M, T]`` box headings (radians), or None for nets that predict only
            positions (metrics then use the motion heading).
        speeds: ``[B, M, T]`` m/s, or None.
        accelerations: ``[B, M, T]`` longitudinal acceleration profile (m/s^2), or None.
        goal_index: ``[B, M]`` goal path each mode follows, or None for nets without goals.
    """

    trajectories: Tensor
    log_probs: Tensor
    mode_mask: Tensor
    headings: Tensor | None = None
    speeds: Tensor | None = None
    accelerations: Tensor | None = None
    goal_index: Tensor | None = None

    def most_probable(self) -> Tensor:
        """``[B]`` index of the most probable mode."""
        return self.log_probs.argmax(dim=-1)

    def probabilities(self) -> Tensor:
        """``[B, M]`` mode probabilities (0 for masked modes)."""
        return torch.where(self.mode_mask, self.log_probs.exp(), torch.zeros_like(self.log_probs))
