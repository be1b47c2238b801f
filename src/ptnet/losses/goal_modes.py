"""The paper's loss for goal-based nets with temporal modes (PTNet, GoalNet)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.metrics.trajectory import mean_displacement
from ptnet.models.prediction import Prediction


def _closest_one_hot(distance: Tensor, first: int, last: int) -> Tensor:
    """``[B, G, P]``: one-hot on the mode in ``first:last`` of each goal closest to the ground
    truth (``distance [B, G, P]``), zero elsewhere and where the range is empty."""
    one_hot = torch.zeros_like(distance)
    if last > first:
        best = distance[..., first:last].argmin(-1, keepdim=True) + first
        one_hot.scatter_(-1, best, 1.0)
    return one_hot


def goal_mode_targets(
    prediction: Prediction,
    batch: Batch,
    temporal_modes: int | None = None,
    temporal_share: float = 0.5,
) -> tuple[Tensor, Tensor]:
    """Target mode probabilities and regression weights, both ``[B, M]``.

    Each goal the future matches gets ``1/|G*|``. Of its P modes, the first ``temporal_modes``
    N are the paper's temporal modes and the others reserve profiles
    (:mod:`ptnet.models.heads.mlps`; None: all P are temporal modes). The probability target
    puts ``temporal_share`` of a goal's share on its temporal mode closest to the ground truth
    (mean L2 over steps), the paper's target, and the rest on its closest mode among all P: the
    temporal modes stay the most probable modes of their goals (the most probable mode
    remains the paper's), and a reserve profile is as probable as it is often the best. The
    regression weights put the goal's share on the closest temporal mode and again on the
    closest reserve profile, so the temporal modes train as in the paper and the reserve
    profiles, winner takes all, on the alternatives. Without reserve profiles both are the
    paper's target.

    Modes must be goal-major (mode ``g * P + n``), as :class:`ptnet.models.nets.ptnet.PTNet`
    orders them.
    """
    b, m, t, _ = prediction.trajectories.shape
    g = batch.goal_mask.shape[1]
    if m % g:
        raise ValueError(f"{m} modes do not split into {g} goals: modes must be goal-major")
    per_goal = m // g
    temporal = per_goal if temporal_modes is None else temporal_modes
    if not 1 <= temporal <= per_goal:
        raise ValueError(
            f"temporal_modes={temporal_modes} must be between 1 and the {per_goal} modes per goal"
        )
    distance = mean_displacement(prediction.trajectories, batch.future).detach()
    distance = distance.reshape(b, g, per_goal)
    match = GoalModeLoss.scored_goals(batch).to(distance.dtype)
    spatial = (match / match.sum(-1, keepdim=True).clamp_min(1.0))[:, :, None]
    closest_temporal = _closest_one_hot(distance, 0, temporal)
    probability = spatial * (
        temporal_share * closest_temporal
        + (1.0 - temporal_share) * _closest_one_hot(distance, 0, per_goal)
    )
    weights = spatial * (closest_temporal + _closest_one_hot(distance, temporal, per_goal))
    return probability.reshape(b, m), weights.reshape(b, m)


class GoalModeLoss(nn.Module):
    """Mode classification (cross-entropy to the probability target of
    :func:`goal_mode_targets`) plus the smooth-L1 error of every mode's trajectory weighted by
    its regression weights, averaged over actors: the paper's loss, with reserve profiles
    trained beside the temporal modes.

    Nets that predict headings independently of their positions (GoalNet) also need a heading
    target: ``heading_weight > 0`` adds the target-weighted smooth-L1 of the wrapped heading
    error. PTNet's headings follow from its rollout and need none (weight 0).

    Nets that roll out speeds (PTNet) can also be taught them: ``speed_weight > 0`` adds the
    target-weighted smooth-L1 of the speed error (m/s) at every step. The positions barely see
    the last knots of an acceleration profile (a knot at 6 s moves the 6 s position by
    centimetres), the speeds see every knot, so this term keeps the late profile where the
    ground truth drives.

    Args:
        temporal_modes: N, the paper's modes per goal (the others are reserve profiles); None:
            every mode per goal is a temporal mode.
        temporal_share: of a matched goal's probability target, the share on its closest
            temporal mode, the rest on its closest mode (:func:`goal_mode_targets`).
        regression_weight: weight of the trajectory term.
        heading_weight: weight of the heading term.
        speed_weight: weight of the speed term.
    """

    def __init__(
        self,
        temporal_modes: int | None = None,
        regression_weight: float = 1.0,
        heading_weight: float = 0.0,
        speed_weight: float = 0.0,
        temporal_share: float = 0.5,
    ):
        super().__init__()
        if not 0.0 <= temporal_share <= 1.0:
            raise ValueError(f"temporal_share must be in [0, 1], got {temporal_share}")
        self.temporal_modes = temporal_modes
        self.temporal_share = temporal_share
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

    @staticmethod
    def scored_goals(batch: Batch) -> Tensor:
        """``[B, G]`` bool: the goals whose modes' trajectories the loss reads, those the
        future matches (``goal_match`` of the real goals); every other mode's target and
        regression weight is zero (:func:`goal_mode_targets`)."""
        return batch.goal_match & batch.goal_mask

    def forward(self, prediction: Prediction, batch: Batch) -> dict[str, Tensor]:
        target, weights = goal_mode_targets(
            prediction, batch, self.temporal_modes, self.temporal_share
        )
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
        regression = (weights * error).sum(-1).mean()
        loss = classification + self.regression_weight * regression
        losses = {"classification": classification, "regression": regression}
        if self.heading_weight > 0:
            difference = prediction.headings - batch.future_heading[:, None]
            wrapped = torch.atan2(torch.sin(difference), torch.cos(difference))
            heading_error = F.smooth_l1_loss(
                wrapped, torch.zeros_like(wrapped), reduction="none"
            ).mean(-1)
            losses["heading"] = (weights * heading_error).sum(-1).mean()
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
            losses["speed"] = (weights * speed_error).sum(-1).mean()
            loss = loss + self.speed_weight * losses["speed"]
        return {"loss": loss, **losses}
