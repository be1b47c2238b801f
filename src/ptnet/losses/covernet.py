"""The CoverNet loss (Phan-Minh et al. 2020): cross-entropy to the set member closest to the
ground truth."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.metrics.trajectory import mean_displacement
from ptnet.models.prediction import Prediction


class CoverNetLoss(nn.Module):
    """Cross-entropy on the valid mode closest to the ground truth (mean L2 over the steps;
    ties to the lowest index). The modes are fixed, so the matching passes no gradient and the
    loss trains only the logits.

    Besides ``loss`` it reports ``set_error``: the mean L2 (metres) of the matched member, the
    error floor of the set for these actors.
    """

    def forward(self, prediction: Prediction, batch: Batch) -> dict[str, Tensor]:
        with torch.no_grad():
            distance = mean_displacement(prediction.trajectories, batch.future)
            distance = distance.masked_fill(~prediction.mode_mask, float("inf"))
            set_error, target = distance.min(-1)
        loss = F.nll_loss(prediction.log_probs, target)
        return {"loss": loss, "set_error": set_error.mean()}
