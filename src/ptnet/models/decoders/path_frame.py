"""Differentiable conversions between Cartesian points and a path's Frenet frame (torch).

The path frame of a polyline: ``along`` is the arc length from the polyline's first point,
``cross`` the signed lateral offset (positive to the left of the direction of travel).
Beyond the ends the first and last segments extend as straight rays.
"""

from __future__ import annotations

import torch
from torch import Tensor

EPS = 1e-6


def _segments(paths: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Segment starts ``[..., S, 2]``, unit directions ``[..., S, 2]``, start arc lengths and
    lengths ``[..., S]`` of polylines ``[..., P, 2]`` (zero-length segments point along +x)."""
    delta = paths[..., 1:, :] - paths[..., :-1, :]
    length = delta.norm(dim=-1)
    safe = length.clamp_min(EPS)[..., None]
    unit = torch.where(length[..., None] > EPS, delta / safe, torch.tensor([1.0, 0.0]).to(delta))
    start = torch.cumsum(length, dim=-1) - length
    return paths[..., :-1, :], unit, start, length


def path_to_cartesian(paths: Tensor, along: Tensor, cross: Tensor) -> tuple[Tensor, Tensor]:
    """Points and path headings at path-frame coordinates.

    Args:
        paths: ``[..., P, 2]`` polylines, metres.
        along / cross: ``[..., Q]`` arc length from the first point and lateral offset, metres.

    Returns:
        points ``[..., Q, 2]`` and the path's tangent heading there ``[..., Q]`` (radians).
        Differentiable in ``along``, ``cross`` and the path points.
    """
    starts, unit, start_s, _ = _segments(paths)
    num_segments = start_s.shape[-1]
    index = (
        torch.searchsorted(start_s.detach().contiguous(), along.detach().contiguous(), right=True)
        - 1
    )
    index = index.clamp(0, num_segments - 1)
    gather = lambda x: torch.gather(x, -2, index[..., None].expand(*index.shape, 2))  # noqa: E731
    origin, direction = gather(starts), gather(unit)
    offset = along - torch.gather(start_s, -1, index)
    normal = torch.stack([-direction[..., 1], direction[..., 0]], dim=-1)
    points = origin + offset[..., None] * direction + cross[..., None] * normal
    return points, torch.atan2(direction[..., 1], direction[..., 0])


def cartesian_to_path(paths: Tensor, points: Tensor) -> tuple[Tensor, Tensor]:
    """Path-frame coordinates ``along``, ``cross`` ``[..., Q]`` of points ``[..., Q, 2]`` on
    polylines ``[..., P, 2]`` (nearest segment; the end segments extend as rays)."""
    starts, unit, start_s, seg_len = _segments(paths)
    rel = points[..., :, None, :] - starts[..., None, :, :]
    t = (rel * unit[..., None, :, :]).sum(-1)
    num_segments = start_s.shape[-1]
    lower = torch.where(torch.arange(num_segments, device=t.device) == 0, -torch.inf, 0.0)
    t = torch.maximum(t, lower.to(t))
    last = torch.arange(num_segments, device=t.device) == num_segments - 1
    t = torch.where(last, t, torch.minimum(t, seg_len[..., None, :].expand_as(t)))
    normal = torch.stack([-unit[..., 1], unit[..., 0]], dim=-1)
    cross_all = (rel * normal[..., None, :, :]).sum(-1)
    offset = rel - t[..., None] * unit[..., None, :, :]
    best = offset.norm(dim=-1).argmin(-1, keepdim=True)
    along = torch.gather(start_s[..., None, :].expand_as(t) + t, -1, best)[..., 0]
    cross = torch.gather(cross_all, -1, best)[..., 0]
    return along, cross
