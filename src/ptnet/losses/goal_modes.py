"""The paper's loss for goal-based nets with temporal modes (PTNet, GoalNet)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.metrics.trajectory import mean_displacement
from ptnet.models.prediction import Prediction


def goal_mode_targets(prediction: Prediction, batch: Batch) -> Tensor:
    """Target mode probabilities ``[B, M]``: ``1/|G*|`` for each goal the future matches, times
    one-hot on that goal's temporal mode closest to the ground truth (mean L2 over steps).

    Modes must be goal-major (mode ``g * N + n``), as :class:`ptnet.models.nets.ptnet.PTNet` orders
    them.
    """
    b, m, t, _ = prediction.trajectories.shape
    g = batch.goal_mask.shape[1]
    if m % g:
        raise ValueError(f"{m} modes do not split into {g} goals: modes must be goal-major")
    distance = mean_displacement(prediction.trajectories, batch.future)
    best = distance.detach().reshape(b, g, m // g).argmin(-1)
    temporal = F.one_hot(best, m // g).to(distance.dtype)
    match = (batch.goal_match & batch.goal_mask).to(distance.dtype)
    spatial = match / match.sum(-1, keepdim=True).clamp_min(1.0)
    return (spatial[:, :, None] * temporal).reshape(b, m)


class GoalModeLoss(nn.Module):
    """Mode classification (cross-entropy to :func:`goal_mode_targets`) plus the
    target-weighted smooth-L1 error of every mode's trajectory, averaged over actors: the
    paper's loss.

    Nets that predict headings independently of their positions (GoalNet) also need a heading
    target: ``heading_weight > 0`` adds the target-weighted smooth-L1 of the wrapped heading
    error. PTNet's headings follow from its rollout and need none (weight 0).

    Nets that roll out speeds (PTNet) can also be taught them: ``speed_weight > 0`` adds the
    target-weighted smooth-L1 of the speed error (m/s) at every step. The positions barely see
    the last knots of an acceleration profile (a knot at 6 s moves the 6 s position by
    centimetres), the speeds see every knot, so this term keeps the late profile where the
    ground truth drives.

    Args:
        regression_weight: weight of the trajectory term.
        heading_weight: weight of the heading term.
        speed_weight: weight of the speed term.
    """

    def __init__(
        self, regression_weight: float = 1.0, heading_weight: float = 0.0, speed_weight: float = 0.0
    ):
        super().__init__()
        for name, value in (
            ("regression_weight", regression_weight),
            ("heading_weight", heading_weight),
            ("speed_weight", speed_weight),
        ):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        self.regression_weight = regression_weight
        self.heading_weight = heading_weight
        self.speed_weight = speed_weight

    def forward(self, prediction: Prediction, batch: Batch) -> dict[str, Tensor]:
        target = goal_mode_targets(prediction, batch)
        log_probs = prediction.log_probs.masked_fill(~prediction.mode_mask, 0.0)
        classification = -(target * log_probs).sum(-1).mean()
        error = (
            F.smooth_l1_loss(
                prediction.trajectories,
                batch.future[:, None].expand_as(prediction.trajectories),
                reduction="none",
            )
            .sum(-1)
            .mean(-1)
        )
        regression = (target * error).sum(-1).mean()
        loss = classification + self.regression_weight * regression
        losses = {"classification": classification, "regression": regression}
        if self.heading_weight > 0:
            difference = prediction.headings - batch.future_heading[:, None]
            wrapped = torch.atan2(torch.sin(difference), torch.cos(difference))
            heading_error = F.smooth_l1_loss(
                wrapped, torch.zeros_like(wrapped), reduction="none"
            ).mean(-1)
            losses["heading"] = (target * heading_error).sum(-1).mean()
            loss = loss + self.heading_weight * losses["heading"]
        if self.speed_weight > 0:
            if prediction.speeds is None:
                raise ValueError(
                    "speed_weight > 0 needs a net that predicts speeds (PTNet does); this net's "
                    "prediction has none: set the loss's speed_weight to 0"
                )
            speed_error = F.smooth_l1_loss(
                prediction.speeds,
                batch.future_speed[:, None].expand_as(prediction.speeds),
                reduction="none",
            ).mean(-1)
            losses["speed"] = (target * speed_error).sum(-1).mean()
            loss = loss + self.speed_weight * losses["speed"]
        return {"loss": loss, **losses}
