"""The MTP loss (Cui et al. 2019, as in the nuscenes-devkit): best-mode matching by angle."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.metrics.trajectory import mean_displacement
from ptnet.models.prediction import Prediction

STATIONARY_RADIUS = 0.1
"""Metres: an endpoint this close to the actor (the origin) has no meaningful direction, so its
angle to any other endpoint counts as 0 and the L2 distance decides among such modes."""


def endpoint_angles(pred_endpoints: Tensor, gt_endpoint: Tensor) -> Tensor:
    """Angles ``[B, M]`` in degrees, in ``[0, 180]``, between each predicted endpoint
    ``[B, M, 2]`` and the ground-truth endpoint ``[B, 2]`` as seen from the origin (metres, actor
    frame); 0 where either endpoint lies within :data:`STATIONARY_RADIUS` of the origin."""
    gt = gt_endpoint[:, None].expand_as(pred_endpoints)
    cross = pred_endpoints[..., 0] * gt[..., 1] - pred_endpoints[..., 1] * gt[..., 0]
    dot = (pred_endpoints * gt).sum(-1)
    angle = torch.rad2deg(torch.atan2(cross.abs(), dot))
    stationary = (pred_endpoints.norm(dim=-1) < STATIONARY_RADIUS) | (
        gt.norm(dim=-1) < STATIONARY_RADIUS
    )
    return angle.masked_fill(stationary, 0.0)


def mtp_best_mode(
    pred_endpoints: Tensor,
    gt_endpoint: Tensor,
    pred_trajectories: Tensor,
    gt: Tensor,
    angle_threshold_deg: float,
) -> Tensor:
    """The mode each actor is trained on, ``[B]`` (int64).

    Among the modes whose endpoint lies within ``angle_threshold_deg`` degrees of the
    ground-truth endpoint (:func:`endpoint_angles`), the one with the smallest mean L2 distance
    over the steps to the ground truth; if no mode is within the threshold, the mode with the
    smallest angle (the devkit picks a random one there). Ties go to the lowest mode index.

    Args:
        pred_endpoints: ``[B, M, 2]`` predicted final positions, metres.
        gt_endpoint: ``[B, 2]`` ground-truth final position, metres.
        pred_trajectories: ``[B, M, T, 2]`` predicted positions, metres.
        gt: ``[B, T, 2]`` ground-truth positions, metres.
        angle_threshold_deg: the matching threshold, degrees.
    """
    angle = endpoint_angles(pred_endpoints, gt_endpoint)
    distance = mean_displacement(pred_trajectories, gt)
    within = angle <= angle_threshold_deg
    closest_within = distance.masked_fill(~within, float("inf")).argmin(-1)
    return torch.where(within.any(-1), closest_within, angle.argmin(-1))


class MTPLoss(nn.Module):
    """Cross-entropy on the best mode (:func:`mtp_best_mode`) plus its trajectory and heading
    errors, averaged over actors.

    The trajectory term is the smooth-L1 error of the best mode's positions, summed over x/y and
    averaged over steps (metres); the heading term is the smooth-L1 of the best mode's heading
    error, wrapped to ``[-pi, pi]`` and averaged over steps (radians). The matching itself passes
    no gradient.

    Args:
        regression_weight: weight of the trajectory term.
        heading_weight: weight of the heading term.
        angle_threshold: matching threshold, degrees (the devkit's 5).
    """

    def __init__(
        self,
        regression_weight: float = 1.0,
        heading_weight: float = 1.0,
        angle_threshold: float = 5.0,
    ):
        super().__init__()
        if regression_weight < 0:
            raise ValueError(f"regression_weight must be >= 0, got {regression_weight}")
        if heading_weight < 0:
            raise ValueError(f"heading_weight must be >= 0, got {heading_weight}")
        if not 0 <= angle_threshold <= 180:
            raise ValueError(f"angle_threshold must be in [0, 180] degrees, got {angle_threshold}")
        self.regression_weight = regression_weight
        self.heading_weight = heading_weight
        self.angle_threshold = angle_threshold

    def forward(self, prediction: Prediction, batch: Batch) -> dict[str, Tensor]:
        if prediction.headings is None:
            raise ValueError("MTPLoss needs a net that predicts headings (Prediction.headings)")
        trajectories = prediction.trajectories
        with torch.no_grad():
            best = mtp_best_mode(
                trajectories[:, :, -1],
                batch.future[:, -1],
                trajectories,
                batch.future,
                self.angle_threshold,
            )
        rows = torch.arange(len(best), device=best.device)
        classification = F.nll_loss(prediction.log_probs, best)
        regression = (
            F.smooth_l1_loss(trajectories[rows, best], batch.future, reduction="none")
            .sum(-1)
            .mean(-1)
            .mean()
        )
        error = prediction.headings[rows, best] - batch.future_heading
        wrapped = torch.atan2(torch.sin(error), torch.cos(error))
        heading = F.smooth_l1_loss(wrapped, torch.zeros_like(wrapped))
        loss = classification + self.regression_weight * regression + self.heading_weight * heading
        return {
            "loss": loss,
            "classification": classification,
            "regression": regression,
            "heading": heading,
        }
