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

With a learned map-free path (:mod:`ptnet.models.decoders.map_free_path`) the actors labelled
with their map-free path get, in both floors, the floor of the path family the model uses: the
member of the family (the curvature profile bending the map-free path) that fits the ground truth
best (:func:`fitted_map_free_positions`). The fit starts from the ground truth's own curvature at
the knot stations, descends the floor ADE through the rollout and keeps, per actor, the best
rollout it met (the fixed arc, ``r = 0``, included).

Both floors report how much of their error is cross-track: ``cte`` is the mean cross-track error
of the best rollout and ``cte_share`` (per actor) its share of the squared displacement,
``sum cte^2 / sum |error|^2`` over the steps (the rest is along-track).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from ptnet.contracts.goal_frame import GoalFrame
from ptnet.data.batch import Batch
from ptnet.metrics.trajectory import along_cross_track_errors
from ptnet.models.decoders.lateral_offset import OffsetProfile
from ptnet.models.decoders.map_free_path import CurvatureProfile
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder

FIT_STEPS = 40
"""Gradient steps of the offset fit after its start from the ground truth's offsets."""
FIT_LEARNING_RATE = 0.2
"""Adam's step on the raw offset values."""
MAP_FREE_FIT_STEPS = 150
"""Gradient steps of the map-free curvature fit after its start from the ground truth's."""
MAP_FREE_FIT_LEARNING_RATE = 0.05
"""Adam's step on the raw curvature values."""
MIN_WINDOW = 2.0
"""Metres of the ground truth's travel a knot's curvature is measured over at least; a knot
beyond the travelled distance keeps the previous knot's curvature."""


class LabelledPairs(NamedTuple):
    """The labelled (actor, goal) pairs of a batch: ``actor [K]``, ``goal [K]``, their paths
    ``paths [K, P, 2]`` and the actors' ground-truth profiles ``accelerations [K, T]``."""

    actor: Tensor
    goal: Tensor
    paths: Tensor
    accelerations: Tensor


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


def decoder_floor(
    decoder: PurePursuitDecoder, batch: Batch, map_free: CurvatureProfile | None = None
) -> DecoderFloor:
    """Execute every actor's ground-truth profile along each of its labelled paths
    (``goal_match & goal_mask``) and keep the best errors per actor.

    Only the labelled (actor, path) pairs are rolled out, as one decoder call of
    ``[K, 1, P, 2]`` paths. The future's step must be ``decoder.output_dt``.

    Args:
        decoder: the Pure Pursuit decoder (its settings: lookahead, curvature limit, ...).
        batch: B actor samples; reads ``future``, ``future_speed``, ``current_speed``,
            ``future_heading``, ``goal_paths``, ``goal_match`` and ``goal_mask``.
        map_free: the model's learned map-free path family; with it the map-free labels get
            the best member of the family (:func:`fitted_map_free_positions`), without it the
            fixed arc.

    Returns:
        :class:`DecoderFloor`, NaN for actors without a label.
    """
    pairs = labelled_pairs(decoder, batch)
    if pairs is None:
        return _best_per_actor(batch, None, None)
    with torch.no_grad():
        positions = _rollout(decoder, batch, pairs, pairs.paths[:, None])
    if map_free is not None:
        positions = fitted_map_free_positions(decoder, map_free, batch, pairs, positions)
    return _best_per_actor(batch, pairs.actor, positions)


def _rollout(decoder: PurePursuitDecoder, batch: Batch, pairs: LabelledPairs, paths: Tensor):
    """Positions ``[K, T, 2]`` of the pairs' ground-truth profiles along ``paths [K, 1, P, 2]``."""
    rollout = decoder(paths, pairs.accelerations[:, None, None], batch.current_speed[pairs.actor])
    return rollout.positions[:, 0, 0]


def fitted_offset_floor(
    decoder: PurePursuitDecoder,
    profile: OffsetProfile,
    batch: Batch,
    steps: int = FIT_STEPS,
    learning_rate: float = FIT_LEARNING_RATE,
    map_free: CurvatureProfile | None = None,
) -> DecoderFloor:
    """:func:`decoder_floor` with the offset profile of each labelled path fitted to the ground
    truth (module docstring): ``steps`` Adam steps on the summed floor ADE from the ground
    truth's offsets at the knot stations, bounded by each path's ``goal_lane_width``; with
    ``map_free`` the map-free labels get the learned family's best member instead (the model
    offsets no map-free path)."""
    pairs = labelled_pairs(decoder, batch)
    if pairs is None:
        return _best_per_actor(batch, None, None)
    actor, _, paths, accelerations = pairs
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
        positions = _rollout(decoder, batch, pairs, profile(paths, raw, width, frame)[:, None])
    if map_free is not None:
        positions = fitted_map_free_positions(decoder, map_free, batch, pairs, positions)
    return _best_per_actor(batch, actor, positions)


def fitted_map_free_positions(
    decoder: PurePursuitDecoder,
    profile: CurvatureProfile,
    batch: Batch,
    pairs: LabelledPairs,
    positions: Tensor,
    steps: int = MAP_FREE_FIT_STEPS,
    learning_rate: float = MAP_FREE_FIT_LEARNING_RATE,
) -> Tensor:
    """``positions [K, T, 2]`` of the pairs with those of the map-free ones replaced by the
    rollout along the best member of the learned family ``profile`` (module docstring):
    ``steps`` Adam steps on the summed floor ADE from the ground truth's knot curvatures, the
    best rollout per pair kept (the fixed arc's, ``r = 0``, included)."""
    free = batch.goal_is_map_free[pairs.actor, pairs.goal]
    if not bool(free.any()):
        return positions
    chosen = LabelledPairs(*(field[free] for field in pairs))
    stations = batch.goal_stations[chosen.actor, chosen.goal].to(chosen.paths.dtype)
    future = batch.future[chosen.actor].to(positions.dtype)
    with torch.no_grad():
        arc = torch.zeros(len(future), 1, profile.knots, dtype=chosen.paths.dtype)
        best = _rollout(decoder, batch, chosen, profile(chosen.paths, arc, stations))
        best_ade = torch.linalg.vector_norm(best - future, dim=-1).mean(-1)
        wanted = ground_truth_knot_curvatures(future, profile.stations.to(future.dtype))
        raw = profile.raw_values(chosen.paths, stations, wanted[:, None].to(chosen.paths.dtype))
    raw = raw.clone().requires_grad_()
    optimiser = torch.optim.Adam([raw], lr=learning_rate)
    with torch.enable_grad():
        for _ in range(steps + 1):
            optimiser.zero_grad()
            rolled = _rollout(decoder, batch, chosen, profile(chosen.paths, raw, stations))
            ade = torch.linalg.vector_norm(rolled - future, dim=-1).mean(-1)
            better = ade.detach() < best_ade
            best[better], best_ade[better] = rolled.detach()[better], ade.detach()[better]
            ade.sum().backward()
            optimiser.step()
    result = positions.clone()
    result[free] = best
    return result


def ground_truth_knot_curvatures(future: Tensor, stations: Tensor) -> Tensor:
    """``[K, S - 1]`` mean curvature (1/m, left +) of the ground truth ``future [K, T, 2]``
    (from the origin) around each knot of ``stations [S]`` after the first: its heading change
    over the knot's window (half way to each neighbour knot, as far again past the last) within
    the travelled distance; a knot whose window there is shorter than :data:`MIN_WINDOW` keeps
    the previous knot's (0 for the first)."""
    points = torch.cat([future.new_zeros(len(future), 1, 2), future], dim=1)
    delta = points[:, 1:] - points[:, :-1]
    length = torch.linalg.vector_norm(delta, dim=-1)
    moving = length > 0.05
    index = torch.where(moving, torch.arange(length.shape[1]), 0).cummax(-1).values
    heading = torch.atan2(delta[..., 1], delta[..., 0]).gather(-1, index)
    turns = torch.diff(heading, dim=-1)
    turns = torch.atan2(torch.sin(turns), torch.cos(turns))
    heading = torch.nn.functional.pad(torch.cumsum(turns, -1), (1, 0)) + heading[:, :1]
    arc = torch.cumsum(length, -1)  # the arc length at each segment's end
    travelled = arc[:, -1]

    def heading_at(s: Tensor) -> Tensor:
        segment = torch.searchsorted(arc, s[:, None].contiguous()).clamp(max=arc.shape[1] - 1)
        return heading.gather(-1, segment)[:, 0]

    edges = (stations[:-1] + stations[1:]) / 2
    edges = torch.cat([edges, (stations[-1] + (stations[-1] - stations[-2]) / 2)[None]])
    curvatures, previous = [], future.new_zeros(len(future))
    for start, end in zip(edges[:-1], edges[1:], strict=True):
        low, high = start.clamp(max=travelled), end.clamp(max=travelled)
        window = high - low
        measured = (heading_at(high) - heading_at(low)) / window.clamp(min=MIN_WINDOW)
        previous = torch.where(window >= MIN_WINDOW, measured, previous)
        curvatures.append(previous)
    return torch.stack(curvatures, -1)


def labelled_pairs(decoder: PurePursuitDecoder, batch: Batch) -> LabelledPairs | None:
    """The labelled (actor, goal) pairs of ``batch`` (their ground-truth profiles in m/s^2);
    None without any."""
    actor, goal = (batch.goal_match & batch.goal_mask).nonzero(as_tuple=True)
    if len(actor) == 0:
        return None
    profile = ground_truth_accelerations(batch.future_speed, batch.current_speed, decoder.output_dt)
    return LabelledPairs(actor, goal, batch.goal_paths[actor, goal], profile[actor])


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
