"""The constant-velocity baseline: the physics floor every learned model must beat."""

from __future__ import annotations

import torch
from torch import nn

from ptnet.data.batch import Batch
from ptnet.models.prediction import Prediction


class ConstantVelocity(nn.Module):
    """One mode: the actor keeps its current speed and heading (straight along +x).

    Args:
        future_steps: T, number of predicted steps.
        dt: seconds between steps.
    """

    def __init__(self, future_steps: int, dt: float):
        super().__init__()
        self.register_buffer("times", dt * torch.arange(1, future_steps + 1), persistent=False)

    def forward(self, batch: Batch) -> Prediction:
        distance = batch.current_speed[:, None] * self.times  # [B, T]
        trajectories = torch.stack([distance, torch.zeros_like(distance)], dim=-1)[:, None]
        batch_size = len(batch)
        return Prediction(
            trajectories=trajectories,
            log_probs=torch.zeros(batch_size, 1, device=distance.device),
            mode_mask=torch.ones(batch_size, 1, dtype=torch.bool, device=distance.device),
            headings=torch.zeros_like(distance)[:, None],
            speeds=batch.current_speed[:, None, None].expand(-1, 1, distance.shape[1]),
            accelerations=torch.zeros_like(distance)[:, None],
        )
