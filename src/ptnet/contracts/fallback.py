"""Why a fallback predictor serves an evaluated actor instead of the model: the reasons the
sample builder gives each sample (``fallback``, decided in :mod:`ptnet.data.samples.population`)
and the predictors a policy maps them to (``model.module.fallback``, read by
:mod:`ptnet.models.fallback`)."""

from __future__ import annotations

FALLBACK_REASONS = ("", "other_type", "short_history", "teleport", "stationary", "no_lane")
"""Why the model may not serve an evaluated actor (index 0: it does), checked in this order:
a type outside ``actor_types``; a history not observed at every step (the missing steps hold
the first observed state); a jump faster than ``max_step_speed`` in the history; then, decided
with the goal paths (:func:`~ptnet.data.samples.population.lane_fallback`), no lane path (only
the map-free path): ``stationary`` for an actor standing there
(:func:`~ptnet.data.samples.population.standing`: no lane and no direction of travel),
``no_lane`` for a moving one. A standing actor with a lane path is the model's: its goal paths and
profiles predict whether it starts from rest or stays."""

PREDICTORS = ("model", "constant_velocity", "stationary")
"""What a fallback reason can be mapped to (``model.module.fallback``)."""


def check_fallback_policy(policy: dict[str, str]) -> dict[str, str]:
    """``policy`` (fallback reason -> predictor) as a plain dict, every reason mapped.

    Raises:
        ValueError: a reason or a predictor is unknown, or a reason is missing.
    """
    checked = {str(k): str(v) for k, v in dict(policy).items()}
    reasons = set(FALLBACK_REASONS[1:])
    unknown = sorted(set(checked) - reasons)
    missing = sorted(reasons - set(checked))
    if unknown or missing:
        raise ValueError(
            f"model.module.fallback must map each of {sorted(reasons)} to a predictor; "
            f"unknown: {unknown}, missing: {missing}"
        )
    bad = {k: v for k, v in checked.items() if v not in PREDICTORS}
    if bad:
        raise ValueError(
            f"model.module.fallback: predictors must be one of {list(PREDICTORS)}, got {bad}"
        )
    return checked
