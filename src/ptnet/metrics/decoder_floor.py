"""The decoder floor: how closely the Pure Pursuit decoder reproduces the ground truth when it
executes the ground truth's own acceleration profile along the ground truth's labelled paths.

No predicted profile can do better along a labelled path than the best profile, and the ground
truth's own profile is the natural one to try: the floor is the error left by the tracker (the
lookahead cutting corners, the curvature limit, Euler integration) and by the labels (a path
that only roughly follows the future), not by the net.

Profile convention: ``a_t = (v_t - v_{t-1}) / dt`` for ``t = 1 .. T``, with ``v_0`` the current
speed and ``v_t`` the ground-truth speed at the t-th future step, so the profile moves the
decoder's speed through the ground truth's speeds. The decoder integrates positions with the
speed at the start of each sim step, so under a constant acceleration ``a`` its positions lag
those of the same speeds integrated exactly by ``a dt t / 2`` at time ``t`` (0.3 m after 6 s at
1 m/s^2 and dt = 0.1 s); that lag is part of the floor.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from ptnet.data.batch import Batch
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder


class DecoderFloor(NamedTuple):
    """Per-actor floor errors, metres; NaN for actors without a labelled path.

    Attributes:
        ade: ``[B]`` lowest ADE over the actor's labelled paths.
        fde: ``[B]`` lowest FDE over the actor's labelled paths, minimised on its own.
    """

    ade: Tensor
    fde: Tensor


def ground_truth_accelerations(future_speed: Tensor, current_speed: Tensor, dt: float) -> Tensor:
    """The ground truth's acceleration profile (see the module docstring for the convention).

    Args:
        future_speed: ``[B, T]`` m/s at ``t = dt .. T dt``.
        current_speed: ``[B]`` m/s.
        dt: seconds between future steps.

    Returns:
        ``[B, T]`` m/s^2.
    """
    if future_speed.ndim != 2 or current_speed.shape != future_speed.shape[:1]:
        raise ValueError(
            "expected future_speed [B, T] and current_speed [B], got "
            f"{tuple(future_speed.shape)} and {tuple(current_speed.shape)}"
        )
    speeds = torch.cat([current_speed[:, None], future_speed], dim=1)
    return torch.diff(speeds, dim=1) / dt


@torch.no_grad()
def decoder_floor(decoder: PurePursuitDecoder, batch: Batch) -> DecoderFloor:
    """Execute every actor's ground-truth profile along each of its labelled paths
    (``goal_match & goal_mask``) and keep the best errors per actor.

    Only the labelled (actor, path) pairs are rolled out, as one decoder call of
    ``[K, 1, P, 2]`` paths. The future's step must be ``decoder.output_dt``.

    Args:
        decoder: the Pure Pursuit decoder (its settings: lookahead, curvature limit, ...).
        batch: B actor samples; reads ``future``, ``future_speed``, ``current_speed``,
            ``goal_paths``, ``goal_match`` and ``goal_mask``.

    Returns:
        :class:`DecoderFloor`, NaN for actors without a label.
    """
    actor, goal = (batch.goal_match & batch.goal_mask).nonzero(as_tuple=True)
    size = len(batch)
    ade = torch.full((size,), torch.inf, dtype=batch.future.dtype)
    fde = ade.clone()
    if len(actor):
        profile = ground_truth_accelerations(
            batch.future_speed, batch.current_speed, decoder.output_dt
        )
        rollout = decoder(
            batch.goal_paths[actor, goal][:, None],
            profile[actor][:, None, None],
            batch.current_speed[actor],
        )
        errors = torch.linalg.vector_norm(rollout.positions[:, 0, 0] - batch.future[actor], dim=-1)
        ade.scatter_reduce_(0, actor, errors.mean(1).to(ade.dtype), "amin")
        fde.scatter_reduce_(0, actor, errors[:, -1].to(fde.dtype), "amin")
    unlabelled = torch.isinf(ade)
    return DecoderFloor(*(value.masked_fill(unlabelled, torch.nan) for value in (ade, fde)))
