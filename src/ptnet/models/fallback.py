"""Fallback predictions for evaluated actors the model cannot serve.

A benchmark scores every actor of its population (:mod:`ptnet.data.samples.population`): a
pedestrian, a standing car, a track with a short history or one far from any lane still needs
a prediction. Each sample carries a fallback reason; a policy maps every reason to a predictor:
``model`` (the net serves it anyway), ``constant_velocity`` (the current speed held along the
current heading) or ``stationary`` (standing where it is). A benchmark scores K modes
(``metrics.modes``), so each predictor gives K: its own motion first, then a ladder of constant
accelerations along the heading (:func:`kinematic_modes`), whose final positions lie metres
apart, each less probable than the one before.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ptnet.contracts.fallback import FALLBACK_REASONS, check_fallback_policy
from ptnet.data.batch import Batch
from ptnet.models.prediction import Prediction

DEFAULT_POLICY = {
    "other_type": "constant_velocity",
    "short_history": "constant_velocity",
    "teleport": "constant_velocity",
    "stationary": "stationary",
    "no_lane": "model",
}
"""The policy of ``conf/model/module/default.yaml`` (and of checkpoints written before it)."""


ACCEL_STEP = 0.5
"""m/s^2 between the rungs of :func:`kinematic_modes`' acceleration ladder: 9 m apart after
6 s, far beyond any mode separation."""


def acceleration_ladder(predictor: str, modes: int) -> list[float]:
    """The constant accelerations (m/s^2) of :func:`kinematic_modes`, the predictor's own (0)
    first: ``+a, -a, +2a, -2a, ...`` for ``constant_velocity``; ``a, 2a, ...`` for
    ``stationary`` (a standing actor can only start), with ``a`` = :data:`ACCEL_STEP`."""
    if predictor == "stationary":
        return [ACCEL_STEP * rung for rung in range(modes)]
    return [ACCEL_STEP * ((rung + 1) // 2) * (1 if rung % 2 else -1) for rung in range(modes)]


def kinematic_modes(
    predictor: str, speed: Tensor, dt: float, future_steps: int, modes: int = 1
) -> Prediction:
    """``modes`` modes per actor by ``predictor`` (``constant_velocity`` or ``stationary``)
    along the current heading (+x of the actor frames), over ``future_steps`` steps of ``dt``
    seconds: constant accelerations from :func:`acceleration_ladder`, a braking mode standing
    once it stops. Mode r has log-probability ``-r`` before normalisation: the predictor's own
    motion is the most probable, e.g. 0.63 of 6 modes.

    Args:
        speed: ``[B]`` m/s, the actors' current speeds (ignored by ``stationary``).
    """
    if predictor == "stationary":
        speed = torch.zeros_like(speed)
    times = dt * torch.arange(1, future_steps + 1, device=speed.device, dtype=speed.dtype)
    accel = torch.tensor(acceleration_ladder(predictor, modes), dtype=speed.dtype)
    accel = accel.to(speed.device)[None, :, None]  # [1, K, 1]
    initial = speed[:, None, None]
    moving = (initial + accel * times).clamp_min(0.0)  # [B, K, T] m/s
    stop_time = torch.where(accel < 0, initial / -accel.clamp_max(-1e-9), torch.inf)
    elapsed = torch.minimum(times.expand_as(moving), stop_time)
    distance = initial * elapsed + 0.5 * accel * elapsed.square()
    zeros = torch.zeros_like(distance)
    log_probs = torch.log_softmax(-torch.arange(modes, dtype=speed.dtype), 0).to(speed.device)
    return Prediction(
        trajectories=torch.stack([distance, zeros], -1),
        log_probs=log_probs.expand(len(speed), modes),
        mode_mask=torch.ones_like(distance[..., 0], dtype=torch.bool),
        headings=zeros,
        speeds=moving,
        accelerations=torch.where(moving > 0, accel, 0.0).expand_as(moving),
    )


def _with_reason(batch: Batch, codes: list[int]) -> Tensor:
    """``[B]`` bool: the actor's fallback reason is one of ``codes``."""
    return torch.isin(batch.fallback.long(), torch.tensor(codes, device=batch.fallback.device))


def _replace_rows(values: Tensor | None, rows: Tensor, modes: Tensor, fill) -> Tensor | None:
    """``values [B, M, ...]`` with the ``rows`` set to ``fill`` and their first K modes to
    ``modes [B, K, ...]``'s (M >= K)."""
    if values is None:
        return None
    replaced = values.clone()
    replaced[rows] = fill
    replaced[rows, : modes.shape[1]] = modes[rows].to(values.dtype)
    return replaced


def fill_to_k(
    prediction: Prediction,
    speed: Tensor,
    modes: int,
    separation: float,
    dt: float,
    future_steps: int,
) -> tuple[Prediction, Tensor]:
    """The last resort of the K modes a benchmark scores: every actor with fewer than
    ``modes`` valid modes (after :meth:`Prediction.merge_near_duplicates`) gets modes of the
    constant-velocity acceleration ladder (:func:`kinematic_modes`, feasible by construction)
    whose final positions lie at least ``separation`` metres from its modes and each other,
    in ladder order, each less probable than its least probable mode; the probabilities are
    then divided by their sum. Their goal index is -1.

    Args:
        prediction: after merging, in the actor frames.
        speed: ``[B]`` m/s, the actors' current speeds.

    Returns:
        The filled prediction (at least ``modes`` mode slots) and ``[B]`` bool: the actors
        that got filler modes.
    """
    prediction = prediction.with_modes(modes)
    short = prediction.mode_mask.sum(-1) < modes
    if not bool(short.any()):
        return prediction, short
    rows = short.nonzero().flatten()
    ladder = kinematic_modes("constant_velocity", speed[rows], dt, future_steps, 4 * modes)
    values = {
        name: None if value is None else value.clone() for name, value in vars(prediction).items()
    }
    for short_row, row in enumerate(rows.tolist()):
        valid = values["mode_mask"][row]
        finals = values["trajectories"][row, valid, -1].detach()
        lowest = values["log_probs"][row, valid].min() if bool(valid.any()) else 0.0
        free = (~valid).nonzero().flatten().tolist()
        for rung in range(ladder.trajectories.shape[1]):
            if len(finals) >= modes:
                break
            final = ladder.trajectories[short_row, rung, -1].to(finals.dtype)
            if len(finals) and bool(((finals - final).norm(dim=-1) < separation).any()):
                continue
            slot = free.pop(0)
            for name in ("trajectories", "headings", "speeds", "accelerations"):
                if values[name] is not None:
                    values[name][row, slot] = getattr(ladder, name)[short_row, rung]
            if values["goal_index"] is not None:
                values["goal_index"][row, slot] = -1
            values["mode_mask"][row, slot] = True
            values["log_probs"][row, slot] = lowest - 1.0 - len(finals)
            finals = torch.cat([finals, final[None]])
    log_probs = torch.where(values["mode_mask"], values["log_probs"], -torch.inf)
    values["log_probs"] = log_probs - log_probs.logsumexp(-1, keepdim=True)
    return type(prediction)(**values), short


class Fallbacks:
    """Applies a fallback policy (reason -> predictor) to a net's predictions.

    Args:
        policy: every reason of :data:`FALLBACK_REASONS` (except the empty one) -> a predictor;
            None is :data:`DEFAULT_POLICY`.
        dt: seconds between future steps.
        future_steps: T.
        modes: K, the modes each fallback predictor gives (:func:`kinematic_modes`).
    """

    def __init__(self, policy: dict[str, str] | None, dt: float, future_steps: int, modes: int = 1):
        self.policy = check_fallback_policy(DEFAULT_POLICY if policy is None else policy)
        self.dt = dt
        self.future_steps = future_steps
        self.modes = modes
        self.codes = {
            predictor: [FALLBACK_REASONS.index(r) for r, p in self.policy.items() if p == predictor]
            for predictor in ("constant_velocity", "stationary")
        }

    def used(self, batch: Batch) -> Tensor:
        """``[B]`` bool: a fallback predictor, not the model, predicts the actor."""
        return _with_reason(batch, [code for codes in self.codes.values() for code in codes])

    def __call__(self, prediction: Prediction, batch: Batch) -> Prediction:
        """``prediction`` with the rows of actors whose reason maps to a fallback predictor
        replaced by that predictor's K modes (the other modes masked; goal index -1)."""
        for predictor, codes in self.codes.items():
            rows = _with_reason(batch, codes)
            if not bool(rows.any()):
                continue
            mode = kinematic_modes(
                predictor, batch.current_speed, self.dt, self.future_steps, self.modes
            )
            prediction = prediction.with_modes(self.modes)
            prediction = Prediction(
                trajectories=_replace_rows(prediction.trajectories, rows, mode.trajectories, 0.0),
                log_probs=_replace_rows(prediction.log_probs, rows, mode.log_probs, -torch.inf),
                mode_mask=_replace_rows(prediction.mode_mask, rows, mode.mode_mask, False),
                headings=_replace_rows(prediction.headings, rows, mode.headings, 0.0),
                speeds=_replace_rows(prediction.speeds, rows, mode.speeds, 0.0),
                accelerations=_replace_rows(
                    prediction.accelerations, rows, mode.accelerations, 0.0
                ),
                goal_index=_replace_rows(
                    prediction.goal_index, rows, torch.full_like(mode.log_probs, -1), -1
                ),
            )
        return prediction
