"""The MultiPath loss (Chai et al. 2019): anchor classification plus the Gaussian negative
log-likelihood of the ground truth under the matched anchor's regression."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.metrics.trajectory import mean_displacement
from ptnet.models.nets.multipath import MultiPathPrediction


def closest_anchor(anchors: Tensor, future: Tensor) -> Tensor:
    """``[B]`` index of the anchor ``[K, T, 2]`` closest to each ground truth ``[B, T, 2]``
    (mean L2 over the steps, metres; ties to the lowest index)."""
    return mean_displacement(anchors.expand(len(future), -1, -1, -1), future).argmin(-1)


class MultiPathLoss(nn.Module):
    """Cross-entropy on the anchor closest to the ground truth (:func:`closest_anchor`, a hard
    assignment that passes no gradient) plus the negative log-likelihood of the ground truth
    under that anchor's diagonal Gaussian: per step and coordinate, the predicted offset is the
    mean of the ground truth's residual from the anchor, with the predicted log standard
    deviation. The NLL (nats) is summed over x/y, averaged over steps and actors.

    Args:
        regression_weight: weight of the NLL term.
    """

    def __init__(self, regression_weight: float = 1.0):
        super().__init__()
        if regression_weight < 0:
            raise ValueError(f"regression_weight must be >= 0, got {regression_weight}")
        self.regression_weight = regression_weight

    def forward(self, prediction: MultiPathPrediction, batch: Batch) -> dict[str, Tensor]:
        if (
            not isinstance(prediction, MultiPathPrediction)
            or prediction.log_std is None
            or prediction.anchors is None
        ):
            raise ValueError(
                "MultiPathLoss needs a MultiPathPrediction with log_std and anchors "
                "(ptnet.models.nets.multipath.MultiPath)"
            )
        target = closest_anchor(prediction.anchors.detach(), batch.future)
        rows = torch.arange(len(target), device=target.device)
        classification = F.nll_loss(prediction.log_probs, target)
        # (anchor + offset) - future = offset - (future - anchor): the error of the residual
        error = prediction.trajectories[rows, target] - batch.future
        log_std = prediction.log_std[rows, target]
        nll = 0.5 * (error * torch.exp(-log_std)).square() + log_std + 0.5 * math.log(2 * math.pi)
        regression = nll.sum(-1).mean()
        loss = classification + self.regression_weight * regression
        return {"loss": loss, "classification": classification, "nll": regression}
