"""Trajectory-error metrics: displacement, along-/cross-track errors and mode selection.

Shapes: predictions ``pred [B, M, T, 2]`` (M modes), ground truth ``gt [B, T, 2]``, both in
metres at ``t = dt .. T dt``; ``start_position [B, 2]`` (metres) and ``start_heading [B]``
(radians) are the actor's current state.

Along-/cross-track errors (ATE/CTE) follow the paper's appendix (GoalNet's methodology): the
ground-truth future with ``start_position`` prepended is the ground-truth path, and ground-truth
and predicted points are projected onto it; ``along`` is the arc length of the projection and
``cross`` the signed distance to the path (positive to the left). ``ATE_t = |along_pred_t -
along_gt_t|`` and ``CTE_t = |cross_pred_t|``.

The paper resamples the path at 0.1 m. The resampled points lie on the same piecewise-linear
curve, so points are projected onto the original polyline directly. The two differ only where
the resampled chords cut a vertex (turn angle theta) short, by at most 0.025 theta metres: cross
track and the along track of points on the path or outside a turn agree to under a millimetre.
Inside a turn, at distance d, the along track of any polyline projection jumps by
``2 d tan(theta / 2)`` across the vertex bisector, so there the two can differ by up to that:
4 cm for d = 1.5 m on 1 m steps of an R = 40 m curve.
"""

from __future__ import annotations

import torch
from torch import Tensor

MIN_SEGMENT_LENGTH = 1e-6
"""Path segments shorter than this (metres) are treated as a stop and take no projections."""

MIN_RAY_SEGMENT_LENGTH = 0.1
"""The end segments extended as rays are the first and last at least this long (metres), where
the path has one: the tiny steps of a real track coming to a stop point anywhere (tracker
jitter), and a ray along one would run back over the path."""


def _check_pred_gt(pred: Tensor, gt: Tensor) -> None:
    if gt.ndim != 3 or gt.shape[-1] != 2 or gt.shape[1] < 1:
        raise ValueError(f"gt must have shape [B, T, 2] with T >= 1, got {tuple(gt.shape)}")
    batch, steps = gt.shape[:2]
    if pred.ndim != 4 or pred.shape[0] != batch or pred.shape[2:] != (steps, 2):
        raise ValueError(
            f"pred must have shape [B, M, T, 2] = [{batch}, M, {steps}, 2] to match gt "
            f"{tuple(gt.shape)}, got {tuple(pred.shape)}"
        )


def check_start_pose(start_position: Tensor, start_heading: Tensor, batch: int) -> None:
    """Raise a ValueError unless the actors' current poses are ``[batch, 2]`` metres and
    ``[batch]`` radians."""
    if tuple(start_position.shape) != (batch, 2) or tuple(start_heading.shape) != (batch,):
        raise ValueError(
            f"start_position / start_heading must have shapes [{batch}, 2] / [{batch}], got "
            f"{tuple(start_position.shape)} / {tuple(start_heading.shape)}"
        )


def displacement_errors(pred: Tensor, gt: Tensor) -> Tensor:
    """Euclidean distance of every predicted point to the ground truth at the same time.

    Args:
        pred: ``[B, M, T, 2]`` metres.
        gt: ``[B, T, 2]`` metres.

    Returns:
        ``[B, M, T]`` metres.
    """
    _check_pred_gt(pred, gt)
    return torch.linalg.vector_norm(pred - gt.unsqueeze(1), dim=-1)


def mean_displacement(pred: Tensor, gt: Tensor) -> Tensor:
    """``[B, M]`` mean over the steps of :func:`displacement_errors` (metres): the per-mode
    average displacement the losses match modes by."""
    return displacement_errors(pred, gt).mean(-1)


def along_cross_track(
    points: Tensor,
    gt: Tensor,
    start_position: Tensor,
    start_heading: Tensor,
    stationary_length: float = 0.5,
) -> tuple[Tensor, Tensor]:
    """Project points onto the ground-truth path (see the module docstring).

    The path is the polyline ``start_position, gt_1 .. gt_T``. Its first and last segments of
    length at least :data:`MIN_SEGMENT_LENGTH` are extended as rays (backwards and forwards), so
    points behind the start or beyond the end of the ground truth get a signed along-track
    coordinate (negative, or above the path length); shorter (stopped) segments are skipped.
    Where the path has segments of :data:`MIN_RAY_SEGMENT_LENGTH` or more, the rays extend the
    first and last of those instead, so jitter at a stop never turns a ray backwards. If
    the path is shorter than ``stationary_length`` the straight line from ``start_position``
    along ``start_heading`` is the path instead.

    Args:
        points: ``[B, ..., 2]`` metres, e.g. ``[B, M, T, 2]`` predictions or ``[B, T, 2]``.
        gt: ``[B, T, 2]`` metres, the ground-truth future.
        start_position: ``[B, 2]`` metres.
        start_heading: ``[B]`` radians.
        stationary_length: metres.

    Returns:
        ``(along, cross)``, each ``points.shape[:-1]``, metres: arc length of the projection from
        ``start_position``, and signed distance to the path (positive to the left).
    """
    if gt.ndim != 3 or gt.shape[-1] != 2 or gt.shape[1] < 1:
        raise ValueError(f"gt must have shape [B, T, 2] with T >= 1, got {tuple(gt.shape)}")
    batch, steps = gt.shape[:2]
    if points.ndim < 2 or points.shape[0] != batch or points.shape[-1] != 2:
        raise ValueError(
            f"points must have shape [B, ..., 2] with B = {batch} to match gt "
            f"{tuple(gt.shape)}, got {tuple(points.shape)}"
        )
    check_start_pose(start_position, start_heading, batch)
    path = torch.cat([start_position.unsqueeze(1), gt], dim=1)  # [B, S+1, 2], S = T segments
    ramp = torch.arange(steps + 1, device=gt.device, dtype=gt.dtype).unsqueeze(-1)  # [S+1, 1] m
    heading = torch.stack([start_heading.cos(), start_heading.sin()], dim=-1)  # [B, 2]
    straight = start_position.unsqueeze(1) + ramp * heading.unsqueeze(1)
    path_length = torch.linalg.vector_norm(torch.diff(path, dim=1), dim=-1).sum(-1)  # [B]
    path = torch.where((path_length < stationary_length)[:, None, None], straight, path)

    seg_start = path[:, :-1]  # [B, S, 2]
    seg = torch.diff(path, dim=1)  # [B, S, 2]
    seg_length = torch.linalg.vector_norm(seg, dim=-1)  # [B, S]
    proper = seg_length >= MIN_SEGMENT_LENGTH
    long_segment = seg_length >= MIN_RAY_SEGMENT_LENGTH
    ray_candidate = torch.where(long_segment.any(-1, keepdim=True), long_segment, proper)
    index = torch.arange(steps, device=gt.device)
    first = torch.where(ray_candidate, index, steps).amin(-1, keepdim=True)  # [B, 1]
    last = torch.where(ray_candidate, index, -1).amax(-1, keepdim=True)
    lower = torch.where(index == first, -torch.inf, 0.0).to(gt.dtype)  # [B, S]
    upper = torch.where(index == last, torch.inf, 1.0).to(gt.dtype)

    query = points.reshape(batch, -1, 1, 2)  # [B, N, 1, 2]
    rel = query - seg_start.unsqueeze(1)  # [B, N, S, 2]
    seg_b = seg.unsqueeze(1)
    squared = torch.where(proper, seg_length.square(), 1.0).unsqueeze(1)  # [B, 1, S]
    fraction = ((rel * seg_b).sum(-1) / squared).clamp(lower.unsqueeze(1), upper.unsqueeze(1))
    offset = rel - fraction.unsqueeze(-1) * seg_b  # from the foot point to the query
    distance = torch.linalg.vector_norm(offset, dim=-1)  # [B, N, S]
    nearest = torch.where(proper.unsqueeze(1), distance, torch.inf).argmin(-1, keepdim=True)

    arc_start = (seg_length.cumsum(-1) - seg_length).unsqueeze(1)  # [B, 1, S]
    along_all = arc_start + fraction * seg_length.unsqueeze(1)
    side = torch.sign(seg_b[..., 0] * rel[..., 1] - seg_b[..., 1] * rel[..., 0])
    along = along_all.gather(-1, nearest)
    cross = side.gather(-1, nearest) * distance.gather(-1, nearest)
    shape = points.shape[:-1]
    return along.reshape(shape), cross.reshape(shape)


def along_cross_track_errors(
    pred: Tensor,
    gt: Tensor,
    start_position: Tensor,
    start_heading: Tensor,
    stationary_length: float = 0.5,
) -> tuple[Tensor, Tensor]:
    """Along-track (ATE) and cross-track (CTE) errors of predictions against the ground truth.

    Args:
        pred: ``[B, M, T, 2]`` metres.
        gt: ``[B, T, 2]`` metres.
        start_position: ``[B, 2]`` metres.
        start_heading: ``[B]`` radians.
        stationary_length: metres, see :func:`along_cross_track`.

    Returns:
        ``(ate, cte)``, each ``[B, M, T]`` metres: ``|along_pred - along_gt|`` and
        ``|cross_pred|``.
    """
    _check_pred_gt(pred, gt)
    along_pred, cross_pred = along_cross_track(
        pred, gt, start_position, start_heading, stationary_length
    )
    along_gt, _ = along_cross_track(gt, gt, start_position, start_heading, stationary_length)
    return (along_pred - along_gt.unsqueeze(1)).abs(), cross_pred.abs()


def _check_modes(values: Tensor, mode_mask: Tensor, name: str) -> None:
    if values.ndim != 2 or tuple(mode_mask.shape) != tuple(values.shape):
        raise ValueError(
            f"{name} and mode_mask must both have shape [B, M], got {tuple(values.shape)} and "
            f"{tuple(mode_mask.shape)}"
        )
    if mode_mask.dtype != torch.bool:
        raise ValueError(f"mode_mask must be a bool tensor, got {mode_mask.dtype}")


def rank_modes(log_probs: Tensor, mode_mask: Tensor) -> Tensor:
    """Mode indices ``[B, M]`` of each actor, most probable first: the one ranking of modes
    every metric uses.

    Valid modes (``mode_mask [B, M]`` True) come first, by descending ``log_probs [B, M]``;
    modes of equal probability keep their index order (the lower index ranks first); the
    invalid modes follow. The top k of an actor are the first ``min(k, valid modes)`` entries.

    Raises:
        ValueError: shapes differ, or a valid mode's log-probability is NaN or ``+inf``.
    """
    _check_modes(log_probs, mode_mask, "log_probs")
    valid_log_probs = log_probs[mode_mask]
    if bool(valid_log_probs.isnan().any()) or bool((valid_log_probs == torch.inf).any()):
        raise ValueError("log_probs of valid modes must not be NaN or +inf")
    masked = torch.where(mode_mask, log_probs, -torch.inf)
    by_probability = masked.sort(dim=-1, descending=True, stable=True).indices
    invalid_last = (~mode_mask.gather(-1, by_probability)).to(torch.uint8)
    return by_probability.gather(-1, invalid_last.sort(dim=-1, stable=True).indices)


def most_probable_mode(log_probs: Tensor, mode_mask: Tensor) -> Tensor:
    """Index ``[B]`` of the first mode of :func:`rank_modes`: the valid mode with the highest
    ``log_probs [B, M]``, the lowest index among equals. ``mode_mask [B, M]`` (bool) marks the
    valid modes."""
    return rank_modes(log_probs, mode_mask)[:, 0]


def best_mode(ade: Tensor, mode_mask: Tensor) -> Tensor:
    """Index ``[B]`` of the valid mode with the lowest average displacement error ``ade [B, M]``.

    ``mode_mask [B, M]`` (bool) marks the valid modes.
    """
    _check_modes(ade, mode_mask, "ade")
    return torch.where(mode_mask, ade, torch.inf).argmin(-1)


def nearest_goal(points: Tensor, goal_paths: Tensor, goal_mask: Tensor) -> Tensor:
    """Index ``[B, M]`` of the valid goal path nearest each point (ties: the lower index).

    Args:
        points: ``[B, M, 2]`` metres, e.g. the final points of M modes.
        goal_paths: ``[B, G, P, 2]`` polylines, metres.
        goal_mask: ``[B, G]`` bool; every actor needs a valid goal.

    Returns:
        ``[B, M]`` goal indices. Distances are to the polylines' segments; modes are processed in
        chunks, so sets of 1000+ modes fit in memory.
    """
    if not bool(goal_mask.any(-1).all()):
        raise ValueError("every actor needs at least one valid goal (a goal_mask row is all False)")
    start, end = goal_paths[:, :, :-1], goal_paths[:, :, 1:]  # [B, G, S, 2]
    delta = end - start
    length2 = (delta * delta).sum(-1).clamp_min(MIN_SEGMENT_LENGTH**2)
    chunks = []
    for chunk in points.split(64, dim=1):
        rel = chunk[:, :, None, None] - start[:, None]  # [B, C, G, S, 2]
        t = ((rel * delta[:, None]).sum(-1) / length2[:, None]).clamp(0.0, 1.0)
        distance = (rel - t[..., None] * delta[:, None]).norm(dim=-1).amin(-1)  # [B, C, G]
        chunks.append(torch.where(goal_mask[:, None], distance, torch.inf).argmin(-1))
    return torch.cat(chunks, dim=1)


def longitudinal_jerk(trajectories: Tensor, start_position: Tensor, dt: float) -> Tensor:
    """Jerk ``[B, M, T-2]`` (m/s^3) of the speed along each trajectory.

    Speeds are the step lengths over ``dt`` of ``trajectories [B, M, T, 2]`` (metres) with
    ``start_position [B, 2]`` prepended; jerk is their second difference over ``dt^2``, so it
    sees the trajectory alone, not the current speed or acceleration.
    """
    if trajectories.ndim != 4 or trajectories.shape[2] < 3:
        raise ValueError(
            f"trajectories must have shape [B, M, T, 2] with T >= 3, got "
            f"{tuple(trajectories.shape)}"
        )
    start = start_position[:, None, None].expand(-1, trajectories.shape[1], 1, 2)
    points = torch.cat([start.to(trajectories), trajectories], dim=2)
    speed = torch.linalg.vector_norm(points.diff(dim=2), dim=-1) / dt
    return speed.diff(n=2, dim=-1) / dt**2
