"""Test errors by the actor's current speed: ``test/by_speed/<band>/<key>``.

A test set mixes standing, slow and fast actors in shares that differ from one recording to the
next, and one net can trail another at one speed and lead it at another: the issue-36 analysis
of held-out intersections found PTNet level with GoalNet's ADE below 3 m/s and at 1.25-1.67x
it above (1.25x over all actors with the goal given). :class:`SpeedBandMetrics` keeps that
breakdown with every test run: the evaluated actors split by their speed at the current step
(``batch.current_speed``, m/s) into bands between ``edges``, and per band the actor count, the
most probable mode's ``ade``, ``fde`` and its along- and cross-track errors ``ate`` and ``cte``
(how much of its error is the speed profile, how much the place in the lane), the suite's keys
at its largest k (e.g. ``min_fde_k6``, ``brier_min_fde_k6``, ``miss_rate_k6``) and the goal
metrics (``goal_accuracy``, ``oracle_goal_ade``, ``oracle_goal_fde``,
:class:`~ptnet.metrics.accumulators.GoalMetrics`) of the actors a net served (not a
fallback's). A band's keys are means over its own actors, by the same code as the ``test/``
keys; a band without actors reports its count, 0, and no means.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from ptnet.metrics.accumulators import GoalMetrics, TrajectoryErrorMetrics
from ptnet.metrics.leaderboards import BenchmarkSuite

DEFAULT_EDGES = (0.5, 3.0, 6.0, 20.0)
"""m/s: standing (below 0.5), slow (to 3), urban (3-6), fast (6-20) and highway (above 20)."""


def check_edges(edges: Sequence[float]) -> tuple[float, ...]:
    """``edges`` as floats; raises naming ``model.module.speed_bands`` unless they are finite,
    positive and increasing (m/s; an empty list keeps one band of every speed)."""
    try:
        values = tuple(float(edge) for edge in edges)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"model.module.speed_bands must be a list of speeds in m/s, got {edges!r}"
        ) from error
    if not all(math.isfinite(v) and v > 0 for v in values) or any(
        high <= low for low, high in zip(values, values[1:], strict=False)
    ):
        raise ValueError(
            "model.module.speed_bands must be finite speeds > 0 m/s in increasing order, got "
            f"{edges!r}"
        )
    return values


def band_names(edges: tuple[float, ...]) -> list[str]:
    """``["0-0.5", "0.5-3", ..., "20-inf"]``: each band's lower and upper edge in m/s (the
    lower one included)."""
    bounds = (0.0, *edges, math.inf)
    return [f"{low:g}-{high:g}" for low, high in zip(bounds, bounds[1:], strict=False)]


def band_index(speed: Tensor, edges: tuple[float, ...]) -> Tensor:
    """``[B]`` long: the band (0 .. len(edges)) of each speed of ``speed [B]`` (m/s), the lower
    edge in the band."""
    return torch.bucketize(speed, torch.tensor(edges, device=speed.device).to(speed), right=True)


class SpeedBandMetrics(nn.Module):
    """Error and goal metrics of the test actors by current speed (module docstring).

    Args:
        edges: band edges in m/s, increasing (:data:`DEFAULT_EDGES`).
        dt, future_steps, suite: as for :class:`~ptnet.metrics.accumulators.TrajectoryErrorMetrics`.
    """

    def __init__(
        self,
        edges: Sequence[float],
        dt: float,
        future_steps: int,
        suite: BenchmarkSuite,
    ) -> None:
        super().__init__()
        self.edges = check_edges(edges)
        self.names = band_names(self.edges)
        self.errors = nn.ModuleList(
            TrajectoryErrorMetrics(dt, future_steps, suite) for _ in self.names
        )
        self.goals = nn.ModuleList(GoalMetrics() for _ in self.names)
        top = max(suite.top_k)
        suite_keys = (key for key in suite.keys if key.endswith(f"_k{top}"))
        self.error_keys = ("ade", "fde", "ate", "cte", *suite_keys)

    def bands(self, speed: Tensor) -> list[tuple[int, Tensor]]:
        """``(band, rows [B] bool)`` of every band holding one of the actors of ``speed [B]``
        (m/s)."""
        index = band_index(speed, self.edges)
        return [(band, index == band) for band in index.unique().tolist()]

    def compute(self) -> dict[str, Tensor]:
        """``<band>/actors`` and, for the bands with actors, ``<band>/<key>`` (float64; the
        counts summed over processes, as the means are)."""
        values = {}
        for name, errors, goals in zip(self.names, self.errors, self.goals, strict=True):
            actors = _count(errors)
            values[f"{name}/actors"] = actors
            if actors > 0:
                means = errors.compute()
                values |= {f"{name}/{key}": means[key] for key in self.error_keys}
            if _count(goals) > 0:
                values |= {f"{name}/{key}": value for key, value in goals.compute().items()}
        return values

    def reset(self) -> None:
        for metric in (*self.errors, *self.goals):
            metric.reset()


def _count(metric: TrajectoryErrorMetrics | GoalMetrics) -> Tensor:
    """The actors ``metric`` has seen, over every process."""
    with metric.sync_context():
        return metric.actors.clone()
