"""Top-k metrics by the rules of each benchmark (a *suite*), checked against the official code.

Every suite ranks the modes with :func:`~ptnet.metrics.trajectory.rank_modes` (descending
probability, the lower mode index first among equal probabilities, invalid modes never) and
takes an actor's top k as its first ``min(k, valid modes)`` ranked modes. The suites differ in
what they compute over those modes:

* :class:`Av2Suite`, the Argoverse 2 motion-forecasting leaderboard: ``min_fde_k{k}`` is the
  lowest final displacement error of the top k; the *min-FDE mode* is the first top-k mode in
  rank order with that error; ``min_ade_k{k}`` is the ADE of the min-FDE mode (not the lowest
  ADE); ``miss_rate_k{k}`` counts ``min_fde_k{k} > miss_threshold``; ``brier_min_fde_k{k}`` is
  ``min_fde_k{k} + (1 - p)^2`` with ``p`` the min-FDE mode's probability normalised over the top
  k (the leaderboard's submissions hold k probabilities that sum to 1, so at k = 1 ``p`` is 1).
  The ``av2`` package has the per-mode functions (``compute_ade``, ``compute_fde``,
  ``compute_brier_fde(normalize=True)``), not the leaderboard's selection; the selection above
  is the leaderboard's published definition.
* :class:`NuScenesSuite`, the nuScenes prediction challenge (``nuscenes-devkit``'s
  ``MinADEK``, ``MinFDEK``, ``MissRateTopK`` and ``OffRoadRate``): ``min_ade_k{k}`` and
  ``min_fde_k{k}`` are minimised each on its own over the top k; ``miss_rate_k{k}`` counts
  actors whose every top-k mode has a *maximum pointwise* error ``>= miss_threshold``;
  ``off_road_rate`` (:class:`~ptnet.metrics.accumulators.OffRoadRate`) is the fraction of an
  actor's submitted modes not entirely inside the map's drivable area, averaged over actors.
  The devkit's ``OffRoadRate`` (nuscenes-devkit 1.2, ``eval/prediction/metrics.py``) loops over
  every mode of the submitted ``Prediction``, not over a top k; the nuScenes submission holds
  each actor's :attr:`~BenchmarkSuite.modes` most probable modes, so the rate is over those.

Every suite has one mode count K, :attr:`BenchmarkSuite.modes` (``metrics.modes``, at least its
largest k): the ranked modes every model gives every actor, whose final positions lie at least
``mode_separation`` metres apart (:meth:`ptnet.lit_module.TrajectoryModule.evaluated`), the
modes a submission holds per actor (:mod:`ptnet.tasks.submission`) and the worlds of the AV2
multi-agent metrics (:mod:`ptnet.metrics.multi_agent`).

All keys are means over actors, in metres except the rates. Numbers from different suites are
not comparable, even where their keys are equal.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import torch
from torch import Tensor

from ptnet.config_checks import require_count


def _top_k(order: Tensor, mode_mask: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The first ``min(k, M)`` ranked mode indices ``[B, k']`` and whether each is valid."""
    ranked = order[:, : min(k, order.shape[1])]
    return ranked, mode_mask.gather(1, ranked)


class BenchmarkSuite(ABC):
    """The top-k keys of one benchmark (the ``metrics=`` config group).

    Args:
        top_k: mode counts k, each >= 1.
        miss_threshold: metres.
        monitor: the key (without ``val/``) that checkpoints are selected on, lower is better.
        modes: K, the ranked modes every actor is given (the goal nets' reserve profiles and the
            fallbacks fill it); None is the largest k.
        mode_separation: metres; modes whose final positions are closer count as one.
    """

    name: str = ""
    off_road: bool = False
    """Whether the suite also scores ``off_road_rate`` on the data's drivable-area map, over
    each actor's :attr:`modes` most probable modes, those a submission holds (test only)."""

    def __init__(
        self,
        top_k: Sequence[int],
        miss_threshold: float,
        monitor: str,
        modes: int | None = None,
        mode_separation: float = 1.0,
    ):
        if not top_k:
            raise ValueError("top_k must list mode counts >= 1, got none")
        self.top_k = tuple(
            require_count(f"top_k[{i}]", k, 1, noun="mode count") for i, k in enumerate(top_k)
        )
        if not miss_threshold > 0:
            raise ValueError(f"miss_threshold must be > 0 metres, got {miss_threshold}")
        self.miss_threshold = float(miss_threshold)
        if monitor not in self.keys:
            raise ValueError(
                f"monitor={monitor!r} is not a key of the {self.name} suite; "
                f"choose one of {list(self.keys)}"
            )
        self.monitor = monitor
        self.modes = max(self.top_k)
        if modes is not None:
            self.modes = require_count("modes", modes, 1, noun="mode count")
        if self.modes < max(self.top_k):
            raise ValueError(
                f"modes (the ranked modes every actor is given) must be a count >= the largest "
                f"top_k {max(self.top_k)}, got {modes}"
            )
        if not mode_separation >= 0:
            raise ValueError(f"mode_separation must be >= 0 metres, got {mode_separation}")
        self.mode_separation = float(mode_separation)

    @property
    @abstractmethod
    def keys(self) -> tuple[str, ...]:
        """The keys :meth:`values` returns."""

    @abstractmethod
    def values(self, de: Tensor, log_probs: Tensor, mode_mask: Tensor, order: Tensor) -> dict:
        """Per-actor values ``[B]`` of every key.

        Args:
            de: ``[B, M, T]`` metres, displacement errors of every mode at every step.
            log_probs: ``[B, M]`` mode log-probabilities.
            mode_mask: ``[B, M]`` bool, the valid modes (every actor has one).
            order: ``[B, M]`` :func:`~ptnet.metrics.trajectory.rank_modes` of the two above.
        """

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(top_k={self.top_k}, miss_threshold={self.miss_threshold}, "
            f"modes={self.modes}, mode_separation={self.mode_separation})"
        )


class Av2Suite(BenchmarkSuite):
    """The Argoverse 2 motion-forecasting leaderboard's metrics (see the module docstring)."""

    name = "av2"

    def __init__(
        self,
        top_k: Sequence[int] = (1, 6),
        miss_threshold: float = 2.0,
        monitor: str = "brier_min_fde_k6",
        modes: int | None = None,
        mode_separation: float = 1.0,
    ):
        super().__init__(top_k, miss_threshold, monitor, modes, mode_separation)

    @property
    def keys(self) -> tuple[str, ...]:
        names = ("min_ade", "min_fde", "miss_rate", "brier_min_fde")
        return tuple(f"{name}_k{k}" for k in self.top_k for name in names)

    def values(self, de: Tensor, log_probs: Tensor, mode_mask: Tensor, order: Tensor) -> dict:
        ade, fde = de.mean(-1), de[..., -1]
        values = {}
        for k in self.top_k:
            ranked, valid = _top_k(order, mode_mask, k)
            ranked_fde = torch.where(valid, fde.gather(1, ranked), torch.inf)
            best = ranked_fde.argmin(-1, keepdim=True)  # the first of equal errors
            ranked_log_probs = torch.where(valid, log_probs.gather(1, ranked), -torch.inf)
            normaliser = ranked_log_probs.logsumexp(-1, keepdim=True)
            probability = (ranked_log_probs.gather(1, best) - normaliser).exp().squeeze(1)
            min_fde = ranked_fde.gather(1, best).squeeze(1)
            values[f"min_ade_k{k}"] = ade.gather(1, ranked.gather(1, best)).squeeze(1)
            values[f"min_fde_k{k}"] = min_fde
            values[f"miss_rate_k{k}"] = (min_fde > self.miss_threshold).to(de.dtype)
            values[f"brier_min_fde_k{k}"] = min_fde + (1.0 - probability).square()
        return values


class NuScenesSuite(BenchmarkSuite):
    """The nuScenes prediction challenge's metrics (see the module docstring).

    Args:
        off_road: also score ``off_road_rate`` at test time, over the :attr:`modes` most
            probable modes of each actor (every mode the submission holds, as the devkit
            scores them); needs a data source with a drivable-area map (``data=nuscenes``).
    """

    name = "nuscenes"

    def __init__(
        self,
        top_k: Sequence[int] = (1, 5, 10),
        miss_threshold: float = 2.0,
        monitor: str = "min_ade_k1",
        off_road: bool = True,
        modes: int | None = None,
        mode_separation: float = 1.0,
    ):
        super().__init__(top_k, miss_threshold, monitor, modes, mode_separation)
        self.off_road = bool(off_road)

    @property
    def keys(self) -> tuple[str, ...]:
        names = ("min_ade", "min_fde", "miss_rate")
        return tuple(f"{name}_k{k}" for k in self.top_k for name in names)

    def values(self, de: Tensor, log_probs: Tensor, mode_mask: Tensor, order: Tensor) -> dict:
        per_mode = {"min_ade": de.mean(-1), "min_fde": de[..., -1], "miss_rate": de.amax(-1)}
        values = {}
        for k in self.top_k:
            ranked, valid = _top_k(order, mode_mask, k)
            for name, value in per_mode.items():
                values[f"{name}_k{k}"] = torch.where(
                    valid, value.gather(1, ranked), torch.inf
                ).amin(-1)
            values[f"miss_rate_k{k}"] = (values[f"miss_rate_k{k}"] >= self.miss_threshold).to(
                de.dtype
            )
        return values
