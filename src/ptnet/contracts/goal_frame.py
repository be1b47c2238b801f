"""The goal paths' frame seen from the actor: unit left normals, stations and the actor's
offset, computed once per sample by the sample builder (``goal_normals``, ``goal_stations``,
``goal_start_offset`` of :class:`ptnet.data.batch.Batch`) for the lateral-offset profiles of
:mod:`ptnet.models.decoders.lateral_offset`.

The normal of a point is the mean of its adjacent segments' directions, turned by +90 degrees;
its station is its arc length from the actor's projection onto the path (the nearest point of
the nearest segment); the actor's offset is its signed distance from the path there, positive
to the left. Computed in torch on the float32 paths the cache stores, so a frame the builder
stores equals one computed from a batch's paths.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

MIN_SEGMENT_LENGTH = 1e-3
"""Metres; shorter segments have no direction (padding, repeated points): the same threshold
as Pure Pursuit's (:data:`ptnet.models.decoders.pure_pursuit.MIN_SEGMENT_LENGTH`)."""

START_SEGMENTS = 32
"""Segments searched for the actor's projection, from the path's start: goal paths start
``behind`` (5 m) behind the actor at 1 m spacing (:class:`ptnet.data.path_config.PathConfig`),
so the projection lies in the first few, and a path that comes back near the actor later (around a
block: 7 of the default town's paths) is still projected near its start. A path whose nearest
segment is the window's last (one starting farther behind) is searched whole."""


class GoalFrame(NamedTuple):
    """Geometry of ``[..., P, 2]`` goal paths seen from the actor at the origin (no gradient).

    Attributes:
        normals: ``[..., P, 2]`` unit left normals of the points (zero where no segment around
            the point is at least :data:`MIN_SEGMENT_LENGTH` long, e.g. padded paths).
        stations: ``[..., P]`` arc length of each point from the actor's projection, metres.
        start_offset: ``[...]`` signed distance of the actor from the path at its projection
            (nearest segment), metres, positive to the left.
    """

    normals: Tensor
    stations: Tensor
    start_offset: Tensor


@torch.no_grad()
def goal_frame(paths: Tensor) -> GoalFrame:
    """The :class:`GoalFrame` of ``paths [..., P, 2]`` (metres, actor frame, P >= 2)."""
    delta = paths[..., 1:, :] - paths[..., :-1, :]
    length = torch.linalg.vector_norm(delta, dim=-1)
    usable = length > MIN_SEGMENT_LENGTH
    direction = torch.where(usable[..., None], delta / length.clamp(min=1e-12)[..., None], 0.0)
    padded = torch.nn.functional.pad(direction, (0, 0, 1, 1))
    tangent = padded[..., :-1, :] + padded[..., 1:, :]
    norm = torch.linalg.vector_norm(tangent, dim=-1, keepdim=True)
    tangent = torch.where(norm > 1e-6, tangent / norm.clamp(min=1e-12), 0.0)
    normals = torch.stack([-tangent[..., 1], tangent[..., 0]], dim=-1)

    arc = torch.nn.functional.pad(torch.cumsum(length, dim=-1), (1, 0))
    along, offset, nearest = _projection(paths, delta, length, usable, arc, START_SEGMENTS)
    at_edge = nearest == START_SEGMENTS - 1
    if length.shape[-1] > START_SEGMENTS and bool(at_edge.any()):
        whole_along, whole_offset, _ = _projection(
            paths, delta, length, usable, arc, length.shape[-1]
        )
        along = torch.where(at_edge, whole_along, along)
        offset = torch.where(at_edge, whole_offset, offset)
    return GoalFrame(normals, arc - along, offset.squeeze(-1))


def _projection(
    paths: Tensor, delta: Tensor, length: Tensor, usable: Tensor, arc: Tensor, segments: int
) -> tuple[Tensor, Tensor, Tensor]:
    """The actor's projection onto the nearest of the paths' first ``segments`` segments:
    its arc length ``[..., 1]``, the actor's signed offset ``[..., 1]`` (metres, left +) and the
    segment ``[..., 1]``; ``delta``, ``length`` and ``usable`` are the segments' vectors,
    lengths and usability, ``arc`` the points' arc lengths."""
    window = slice(0, segments)
    start, delta, length = (
        paths[..., :-1, :][..., window, :],
        delta[..., window, :],
        length[..., window],
    )
    usable = usable[..., window]
    sq_length = (length * length).clamp(min=1e-12)
    fraction = (-(start * delta).sum(-1) / sq_length).clamp(0.0, 1.0)
    foot = start + fraction[..., None] * delta
    distance = torch.where(usable, torch.linalg.vector_norm(foot, dim=-1), torch.inf)
    nearest = distance.argmin(-1, keepdim=True)
    along = (arc[..., : length.shape[-1]] + fraction * length).gather(-1, nearest)
    start, delta = (
        t.gather(-2, nearest[..., None].expand(*nearest.shape, 2)) for t in (start, delta)
    )
    side = delta[..., 0] * -start[..., 1] - delta[..., 1] * -start[..., 0]
    found = usable.gather(-1, nearest)
    offset = torch.where(found, torch.sign(side) * distance.gather(-1, nearest), 0.0)
    return along, offset, nearest
