"""Lateral offset profiles: where in its lane each mode drives (beyond the paper).

Pure Pursuit with a 10 m lookahead pulls every trajectory onto its goal path's centreline, while
drivers hold an offset in their lanes, drift and cut corners (docs/samples.md, Decoder floor).
PTNet's head therefore predicts, per mode, besides the acceleration profile, a smooth lateral
offset from the goal path over arc length, and Pure Pursuit tracks the offset path:

    q_i = p_i + d(s_i) n_i

with ``p_i`` the path points, ``n_i`` their unit left normals, ``s_i`` their arc length from the
actor's projection onto the path (the sample's :class:`~ptnet.contracts.goal_frame.GoalFrame`,
stored with the goal paths) and ``d`` piecewise linear between knots at fixed ``stations``
(metres; flat before the first and after the last). The first knot, at station 0, is the actor's
measured offset ``d_0`` (its signed distance from the path at its projection, positive to the
left), so a mode that keeps its place in the lane starts on its own path; the others are

    d_k = B tanh(atanh(d_0 / B) + r_k),    B = lane_width / 2 + allowance

from the head's raw outputs ``r_k``: bounded by ``B`` (``d_0`` clipped to 0.99 B inside the
atanh), and, at ``r = 0``, holding the measured offset. ``B`` is the path's label corridor
(:mod:`ptnet.data.samples.labels`): any labelled future lies within it.

Feasibility is untouched: the Pure Pursuit guarantees hold for any path
(:mod:`ptnet.models.decoders.pure_pursuit`), so they hold for every offset path; the offsets only
move the points the tracker steers toward. The path geometry (normals, stations, ``d_0``) is data,
built once per sample rather than on each step, and carries no gradient; gradients reach the raw
offsets through the path points, which both rollout implementations differentiate (the fused one
with its hand-written adjoint). On the CPU the offset points themselves come from a fused kernel
(:mod:`ptnet.models.decoders.path_fused`, with ``model.decoder.implementation``); the torch
expression here (:func:`interpolate_knots`, :class:`OffsetPoints`) is its reference.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.contracts.goal_frame import GoalFrame, goal_frame
from ptnet.models.decoders.pure_pursuit import PATH_KERNELS, check_implementation, fused_kernels
from ptnet.models.heads.mlps import mode_values, profiles_per_goal, zero_layer

DEFAULT_STATIONS = (0.0, 10.0, 20.0, 35.0, 55.0, 80.0)
"""Knot stations (metres ahead of the actor's projection): one lookahead apart near the actor,
wider later, where the horizon's positions are less certain; 80 m is 6 s at 13 m/s."""

START_CLIP = 0.99
"""The measured offset enters the atanh clipped to this fraction of the bound."""


def interpolate_knots(values: Tensor, stations: Tensor, knot_stations: Tensor) -> Tensor:
    """``[..., N, P]`` the profiles ``values [..., N, K]`` at knots ``knot_stations [K]``
    (increasing) interpolated linearly to each point's station ``stations [..., P]``, flat
    outside the knots: ``v_0 + sum_k (v_{k+1} - v_k) clamp((s - s_k) / (s_{k+1} - s_k), 0, 1)``,
    one ramp per knot interval, as elementwise products (a batched matrix product of these small
    shapes costs several times more on the CPU, its backward too)."""
    result = values[..., :1].expand(*values.shape[:-1], stations.shape[-1])
    steps = values.diff(dim=-1)[..., None]  # [..., N, K - 1, 1]
    bounds = knot_stations.tolist()  # one conversion, not one per knot
    for k, (low, high) in enumerate(zip(bounds, bounds[1:], strict=False)):
        ramp = ((stations - low) / (high - low)).clamp(0, 1).to(values.dtype)
        result = torch.addcmul(result, steps[..., k, :], ramp[..., None, :])
    return result


class OffsetProfile(nn.Module):
    """Offset profiles over knots at fixed stations, bounded by the lanes' widths (module
    docstring); no parameters.

    Args:
        stations: knot stations in metres, increasing, the first 0 (the actor's measured
            offset); a profile has ``len(stations) - 1`` raw values.
        allowance: metres the bound reaches past the lane's half width (the label corridor's).
        implementation: ``model.decoder.implementation``: the offset points from the fused
            kernel (:mod:`ptnet.models.decoders.path_fused`; ``auto``: on the CPU, where the
            path geometry carries no gradient) or from the torch expression (``reference``).
    """

    def __init__(
        self,
        stations: tuple[float, ...] = DEFAULT_STATIONS,
        allowance: float = 0.75,
        implementation: str = "auto",
    ):
        super().__init__()
        self.implementation = check_implementation(implementation)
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
        self, paths: Tensor, raw: Tensor, lane_width: Tensor, frame: GoalFrame | None = None
    ) -> Tensor:
        """Offset paths ``[..., N, P, 2]`` of ``paths [..., P, 2]`` (actor frame, metres) for
        raw values ``raw [..., N, K]`` and ``lane_width [...]`` (metres); ``frame``, the paths'
        :func:`~ptnet.contracts.goal_frame.goal_frame` (computed here where not given)."""
        if raw.shape[-1] != self.knots or raw.shape[:-2] != paths.shape[:-2]:
            raise ValueError(
                f"expected raw offsets [..., N, {self.knots}] for paths {tuple(paths.shape)}, "
                f"got {tuple(raw.shape)}"
            )
        frame = goal_frame(paths) if frame is None else frame
        knots = self.offsets(frame.start_offset, raw, lane_width)
        geometry = (frame.normals, frame.stations)
        fused = fused_kernels(self.implementation, paths.device, PATH_KERNELS, geometry)
        if fused is not None:
            return fused.fused_offset_paths(
                paths, knots, frame.normals, frame.stations, self.stations
            )
        point_offsets = interpolate_knots(knots, frame.stations, self.stations)
        return OffsetPoints.apply(paths, point_offsets, frame.normals)


class OffsetPoints(torch.autograd.Function):
    """``(paths [..., P, 2], offsets [..., N, P], normals [..., P, 2])`` to the offset paths
    ``paths + offsets normals`` ``[..., N, P, 2]`` (metres). The offsets' gradient is
    ``grad_x n_x + grad_y n_y``, which costs a fraction of autograd's product and sum over a
    last dimension of 2; the paths' and the normals' (data in the net) only where asked for."""

    @staticmethod
    def forward(ctx, paths: Tensor, offsets: Tensor, normals: Tensor) -> Tensor:
        # the offsets only for the normals' gradient, which the net never asks for
        ctx.save_for_backward(offsets if ctx.needs_input_grad[2] else None, normals)
        ctx.paths_shape, ctx.offsets_shape = paths.shape, offsets.shape
        return torch.addcmul(paths[..., None, :, :], offsets[..., None], normals[..., None, :, :])

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, Tensor | None, Tensor | None]:
        offsets, normals = ctx.saved_tensors
        wants_paths, wants_offsets, wants_normals = ctx.needs_input_grad
        spread = normals[..., None, :, :]
        grad_paths = grad_offsets = grad_normals = None
        if wants_paths:
            grad_paths = grad.sum_to_size(*ctx.paths_shape[:-2], 1, *ctx.paths_shape[-2:])
            grad_paths = grad_paths.squeeze(-3)
        if wants_offsets:
            grad_offsets = torch.addcmul(
                grad[..., 0] * spread[..., 0], grad[..., 1], spread[..., 1]
            )
            grad_offsets = grad_offsets.sum_to_size(ctx.offsets_shape)
        if wants_normals:
            grad_normals = (grad * offsets[..., None]).sum_to_size(spread.shape).squeeze(-3)
        return grad_paths, grad_offsets, grad_normals


def start_atanh(start: Tensor, bound: Tensor) -> Tensor:
    """``atanh`` of the measured offset over the bound, clipped to :data:`START_CLIP`."""
    return torch.atanh((start / bound).clamp(-START_CLIP, START_CLIP))


class LateralOffset(nn.Module):
    """Predicts, per goal and temporal mode, an :class:`OffsetProfile` and returns the offset
    paths Pure Pursuit tracks (module docstring).

    Its raw values are a linear layer on the profile MLP's last hidden layer
    (:class:`~ptnet.models.heads.temporal_profile.ProfileOutputs`): one per-goal MLP gives each
    mode's acceleration profile and offsets, as GoalNet's head gives its along- and cross-track
    offsets, at the cost of one more output layer rather than an MLP of its own. The layer
    starts at zero, so every mode first holds the actor's measured offset. The head's reserve
    profiles (:mod:`ptnet.models.heads.mlps`) get theirs from a layer on their own MLP's
    hidden layer (on the detached input), as their profiles do.

    Args:
        hidden_dim: size of the head's hidden layers.
        temporal_modes: N, the temporal modes per goal.
        stations, allowance, implementation: of the :class:`OffsetProfile`.
        reserve_modes: the reserve profiles per goal after them.
    """

    def __init__(
        self,
        hidden_dim: int,
        temporal_modes: int,
        stations: tuple[float, ...] = DEFAULT_STATIONS,
        allowance: float = 0.75,
        reserve_modes: int = 0,
        implementation: str = "auto",
    ):
        super().__init__()
        require_at_least("temporal_modes", temporal_modes, 1)
        require_at_least("reserve_modes", reserve_modes, 0)
        self.temporal_modes = temporal_modes
        self.profile = OffsetProfile(stations, allowance, implementation)
        self.out = zero_layer(hidden_dim, temporal_modes * self.profile.knots)
        self.reserve_out = None
        if reserve_modes:
            self.reserve_out = zero_layer(hidden_dim, reserve_modes * self.profile.knots)

    def forward(
        self,
        paths: Tensor,
        frame: GoalFrame,
        lane_width: Tensor,
        hidden: Tensor,
        reserve_hidden: Tensor | None,
    ) -> Tensor:
        """Offset paths ``[B, G, N, P, 2]`` of the goal paths ``[B, G, P, 2]`` (their
        ``frame`` and ``lane_width [B, G]``, metres) from the head's hidden layers (``hidden``,
        ``reserve_hidden [B, G, hidden_dim]``)."""
        raw = mode_values(self.out, self.reserve_out, hidden, reserve_hidden, self.profile.knots)
        return self.profile(paths, raw, lane_width, frame)


def lateral_offset(
    enabled: bool,
    hidden_dim: int,
    temporal_modes: int,
    stations: tuple[float, ...],
    allowance: float,
    fill_modes: int | None = None,
    implementation: str = "auto",
) -> LateralOffset | None:
    """The :class:`LateralOffset` of ``model.lateral_offset`` (None while not ``enabled``), one
    offset profile for each of the head's modes per goal
    (:func:`~ptnet.models.heads.mlps.profiles_per_goal` of ``temporal_modes`` and
    ``fill_modes``); ``implementation``: ``model.decoder.implementation``."""
    if not enabled:
        return None
    reserves = profiles_per_goal(temporal_modes, fill_modes) - temporal_modes
    return LateralOffset(
        hidden_dim, temporal_modes, tuple(stations), allowance, reserves, implementation
    )
