"""Lateral offset profiles: where in its lane each mode drives (beyond the paper).

Pure Pursuit with a 10 m lookahead pulls every trajectory onto its goal path's centreline, while
drivers hold an offset in their lanes, drift and cut corners (README, Decoder floor). PTNet's head
therefore predicts, per mode, besides the acceleration profile, a smooth lateral offset from the
goal path over arc length, and Pure Pursuit tracks the offset path:

    q_i = p_i + d(s_i) n_i

with ``p_i`` the path points, ``n_i`` their unit left normals (the mean of the adjacent segments'
directions, turned by +90 degrees), ``s_i`` their arc length from the actor's projection onto the
path and ``d`` piecewise linear between knots at fixed ``stations`` (metres; flat before the first
and after the last). The first knot, at station 0, is the actor's measured offset ``d_0`` (its
signed distance from the path at its projection, positive to the left), so a mode that keeps its
place in the lane starts on its own path; the others are

    d_k = B tanh(atanh(d_0 / B) + r_k),    B = lane_width / 2 + allowance

from the head's raw outputs ``r_k``: bounded by ``B`` (``d_0`` clipped to 0.99 B inside the
atanh), and, at ``r = 0``, holding the measured offset. ``B`` is the path's label corridor
(:mod:`ptnet.data.samples.labels`): any labelled future lies within it.

Feasibility is untouched: the Pure Pursuit guarantees hold for any path
(:mod:`ptnet.models.decoders.pure_pursuit`), so they hold for every offset path; the offsets only
move the points the tracker steers toward. The path geometry (normals, stations, ``d_0``) is data
and carries no gradient; gradients reach the raw offsets through the path points, which both
rollout implementations differentiate (the fused one with its hand-written adjoint).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.models.decoders.pure_pursuit import MIN_SEGMENT_LENGTH
from ptnet.models.heads.mlps import goal_inputs
from ptnet.models.layers import MLP

DEFAULT_STATIONS = (0.0, 10.0, 20.0, 35.0, 55.0, 80.0)
"""Knot stations (metres ahead of the actor's projection): one lookahead apart near the actor,
wider later, where the horizon's positions are less certain; 80 m is 6 s at 13 m/s."""

START_SEGMENTS = 32
"""Segments searched first for the actor's projection, from the path's start: goal paths start
``behind`` (5 m) behind the actor at 1 m spacing (:class:`ptnet.data.paths.PathConfig`), so the
projection lies in the first few; where the nearest is the window's last, the whole path is
searched."""

START_CLIP = 0.99
"""The measured offset enters the atanh clipped to this fraction of the bound."""


class PathFrame(NamedTuple):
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
def path_frame(paths: Tensor) -> PathFrame:
    """The :class:`PathFrame` of ``paths [..., P, 2]`` (metres, actor frame, P >= 2)."""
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
    if length.shape[-1] > START_SEGMENTS and bool((nearest == START_SEGMENTS - 1).any()):
        along, offset, _ = _projection(paths, delta, length, usable, arc, length.shape[-1])
    return PathFrame(normals, arc - along, offset.squeeze(-1))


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


def knot_weights(stations: Tensor, knot_stations: Tensor) -> Tensor:
    """``[..., P, K]`` weights of the K knots at each point's station ``stations [..., P]``:
    linear interpolation between ``knot_stations [K]`` (increasing), flat outside them."""
    clamped = stations.clamp(float(knot_stations[0]), float(knot_stations[-1]))
    upper = torch.searchsorted(knot_stations, clamped.contiguous()).clamp(1, len(knot_stations) - 1)
    low, high = knot_stations[upper - 1], knot_stations[upper]
    fraction = (clamped - low) / (high - low)
    weights = stations.new_zeros(*stations.shape, len(knot_stations))
    weights.scatter_(-1, (upper - 1)[..., None], (1 - fraction)[..., None])
    weights.scatter_add_(-1, upper[..., None], fraction[..., None])
    return weights


class OffsetProfile(nn.Module):
    """Offset profiles over knots at fixed stations, bounded by the lanes' widths (module
    docstring); no parameters.

    Args:
        stations: knot stations in metres, increasing, the first 0 (the actor's measured
            offset); a profile has ``len(stations) - 1`` raw values.
        allowance: metres the bound reaches past the lane's half width (the label corridor's).
    """

    def __init__(self, stations: tuple[float, ...] = DEFAULT_STATIONS, allowance: float = 0.75):
        super().__init__()
        stations = tuple(float(s) for s in stations)
        if len(stations) < 2 or stations[0] != 0.0:
            raise ValueError(f"stations must start at 0 m and have >= 2 knots, got {stations}")
        if any(b <= a for a, b in zip(stations, stations[1:], strict=False)):
            raise ValueError(f"stations must increase, got {stations}")
        if not (math.isfinite(allowance) and allowance >= 0):
            raise ValueError(f"allowance must be >= 0 m, got {allowance}")
        self.allowance = allowance
        self.register_buffer("stations", torch.tensor(stations), persistent=False)

    @property
    def knots(self) -> int:
        """Raw values per profile (the knots after the first)."""
        return len(self.stations) - 1

    def bound(self, lane_width: Tensor) -> Tensor:
        """``[...]`` largest offset, metres, of paths with lanes ``lane_width [...]`` wide."""
        return lane_width / 2 + self.allowance

    def offsets(self, start_offset: Tensor, raw: Tensor, lane_width: Tensor) -> Tensor:
        """Knot offsets ``[..., N, K + 1]`` (metres, the first the measured one) from the
        measured ``start_offset [...]``, raw values ``raw [..., N, K]`` and the paths'
        ``lane_width [...]``."""
        bound = self.bound(lane_width)[..., None, None].to(raw.dtype)
        start = start_offset[..., None, None].expand(*raw.shape[:-1], 1).to(raw.dtype)
        later = bound * torch.tanh(start_atanh(start, bound) + raw)
        return torch.cat([start, later], dim=-1)

    def raw_values(self, start_offset: Tensor, offsets: Tensor, lane_width: Tensor) -> Tensor:
        """The raw values ``[..., N, K]`` whose knots are ``offsets [..., N, K]`` (metres,
        clipped inside the bound), the inverse of :meth:`offsets` after the first knot."""
        bound = self.bound(lane_width)[..., None, None].to(offsets.dtype)
        start = start_offset[..., None, None].to(offsets.dtype)
        inside = (offsets / bound).clamp(-START_CLIP, START_CLIP)
        return torch.atanh(inside) - start_atanh(start, bound)

    def forward(
        self, paths: Tensor, raw: Tensor, lane_width: Tensor, frame: PathFrame | None = None
    ) -> Tensor:
        """Offset paths ``[..., N, P, 2]`` of ``paths [..., P, 2]`` (actor frame, metres) for
        raw values ``raw [..., N, K]`` and ``lane_width [...]`` (metres); ``frame``, the paths'
        :func:`path_frame`, where the caller already has it."""
        if raw.shape[-1] != self.knots or raw.shape[:-2] != paths.shape[:-2]:
            raise ValueError(
                f"expected raw offsets [..., N, {self.knots}] for paths {tuple(paths.shape)}, "
                f"got {tuple(raw.shape)}"
            )
        frame = path_frame(paths) if frame is None else frame
        knots = self.offsets(frame.start_offset, raw, lane_width)
        weights = knot_weights(frame.stations, self.stations.to(paths.dtype)).to(knots.dtype)
        point_offsets = torch.einsum("...nk,...pk->...np", knots, weights)
        return paths[..., None, :, :] + point_offsets[..., None] * frame.normals[..., None, :, :]


def start_atanh(start: Tensor, bound: Tensor) -> Tensor:
    """``atanh`` of the measured offset over the bound, clipped to :data:`START_CLIP`."""
    return torch.atanh((start / bound).clamp(-START_CLIP, START_CLIP))


class LateralOffset(nn.Module):
    """Predicts, per goal and temporal mode, an :class:`OffsetProfile` and returns the offset
    paths Pure Pursuit tracks (module docstring).

    Its MLP reads the head's per-goal input (actor, edge and goal embeddings) and starts at
    zero, so every mode first holds the actor's measured offset.

    Args:
        hidden_dim: size of the actor, edge and goal embeddings.
        temporal_modes: N, modes per goal.
        stations, allowance: of the :class:`OffsetProfile`.
    """

    def __init__(
        self,
        hidden_dim: int,
        temporal_modes: int,
        stations: tuple[float, ...] = DEFAULT_STATIONS,
        allowance: float = 0.75,
    ):
        super().__init__()
        require_at_least("temporal_modes", temporal_modes, 1)
        self.temporal_modes = temporal_modes
        self.profile = OffsetProfile(stations, allowance)
        self.mlp = MLP(3 * hidden_dim, hidden_dim, temporal_modes * self.profile.knots)
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(
        self, paths: Tensor, actor: Tensor, edges: Tensor, goals: Tensor, lane_width: Tensor
    ) -> Tensor:
        """Offset paths ``[B, G, N, P, 2]`` of the goal paths ``[B, G, P, 2]`` from the
        embeddings (``actor [B, D]``, ``edges`` / ``goals [B, G, D]``) and the paths'
        ``lane_width [B, G]`` (metres)."""
        raw = self.mlp(goal_inputs(actor, edges, goals))
        raw = raw.unflatten(-1, (self.temporal_modes, self.profile.knots))
        return self.profile(paths, raw, lane_width)


def lateral_offset(
    enabled: bool,
    hidden_dim: int,
    temporal_modes: int,
    stations: tuple[float, ...],
    allowance: float,
) -> LateralOffset | None:
    """The :class:`LateralOffset` of ``model.lateral_offset`` (None while not ``enabled``)."""
    if not enabled:
        return None
    return LateralOffset(hidden_dim, temporal_modes, tuple(stations), allowance)
