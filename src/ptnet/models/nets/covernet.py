"""CoverNet, static set (Phan-Minh et al. 2020): classification over a fixed epsilon-coverage
set of the training futures, on the pooled, goal-free context."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.data.batch import Batch
from ptnet.models.encoders.pooled_context import PooledContext
from ptnet.models.layers import MLP, masked_log_softmax
from ptnet.models.prediction import Prediction
from ptnet.models.trajectory_sets import TrainingData, epsilon_coverage_set


class CoverNet(nn.Module):
    """A logit per member of a fixed trajectory set; the modes are the set's trajectories.

    The set is the greedy epsilon-coverage of the training futures
    (:func:`epsilon_coverage_set`), found once by :meth:`fit_to_data` and held in a persistent
    buffer, so checkpoints carry it. Its size K is data-dependent: the buffer starts empty
    (``[0, T, 2]``) and loading a state dict resizes it to the saved set. The logits layer
    always has ``max_set_size`` outputs, so the parameter shapes do not depend on the data;
    modes beyond K have an all-zero trajectory, ``mode_mask`` False and log-probability
    ``-inf``.

    Args:
        context: the scene encoder, ``Batch -> [B, context.out_dim]``.
        hidden_dim: hidden size of the head.
        future_steps: T, steps per trajectory.
        epsilon: coverage radius of the set, metres.
        max_set_size: M, the largest set size and the number of modes.
        max_candidates: candidates the coverage considers at a time (see
            :func:`epsilon_coverage_set`).
        set_seed: seed of the candidate draws.
    """

    def __init__(
        self,
        context: PooledContext,
        hidden_dim: int,
        future_steps: int,
        epsilon: float = 2.0,
        max_set_size: int = 1024,
        max_candidates: int = 4096,
        set_seed: int = 0,
    ):
        super().__init__()
        if not epsilon > 0:
            raise ValueError(f"epsilon must be > 0 metres, got {epsilon}")
        require_at_least("max_set_size", max_set_size, 1)
        require_at_least("max_candidates", max_candidates, 1)
        require_at_least("future_steps", future_steps, 1)
        require_at_least("hidden_dim", hidden_dim, 1)
        self.context = context
        self.future_steps = future_steps
        self.epsilon = epsilon
        self.max_set_size = max_set_size
        self.max_candidates = max_candidates
        self.set_seed = set_seed
        self.register_buffer("trajectory_set", torch.zeros(0, future_steps, 2))
        self.head = MLP(context.out_dim, hidden_dim, max_set_size)

    def _check_set(self, trajectory_set: Tensor) -> None:
        size, steps = len(trajectory_set), self.future_steps
        if trajectory_set.shape[1:] != (steps, 2) or not 1 <= size <= self.max_set_size:
            raise ValueError(
                f"a trajectory set of shape {tuple(trajectory_set.shape)} does not fit a CoverNet "
                f"with max_set_size={self.max_set_size} and future_steps={steps}"
            )

    def fit_to_data(self, datamodule: TrainingData) -> None:
        """Set the trajectory set to the epsilon-coverage of the training futures (cached next
        to the data); a no-op once it is set."""
        if len(self.trajectory_set) > 0:
            return
        name = (
            f"covernet-set-eps{self.epsilon}-max{self.max_set_size}"
            f"-cand{self.max_candidates}-seed{self.set_seed}"
        )
        trajectory_set = datamodule.cached(
            name,
            lambda: epsilon_coverage_set(
                datamodule.train_futures(),
                self.epsilon,
                self.max_set_size,
                self.max_candidates,
                self.set_seed,
            ),
        )
        self._check_set(trajectory_set)
        self.trajectory_set = trajectory_set.to(self.trajectory_set)

    def _load_from_state_dict(
        self, state_dict: Mapping[str, Tensor], prefix: str, *args: Any, **kwargs: Any
    ) -> None:
        """Resize the set buffer to the saved set before the base class copies it in."""
        saved = state_dict.get(f"{prefix}trajectory_set")
        if saved is not None:
            self._check_set(saved)
            self.trajectory_set = self.trajectory_set.new_empty(saved.shape)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, batch: Batch) -> Prediction:
        """``batch`` -> trajectories ``[B, M, T, 2]`` (m; the set, zero-padded to M), masked
        log-probabilities ``[B, M]`` and ``mode_mask [B, M]`` (True for the K set members); no
        headings (metrics use the motion heading)."""
        size = len(self.trajectory_set)
        if size == 0:
            raise RuntimeError(
                "CoverNet has no trajectory set: call fit_to_data(datamodule) or load a "
                "checkpoint first"
            )
        logits = self.head(self.context(batch))
        padded = F.pad(self.trajectory_set, (0, 0, 0, 0, 0, self.max_set_size - size))
        valid = torch.arange(self.max_set_size, device=logits.device) < size
        mode_mask = valid.expand_as(logits)
        return Prediction(
            trajectories=padded.expand(len(logits), -1, -1, -1),
            log_probs=masked_log_softmax(logits, mode_mask),
            mode_mask=mode_mask,
        )
