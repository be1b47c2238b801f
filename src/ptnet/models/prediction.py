"""The prediction structure every net returns."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import torch
from torch import Tensor

from ptnet.metrics.trajectory import rank_modes
from ptnet.models.layers import masked_log_softmax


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

    shared_fields: ClassVar[tuple[str, ...]] = ()
    """Fields of a subclass that are not per actor (e.g. MultiPath's anchors ``[M, T, 2]``)."""

    @classmethod
    def from_goal_modes(
        cls,
        trajectories: Tensor,
        logits: Tensor,
        goal_mask: Tensor,
        headings: Tensor,
        speeds: Tensor | None = None,
        accelerations: Tensor | None = None,
    ) -> Prediction:
        """The prediction of a goal net: N modes per goal, flattened goal-major (mode
        ``g * N + n``).

        Args:
            trajectories: ``[B, G, N, T, 2]`` metres.
            logits: ``[B, G, N]``; normalised over the modes of real goals.
            goal_mask: ``[B, G]`` real (unpadded) goals.
            headings: ``[B, G, N, T]`` radians; speeds / accelerations ``[B, G, N, T]`` or None.
        """
        b, g, n, t = trajectories.shape[:4]
        mode_mask = goal_mask[:, :, None].expand(b, g, n).reshape(b, g * n)
        goal_index = torch.arange(g, device=logits.device).repeat_interleave(n).expand(b, -1)
        per_step = [None if v is None else v.reshape(b, g * n, t) for v in (speeds, accelerations)]
        return cls(
            trajectories=trajectories.reshape(b, g * n, t, 2),
            log_probs=masked_log_softmax(logits.reshape(b, g * n), mode_mask),
            mode_mask=mode_mask,
            headings=headings.reshape(b, g * n, t),
            speeds=per_step[0],
            accelerations=per_step[1],
            goal_index=goal_index,
        )

    def select(self, rows: Tensor) -> Prediction:
        """The actors at ``rows`` (``[B]`` bool or ``[K]`` indices), as the same class."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return type(self)(
            **{
                name: value if value is None or name in self.shared_fields else value[rows]
                for name, value in values.items()
            }
        )

    def with_modes(self, modes: int) -> Prediction:
        """The prediction with invalid modes appended up to ``modes`` modes (as itself where it
        has as many): zero trajectories and per-step values, ``-inf`` log-probabilities, goal
        index -1; :attr:`shared_fields` stay as they are."""
        missing = modes - self.mode_mask.shape[1]
        if missing <= 0:
            return self
        fill = {"log_probs": -torch.inf, "mode_mask": False, "goal_index": -1}
        values = {}
        for field in fields(self):
            value = getattr(self, field.name)
            if value is not None and field.name not in self.shared_fields:
                shape = (value.shape[0], missing, *value.shape[2:])
                value = torch.cat([value, value.new_full(shape, fill.get(field.name, 0))], 1)
            values[field.name] = value
        return type(self)(**values)

    def merge_near_duplicates(self, separation: float, candidates: int = 64) -> Prediction:
        """The prediction without near-duplicate modes: in rank order
        (:func:`~ptnet.metrics.trajectory.rank_modes`), a valid mode whose final position lies
        within ``separation`` metres of a more probable kept mode's is masked out, and the kept
        modes' probabilities are divided by their sum. Only the first ``candidates`` ranked
        modes take part (a set of 1,000 modes keeps its tail as it is): among them the kept
        modes' final positions are pairwise at least ``separation`` apart. The ranking of the
        kept modes, and so the most probable mode, is unchanged (folding a duplicate's
        probability into its keeper instead would reorder them); ``separation <= 0`` merges
        nothing."""
        if separation <= 0 or self.trajectories.shape[1] < 2:
            return self
        b, m = self.mode_mask.shape
        c = min(m, candidates)
        order = rank_modes(self.log_probs, self.mode_mask)
        final = self.trajectories[:, :, -1].detach().double()
        final = final.gather(1, order[:, :c, None].expand(b, c, 2))
        valid = self.mode_mask.gather(1, order)
        close = torch.cdist(final, final) < separation  # [B, C, C], by rank
        kept = valid.clone()
        for rank in range(c - 1):
            if not bool(kept[:, rank].any()):
                continue
            duplicate = kept[:, rank, None] & close[:, rank, rank + 1 :]
            kept[:, rank + 1 : c] &= ~duplicate
        kept = kept.gather(1, order.argsort(-1))
        log_probs = torch.where(kept, self.log_probs, -torch.inf)
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values["mode_mask"] = kept
        values["log_probs"] = log_probs - log_probs.logsumexp(-1, keepdim=True)
        return type(self)(**values)

    def probabilities(self) -> Tensor:
        """``[B, M]`` mode probabilities (0 for masked modes)."""
        return torch.where(self.mode_mask, self.log_probs.exp(), torch.zeros_like(self.log_probs))
