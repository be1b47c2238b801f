"""Who is evaluated, and who a fallback predicts: the benchmark populations of the samples.

Training may filter (moving vehicles with a complete window: the goal-path models' domain);
evaluation follows the benchmark's rules, or where the dataset has none (the town, the sensor
logs) the history-only rule :func:`moving_exclusion`, and never looks at the future
(:attr:`~ptnet.data.samples.config.SampleConfig.population`). Every sample carries

* ``population``: :data:`PRIMARY` for the population the headline metrics score, :data:`SECONDARY`
  for the second one only (AV2's scored tracks: ``focal + scored`` is the multi-agent
  population), :data:`NOT_EVALUATED` for a training-only sample;
* ``category``: the track's role in its dataset, an index into :data:`CATEGORIES` (the
  submission files keep the focal track);
* ``fallback``: an index into :data:`~ptnet.contracts.fallback.FALLBACK_REASONS`, 0 where
  nothing stops the model from serving the actor (:func:`history_fallback`,
  :func:`lane_fallback`); the LightningModule maps each reason to a predictor
  (``model.module.fallback``);
* ``has_future``: whether its whole future is recorded (scored only then; the others are
  predicted, e.g. a test split whose futures are withheld).
"""

from __future__ import annotations

import numpy as np

from ptnet.contracts.fallback import FALLBACK_REASONS
from ptnet.data.samples.config import SampleConfig
from ptnet.data.scenario import Track

NOT_EVALUATED, PRIMARY, SECONDARY = 0, 1, 2
"""Values of a sample's ``population``."""

CATEGORIES = ("", "focal", "scored")
"""A sample's ``category``: a context track, the focal track, another track to predict."""


def primary_and_secondary(population: str) -> tuple[str, str]:
    """The names of a population's primary and secondary groups (in summaries and metric
    keys): ``("focal", "scored")`` for ``"focal"``, else the population's name and ``""``."""
    return ("focal", "scored") if population == "focal" else (population, "")


def category(track: Track) -> int:
    """The index of ``track``'s role in :data:`CATEGORIES`."""
    if track.focal:
        return CATEGORIES.index("focal")
    return CATEGORIES.index("scored") if track.predict else 0


def benchmark_group(track: Track, population: str) -> int:
    """:data:`PRIMARY`, :data:`SECONDARY` or :data:`NOT_EVALUATED` for ``track`` under a
    benchmark population (``"predict"`` or ``"focal"``; ``"moving"`` is decided by
    :func:`moving_exclusion`)."""
    if population == "focal":
        if track.focal:
            return PRIMARY
        return SECONDARY if track.predict else NOT_EVALUATED
    return PRIMARY if track.predict else NOT_EVALUATED


def standing(track: Track, current: int, history_steps: int, config: SampleConfig) -> bool:
    """Whether ``track`` (observed at step ``current``) stands there by its history alone:
    slower than ``stationary_speed`` (m/s) now, and its positions at the observed steps of the
    ``history_steps`` before all within ``min_motion`` (metres) of the current one."""
    window = slice(current - history_steps, current + 1)
    observed = track.position[window][track.valid[window]]
    slow = np.linalg.norm(track.velocity[current]) < config.stationary_speed
    return bool(
        slow
        and np.max(np.linalg.norm(observed - track.position[current], axis=1)) < config.min_motion
    )


MOVING_EXCLUSIONS = ("other_type", "not_to_predict", "not_observed_now", "standing")
"""Why population ``"moving"`` leaves a track out (:func:`moving_exclusion`)."""


def moving_exclusion(track: Track, current: int, history_steps: int, config: SampleConfig) -> str:
    """Population ``"moving"`` (the town, the sensor logs: datasets without a benchmark
    population), from the history alone: ``""`` where ``track`` is evaluated at step
    ``current``, else the first of :data:`MOVING_EXCLUSIONS` that applies: a type outside
    ``actor_types``, a context track (``predict`` False), not observed now, :func:`standing`.
    The history-only counterpart of the training filter, which drops parked actors with the
    whole window, future included; an evaluated actor the model cannot serve (a short or jumping
    history, no lane) gets its fallback reason instead of being dropped."""
    if track.type not in config.actor_types:
        return "other_type"
    if not track.predict:
        return "not_to_predict"
    if not track.valid[current]:
        return "not_observed_now"
    return "standing" if standing(track, current, history_steps, config) else ""


def history_fallback(
    track: Track, current: int, history_steps: int, dt: float, config: SampleConfig
) -> int:
    """The first of the history-only :data:`FALLBACK_REASONS` that applies to ``track`` at
    step ``current`` (0 for none; ``stationary`` and ``no_lane`` are decided with the goal
    paths, :func:`lane_fallback`)."""
    if track.type not in config.actor_types:
        return FALLBACK_REASONS.index("other_type")
    window = slice(current - history_steps, current + 1)
    valid = track.valid[window]
    if not np.all(valid):
        return FALLBACK_REASONS.index("short_history")
    past = track.position[window]
    if np.max(np.linalg.norm(np.diff(past, axis=0), axis=1)) > config.max_step_speed * dt:
        return FALLBACK_REASONS.index("teleport")
    return 0


def lane_fallback(fallback: np.ndarray, no_lane: np.ndarray, standing_now: np.ndarray) -> None:
    """Set, in place, the fallback reason of the actors without one (``fallback [A]``,
    :data:`FALLBACK_REASONS` indices from :func:`history_fallback`) that have no lane path
    (``no_lane [A]``): ``stationary`` where the actor stands (``standing_now [A]``,
    :func:`standing`), else ``no_lane``."""
    unset = (fallback == 0) & no_lane
    fallback[unset & standing_now] = FALLBACK_REASONS.index("stationary")
    fallback[unset & ~standing_now] = FALLBACK_REASONS.index("no_lane")
