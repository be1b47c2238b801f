"""The propose-and-refine loss: winner-takes-all regression of both stages and a mode
classification, as QCNet trains (from its description)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.data.batch import Batch
from ptnet.metrics.trajectory import mean_displacement
from ptnet.models.nets.propose_refine import ProposeRefinePrediction


class ProposeRefineLoss(nn.Module):
    """For each actor the winner is the refined mode of lowest ADE against the future (a hard
    assignment, no gradient); the loss is the smooth-L1 error of the winner's proposal and of
    its refinement (summed over x/y, averaged over the steps and actors) plus the
    cross-entropy of the mode logits to the winner.

    Args:
        proposal_weight, refinement_weight, classification_weight: the terms' weights (>= 0).
    """

    def __init__(
        self,
        proposal_weight: float = 1.0,
        refinement_weight: float = 1.0,
        classification_weight: float = 1.0,
    ):
        super().__init__()
        for name, value in (
            ("proposal_weight", proposal_weight),
            ("refinement_weight", refinement_weight),
            ("classification_weight", classification_weight),
        ):
            require_at_least(f"model.module.loss.{name}", value, 0)
        self.weights = (proposal_weight, refinement_weight, classification_weight)

    def forward(self, prediction: ProposeRefinePrediction, batch: Batch) -> dict[str, Tensor]:
        if not isinstance(prediction, ProposeRefinePrediction) or prediction.proposals is None:
            raise ValueError(
                "ProposeRefineLoss needs a ProposeRefinePrediction with proposals "
                "(ptnet.models.nets.propose_refine.ProposeRefine)"
            )
        with torch.no_grad():
            winner = mean_displacement(prediction.trajectories, batch.future).argmin(-1)
        rows = torch.arange(len(winner), device=winner.device)

        def regression(trajectories: Tensor) -> Tensor:
            error = F.smooth_l1_loss(trajectories[rows, winner], batch.future, reduction="none")
            return error.sum(-1).mean()

        proposal = regression(prediction.proposals)
        refinement = regression(prediction.trajectories)
        classification = F.nll_loss(prediction.log_probs, winner)
        w_proposal, w_refinement, w_classification = self.weights
        loss = w_proposal * proposal + w_refinement * refinement + w_classification * classification
        return {
            "loss": loss,
            "proposal": proposal,
            "refinement": refinement,
            "classification": classification,
        }
