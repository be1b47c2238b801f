"""torchmetrics wrappers of the trajectory-error and feasibility metrics.

Every state is a float64 sum with ``dist_reduce_fx="sum"``, so the metrics are exact under DDP
and when accumulated over many batches; ``compute()`` divides the sums by the counts.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ptnet.metrics.feasibility import (
    DEFAULT_LIMITS,
    VIOLATION_KEYS,
    FeasibilityLimits,
    feasibility_violations,
)
from ptnet.metrics.leaderboards import BenchmarkSuite
from ptnet.metrics.trajectory import (
    along_cross_track_errors,
    best_mode,
    check_start_pose,
    displacement_errors,
    longitudinal_jerk,
    rank_modes,
)


def _check_modes_and_start(
    trajectories: Tensor, mode_mask: Tensor, start_position: Tensor, start_heading: Tensor
) -> None:
    if trajectories.ndim != 4 or trajectories.shape[-1] != 2:
        raise ValueError(
            f"trajectories must have shape [B, M, T, 2], got {tuple(trajectories.shape)}"
        )
    batch, modes = trajectories.shape[:2]
    if tuple(mode_mask.shape) != (batch, modes) or mode_mask.dtype != torch.bool:
        raise ValueError(
            f"mode_mask must be a bool tensor of shape [B, M] = [{batch}, {modes}], got "
            f"{mode_mask.dtype} {tuple(mode_mask.shape)}"
        )
    check_start_pose(start_position, start_heading, batch)


def _add_sum_state(metric: Metric, name: str) -> None:
    metric.add_state(name, torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")


class TrajectoryErrorMetrics(Metric):
    """Displacement and along-/cross-track errors of multi-modal predictions, with the top-k
    keys of a benchmark suite.

    Every key is a mean over actors (of a mean over the T steps where the key is one):

    * most-probable mode (the first of :func:`~ptnet.metrics.trajectory.rank_modes`): ``ade``,
      ``fde``, ``ate``, ``cte``;
    * best-matching mode (lowest ADE among the valid modes): ``min_ade``, ``best_ate``,
      ``best_cte``; ``min_fde`` is the lowest FDE among the valid modes, minimised on its own;
    * at every whole second s of the horizon (step t with ``(t + 1) dt = s``): ``de_{s}s``,
      ``ate_{s}s``, ``cte_{s}s`` of the most-probable mode and ``best_de_{s}s``,
      ``best_ate_{s}s``, ``best_cte_{s}s`` of the best-matching mode;
    * the keys of ``suite`` (:mod:`ptnet.metrics.leaderboards`), e.g. ``min_ade_k6`` by the
      Argoverse 2 rules, and ``modes_below_k{K}``: the share of actors with fewer than the
      suite's ``modes`` K valid modes (K = 6 on AV2; the top-k keys are then over fewer
      guesses than the benchmark asks for).

    Errors are in metres; ``mode_mask`` False marks invalid modes, which are never chosen.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(
        self,
        dt: float,
        future_steps: int,
        suite: BenchmarkSuite | None = None,
        **kwargs: Any,
    ) -> None:
        """
        Args:
            dt: seconds between future steps.
            future_steps: T, the number of future steps of every update.
            suite: the benchmark whose top-k keys to add; None adds none.
            kwargs: passed to :class:`torchmetrics.Metric`.
        """
        super().__init__(**kwargs)
        if dt <= 0 or future_steps < 1:
            raise ValueError(
                f"need dt > 0 and future_steps >= 1, got dt={dt}, future_steps={future_steps}"
            )
        self.dt = dt
        self.future_steps = future_steps
        self.suite = suite
        self.horizons: dict[int, int] = {}  # whole second s -> step index t, (t + 1) dt = s
        for step in range(future_steps):
            seconds = (step + 1) * dt
            if abs(seconds - round(seconds)) < 1e-6:
                self.horizons[round(seconds)] = step
        keys = ["ade", "fde", "ate", "cte", "min_ade", "min_fde", "best_ate", "best_cte"]
        for prefix in ("", "best_"):
            for s in self.horizons:
                keys += [f"{prefix}{name}_{s}s" for name in ("ate", "cte", "de")]
        if suite is not None:
            keys += [*suite.keys, f"modes_below_k{suite.modes}"]
        self.result_keys: tuple[str, ...] = tuple(keys)
        _add_sum_state(self, "actors")
        for key in self.result_keys:
            _add_sum_state(self, f"sum_{key}")

    def update(
        self,
        trajectories: Tensor,
        log_probs: Tensor,
        mode_mask: Tensor,
        gt: Tensor,
        start_position: Tensor,
        start_heading: Tensor,
    ) -> None:
        """
        Args:
            trajectories: ``[B, M, T, 2]`` metres, predicted positions at ``t = dt .. T dt``.
            log_probs: ``[B, M]`` mode log-probabilities (invalid modes may hold ``-inf``).
            mode_mask: ``[B, M]`` bool, True for valid modes; every actor needs one.
            gt: ``[B, T, 2]`` metres, the ground-truth future.
            start_position: ``[B, 2]`` metres, current positions.
            start_heading: ``[B]`` radians, current headings.
        """
        _check_modes_and_start(trajectories, mode_mask, start_position, start_heading)
        if not bool(mode_mask.any(-1).all()):
            raise ValueError(
                "every actor needs at least one valid mode (a mode_mask row is all False)"
            )
        if trajectories.shape[2] != self.future_steps:
            raise ValueError(
                f"trajectories have {trajectories.shape[2]} steps, the metric was built for "
                f"future_steps={self.future_steps}"
            )
        if tuple(log_probs.shape) != tuple(mode_mask.shape):
            raise ValueError(
                f"log_probs must have shape [B, M] = {tuple(mode_mask.shape)}, got "
                f"{tuple(log_probs.shape)}"
            )
        de = displacement_errors(trajectories, gt)  # [B, M, T]
        ade, fde = de.mean(-1), de[..., -1]  # [B, M]
        values: dict[str, Tensor] = {}
        order = rank_modes(log_probs, mode_mask)
        selections = (
            ("", "ade", "fde", order[:, 0]),
            ("best_", "min_ade", "min_fde", best_mode(ade, mode_mask)),
        )
        for prefix, ade_key, fde_key, mode in selections:
            index = mode[:, None, None].expand(-1, 1, de.shape[-1])
            de_m = de.gather(1, index).squeeze(1)  # [B, T]
            # along/cross-track only for the chosen mode: projecting every mode onto the
            # ground-truth path costs [B, M, T, T] and sets of 1000+ modes exist (CoverNet)
            chosen = trajectories.gather(1, index[..., None].expand(-1, 1, -1, 2))
            ate_m, cte_m = (
                x.squeeze(1)
                for x in along_cross_track_errors(chosen, gt, start_position, start_heading)
            )
            values[ade_key] = de_m.mean(-1)
            values[fde_key] = de_m[:, -1]
            values[f"{prefix}ate"] = ate_m.mean(-1)
            values[f"{prefix}cte"] = cte_m.mean(-1)
            for s, step in self.horizons.items():
                values[f"{prefix}ate_{s}s"] = ate_m[:, step]
                values[f"{prefix}cte_{s}s"] = cte_m[:, step]
                values[f"{prefix}de_{s}s"] = de_m[:, step]
        values["min_fde"] = torch.where(mode_mask, fde, torch.inf).amin(-1)
        if self.suite is not None:
            values |= self.suite.values(de, log_probs, mode_mask, order)
            short = mode_mask.sum(-1) < self.suite.modes
            values[f"modes_below_k{self.suite.modes}"] = short.to(de.dtype)
        for key, value in values.items():
            name = f"sum_{key}"
            setattr(self, name, getattr(self, name) + value.to(torch.float64).sum())
        self.actors = self.actors + trajectories.shape[0]

    def compute(self) -> dict[str, Tensor]:
        """Mean of every key over all actors seen (float64 scalars; NaN before any update)."""
        return {key: getattr(self, f"sum_{key}") / self.actors for key in self.result_keys}


class FeasibilityMetrics(Metric):
    """Fractions of valid trajectories violating each feasibility limit.

    ``compute()`` returns ``viol_{key}`` for each key of
    :data:`~ptnet.metrics.feasibility.VIOLATION_KEYS`: violating valid trajectories (every valid
    mode of every actor counts once) over all valid trajectories. Score the ground truth with the
    same class by passing it as a single mode, ``positions [B, 1, T, 2]``.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(
        self, dt: float, limits: FeasibilityLimits = DEFAULT_LIMITS, **kwargs: Any
    ) -> None:
        """
        Args:
            dt: seconds between future steps.
            limits: the feasibility limits.
            kwargs: passed to :class:`torchmetrics.Metric`.
        """
        super().__init__(**kwargs)
        if dt <= 0:
            raise ValueError(f"dt must be positive (seconds), got {dt}")
        self.dt = dt
        self.limits = limits
        _add_sum_state(self, "trajectories")
        for key in VIOLATION_KEYS:
            _add_sum_state(self, f"viol_{key}")

    def update(
        self,
        positions: Tensor,
        headings: Tensor | None,
        mode_mask: Tensor,
        start_position: Tensor,
        start_heading: Tensor,
    ) -> None:
        """
        Args:
            positions: ``[B, M, T, 2]`` metres at ``t = dt .. T dt``.
            headings: ``[B, M, T]`` bounding-box headings (radians), or None for the motion
                heading.
            mode_mask: ``[B, M]`` bool, True for the trajectories to score.
            start_position: ``[B, 2]`` metres, current positions.
            start_heading: ``[B]`` radians, current headings.
        """
        _check_modes_and_start(positions, mode_mask, start_position, start_heading)
        batch, modes = mode_mask.shape
        violations = feasibility_violations(
            positions,
            headings,
            start_position.unsqueeze(1).expand(batch, modes, 2),
            start_heading.unsqueeze(1).expand(batch, modes),
            self.dt,
            self.limits,
        )
        for key in VIOLATION_KEYS:
            name = f"viol_{key}"
            count = (violations[key] & mode_mask).sum().to(torch.float64)
            setattr(self, name, getattr(self, name) + count)
        self.trajectories = self.trajectories + mode_mask.sum().to(torch.float64)

    def compute(self) -> dict[str, Tensor]:
        """``viol_{key}`` fractions (float64 scalars; NaN before any update)."""
        return {
            f"viol_{key}": getattr(self, f"viol_{key}") / self.trajectories
            for key in VIOLATION_KEYS
        }


class OffRoadRate(Metric):
    """nuScenes' ``OffRoadRate``: per actor, the fraction of its evaluated modes that leave the
    drivable area, averaged over actors (``compute()`` returns ``off_road_rate``).

    Which points are off road is the map's business
    (:meth:`ptnet.data.sources.nuscenes.drivable_area.NuScenesDrivableArea.off_road`); this
    class only averages.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _add_sum_state(self, "actors")
        _add_sum_state(self, "sum_off_road_rate")

    def update(self, off_road: Tensor, evaluated: Tensor) -> None:
        """
        Args:
            off_road: ``[B, M]`` bool, True for modes not entirely on the drivable area.
            evaluated: ``[B, M]`` bool, the modes each actor is scored on (at least one).
        """
        if off_road.shape != evaluated.shape or off_road.ndim != 2:
            raise ValueError(
                f"off_road and evaluated must both have shape [B, M], got "
                f"{tuple(off_road.shape)} and {tuple(evaluated.shape)}"
            )
        counts = evaluated.sum(-1)
        if bool((counts == 0).any()):
            raise ValueError("every actor needs at least one evaluated mode")
        rate = (off_road & evaluated).sum(-1).to(torch.float64) / counts.to(torch.float64)
        self.sum_off_road_rate = self.sum_off_road_rate + rate.sum()
        self.actors = self.actors + off_road.shape[0]

    def compute(self) -> dict[str, Tensor]:
        """``off_road_rate`` (float64 scalar; NaN before any update)."""
        return {"off_road_rate": self.sum_off_road_rate / self.actors}


class GoalMetrics(Metric):
    """How well a net picks the goal the future follows (every net, goals or not).

    ``compute()`` returns, as means over actors:

    * ``goal_accuracy``: share of actors whose most probable mode (first of
      :func:`~ptnet.metrics.trajectory.rank_modes`) belongs to a labelled goal;
    * ``oracle_goal_ade`` / ``oracle_goal_fde``: errors of the most probable mode among the
      modes of the labelled goals, what a perfect goal classifier would get from the net's
      trajectories and temporal-mode probabilities. An actor none of whose labelled goals owns a
      valid mode falls back to its most probable mode.

    Which goal a mode belongs to is the net's ``goal_index`` where it has one, else the goal
    path nearest the mode's final point (:func:`~ptnet.metrics.trajectory.nearest_goal`).
    """

    full_state_update = False
    is_differentiable = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        for name in ("actors", "sum_goal_accuracy", "sum_oracle_goal_ade", "sum_oracle_goal_fde"):
            _add_sum_state(self, name)

    def update(
        self,
        trajectories: Tensor,
        log_probs: Tensor,
        mode_mask: Tensor,
        mode_goal: Tensor,
        goal_match: Tensor,
        gt: Tensor,
    ) -> None:
        """
        Args:
            trajectories: ``[B, M, T, 2]`` metres.
            log_probs / mode_mask: ``[B, M]`` as in :class:`TrajectoryErrorMetrics`.
            mode_goal: ``[B, M]`` long, the goal index of every mode.
            goal_match: ``[B, G]`` bool, the labelled goals.
            gt: ``[B, T, 2]`` metres.
        """
        if tuple(mode_goal.shape) != tuple(mode_mask.shape):
            raise ValueError(
                f"mode_goal must have shape [B, M] = {tuple(mode_mask.shape)}, got "
                f"{tuple(mode_goal.shape)}"
            )
        labelled = goal_match.gather(1, mode_goal) & mode_mask  # [B, M]
        top = rank_modes(log_probs, mode_mask)[:, 0]
        accurate = labelled.gather(1, top[:, None])[:, 0]
        candidates = torch.where(labelled.any(-1, keepdim=True), labelled, mode_mask)
        oracle = rank_modes(log_probs, candidates)[:, 0]
        index = oracle[:, None, None, None].expand(-1, 1, *trajectories.shape[2:])
        de = displacement_errors(trajectories.gather(1, index), gt)[:, 0]  # [B, T]
        self.sum_goal_accuracy = self.sum_goal_accuracy + accurate.to(torch.float64).sum()
        self.sum_oracle_goal_ade = self.sum_oracle_goal_ade + de.mean(-1).to(torch.float64).sum()
        self.sum_oracle_goal_fde = self.sum_oracle_goal_fde + de[:, -1].to(torch.float64).sum()
        self.actors = self.actors + trajectories.shape[0]

    def compute(self) -> dict[str, Tensor]:
        """The three means (float64 scalars; NaN before any update)."""
        return {
            key: getattr(self, f"sum_{key}") / self.actors
            for key in ("goal_accuracy", "oracle_goal_ade", "oracle_goal_fde")
        }


JERK_COMFORT_LIMIT = 4.13
"""m/s^3: the largest comfortable absolute longitudinal jerk, nuPlan's comfort threshold."""


class JerkMetrics(Metric):
    """Longitudinal jerk of the most probable mode (:func:`longitudinal_jerk`).

    ``compute()`` returns ``jerk`` (mean over actors of the mean absolute jerk, m/s^3) and
    ``jerk_over_limit`` (share of actors whose largest absolute jerk exceeds ``limit``). Score
    the ground truth by passing it as a single mode.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(self, dt: float, limit: float = JERK_COMFORT_LIMIT, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if dt <= 0 or not limit > 0:
            raise ValueError(f"need dt > 0 and limit > 0, got dt={dt}, limit={limit}")
        self.dt = dt
        self.limit = limit
        for name in ("actors", "sum_jerk", "sum_jerk_over_limit"):
            _add_sum_state(self, name)

    def update(
        self, trajectories: Tensor, log_probs: Tensor, mode_mask: Tensor, start_position: Tensor
    ) -> None:
        """``trajectories [B, M, T, 2]`` metres, ``log_probs``/``mode_mask [B, M]``,
        ``start_position [B, 2]``."""
        top = rank_modes(log_probs, mode_mask)[:, 0]
        index = top[:, None, None, None].expand(-1, 1, *trajectories.shape[2:])
        jerk = longitudinal_jerk(trajectories.gather(1, index), start_position, self.dt)[:, 0]
        self.sum_jerk = self.sum_jerk + jerk.abs().mean(-1).to(torch.float64).sum()
        over = jerk.abs().amax(-1) > self.limit
        self.sum_jerk_over_limit = self.sum_jerk_over_limit + over.to(torch.float64).sum()
        self.actors = self.actors + trajectories.shape[0]

    def compute(self) -> dict[str, Tensor]:
        """``jerk`` and ``jerk_over_limit`` (float64 scalars; NaN before any update)."""
        return {
            "jerk": self.sum_jerk / self.actors,
            "jerk_over_limit": self.sum_jerk_over_limit / self.actors,
        }
