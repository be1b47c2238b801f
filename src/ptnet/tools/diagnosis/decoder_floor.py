"""The decoder floor: how closely the Pure Pursuit decoder reproduces the ground truth when it
executes the ground truth's own acceleration profile along the ground truth's labelled paths.

No predicted profile can do better along a labelled path than the best profile, and the ground
truth's own profile is the natural one to try: the floor is the error left by the tracker (the
lookahead cutting corners, the curvature limit, its discrete steps) and by the labels (a path
that only roughly follows the future), not by the net.

Profile convention: ``a_t = (v_t - v_{t-1}) / dt`` for ``t = 1 .. T``, with ``v_0`` the current
speed and ``v_t`` the ground-truth speed at the t-th future step, so the profile moves the
decoder's speed through the ground truth's speeds. The decoder integrates positions with the
speed at the start of each sim step, so under a constant acceleration ``a`` its positions lag
those of the same speeds integrated exactly by ``a dt t / 2`` at time ``t`` (0.3 m after 6 s at
1 m/s^2 and dt = 0.1 s); that lag is part of the floor.

With fitted offsets (:func:`fitted_offset_floor`) the decoder tracks, instead of each labelled
path itself, the path's offset path (:mod:`ptnet.models.decoders.lateral_offset`) whose profile
fits the ground truth best: what a perfect head predicting offsets could ask for. The fit starts
from the ground truth's own offsets at the knot stations and then descends the floor ADE through
the rollout.

Both floors report how much of their error is cross-track: ``cte`` is the mean cross-track error
of the best rollout and ``cte_share`` (per actor) its share of the squared displacement,
``sum cte^2 / sum |error|^2`` over the steps (the rest is along-track).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from ptnet.data.batch import Batch
from ptnet.data.samples.goal_frame import GoalFrame
from ptnet.metrics.trajectory import along_cross_track_errors
from ptnet.models.decoders.lateral_offset import OffsetProfile
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder

FIT_STEPS = 40
"""Gradient steps of the offset fit after its start from the ground truth's offsets."""
FIT_LEARNING_RATE = 0.2
"""Adam's step on the raw offset values."""


class DecoderFloor(NamedTuple):
    """Per-actor floor errors, metres; NaN for actors without a labelled path.

    Attributes:
        ade: ``[B]`` lowest ADE over the actor's labelled paths.
        fde: ``[B]`` lowest FDE over the actor's labelled paths, minimised on its own.
        cte: ``[B]`` mean cross-track error of the lowest-ADE rollout.
        cte_share: ``[B]`` that rollout's cross-track share of its squared displacement.
    """

    ade: Tensor
    fde: Tensor
    cte: Tensor
    cte_share: Tensor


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
            ``future_heading``, ``goal_paths``, ``goal_match`` and ``goal_mask``.

    Returns:
        :class:`DecoderFloor`, NaN for actors without a label.
    """
    pairs = labelled_pairs(decoder, batch)
    if pairs is None:
        return _best_per_actor(batch, None, None)
    actor, paths, profile = pairs
    rollout = decoder(paths[:, None], profile[:, None, None], batch.current_speed[actor])
    return _best_per_actor(batch, actor, rollout.positions[:, 0, 0])


def fitted_offset_floor(
    decoder: PurePursuitDecoder,
    profile: OffsetProfile,
    batch: Batch,
    steps: int = FIT_STEPS,
    learning_rate: float = FIT_LEARNING_RATE,
) -> DecoderFloor:
    """:func:`decoder_floor` with the offset profile of each labelled path fitted to the ground
    truth (module docstring): ``steps`` Adam steps on the summed floor ADE from the ground
    truth's offsets at the knot stations, bounded by each path's ``goal_lane_width``."""
    pairs = labelled_pairs(decoder, batch)
    if pairs is None:
        return _best_per_actor(batch, None, None)
    actor, paths, accelerations = pairs
    future = batch.future[actor]
    labelled = batch.goal_match & batch.goal_mask
    width = batch.goal_lane_width[labelled].to(paths.dtype)
    frame = GoalFrame(*(field[labelled].to(paths.dtype) for field in batch.goal_frame))
    speed = batch.current_speed[actor]
    with torch.no_grad():
        wanted = ground_truth_knot_offsets(paths, frame, future, profile.stations.to(paths.dtype))
        raw = profile.raw_values(frame.start_offset, wanted[:, None], width)
    raw = raw.clone().requires_grad_()
    optimiser = torch.optim.Adam([raw], lr=learning_rate)
    with torch.enable_grad():
        for _ in range(steps):
            optimiser.zero_grad()
            rollout = decoder(
                profile(paths, raw, width, frame)[:, None], accelerations[:, None, None], speed
            )
            error = torch.linalg.vector_norm(rollout.positions[:, 0, 0] - future, dim=-1)
            error.mean(-1).sum().backward()
            optimiser.step()
    with torch.no_grad():
        offset_paths = profile(paths, raw, width, frame)
        rollout = decoder(offset_paths[:, None], accelerations[:, None, None], speed)
    return _best_per_actor(batch, actor, rollout.positions[:, 0, 0])


def labelled_pairs(
    decoder: PurePursuitDecoder, batch: Batch
) -> tuple[Tensor, Tensor, Tensor] | None:
    """The labelled (actor, path) pairs of ``batch``: ``actor [K]``, their paths ``[K, P, 2]``
    and the actors' ground-truth profiles ``[K, T]`` (m/s^2); None without any."""
    actor, goal = (batch.goal_match & batch.goal_mask).nonzero(as_tuple=True)
    if len(actor) == 0:
        return None
    profile = ground_truth_accelerations(batch.future_speed, batch.current_speed, decoder.output_dt)
    return actor, batch.goal_paths[actor, goal], profile[actor]


def ground_truth_knot_offsets(
    paths: Tensor, frame: GoalFrame, future: Tensor, stations: Tensor
) -> Tensor:
    """``[K, S - 1]`` signed offsets (metres, left +) of the ground truth ``future [K, T, 2]``
    from ``paths [K, P, 2]`` (``frame``, their :class:`GoalFrame`) at the knot ``stations [S]``
    after the first: those of the future point whose station along the path is nearest to each
    (the last one past its end)."""
    distance = torch.cdist(future, paths)
    nearest = distance.argmin(-1)
    point = paths.gather(1, nearest[..., None].expand(-1, -1, 2))
    normal = frame.normals.gather(1, nearest[..., None].expand(-1, -1, 2))
    offset = ((future - point) * normal).sum(-1)
    along = frame.stations.gather(1, nearest)
    closest = (along[:, None, :] - stations[1:, None]).abs().argmin(-1)
    return offset.gather(1, closest)


def _best_per_actor(batch: Batch, actor: Tensor | None, positions: Tensor | None) -> DecoderFloor:
    """Per actor the lowest ADE and FDE over its rollouts ``positions [K, T, 2]`` (of the
    pairs' actors ``actor [K]``) and the CTE and CTE share of its lowest-ADE one; NaN for
    actors without a rollout."""
    size = len(batch)
    dtype = batch.future.dtype
    ade = torch.full((size,), torch.inf, dtype=dtype)
    fde, cte, share = ade.clone(), ade.clone(), ade.clone()
    if actor is not None and positions is not None:
        future = batch.future[actor]
        errors = torch.linalg.vector_norm(positions - future, dim=-1)
        _, cross = along_cross_track_errors(
            positions[:, None],
            future,
            batch.start_position[actor],
            batch.start_heading[actor],
        )
        cross = cross[:, 0]
        pair_ade = errors.mean(1).to(dtype)
        ade.scatter_reduce_(0, actor, pair_ade, "amin")
        fde.scatter_reduce_(0, actor, errors[:, -1].to(dtype), "amin")
        best = pair_ade == ade[actor]
        squared = (errors**2).sum(1).clamp(min=1e-12)
        cte[actor[best]] = cross.mean(1).to(dtype)[best]
        share[actor[best]] = ((cross**2).sum(1) / squared).clamp(max=1.0).to(dtype)[best]
    unlabelled = torch.isinf(ade)
    return DecoderFloor(
        *(value.masked_fill(unlabelled, torch.nan) for value in (ade, fde, cte, share))
    )
