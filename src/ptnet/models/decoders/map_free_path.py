"""Learned map-free paths: a curvature profile per map-free goal and mode (beyond the paper).

Every actor has one map-free goal path (:func:`ptnet.data.goal_paths.map_free_path`): straight
behind the actor, ahead an arc from its current yaw rate, then straight. A car entering a
roundabout or turning out of a driveway is not on that arc. PTNet therefore predicts, per
map-free goal and mode, a curvature profile over arc length and Pure Pursuit tracks the path it
bends the map-free path into:

    kappa(s) = B tanh(atanh(kappa_0(s) / B) + r(s)),    s >= 0

with ``kappa_0`` the sample's map-free path's own discrete curvature (so ``r = 0`` gives back
today's arc path), ``r`` piecewise linear between knots at fixed ``stations`` (metres ahead of
the actor's projection; ``r(0) = 0``, so the path starts at the actor's current curvature, and
flat after the last knot) and ``B`` the family's ``max_curvature``. The heading is integrated
from the actor's point on: each segment of the path is turned by the summed curvature change
``(kappa - kappa_0) ds`` of the points before it and the points follow by cumulative sums, so
the points behind the actor are unchanged, the segment lengths kept (1 m) and the path is
differentiable in ``r``. ``kappa_0`` enters the atanh clipped to 0.99 B: a base path curving
more than that is pulled inside the bound.

On the CPU the bent paths come from a fused kernel (:mod:`ptnet.models.decoders.path_fused`,
with ``model.decoder.implementation``); the torch expressions here are its reference.

Feasibility is untouched: the Pure Pursuit guarantees hold for any path
(:mod:`ptnet.models.decoders.pure_pursuit`) and the decoder's own curvature limit and
acceleration bounds stay; ``B <= model.decoder.max_curvature`` keeps the family to paths the
tracker can follow.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.models.decoders.lateral_offset import interpolate_knots
from ptnet.models.decoders.pure_pursuit import PATH_KERNELS, check_implementation, fused_kernels
from ptnet.models.heads.mlps import mode_values, profiles_per_goal, zero_layer

DEFAULT_STATIONS = (0.0, 5.0, 10.0, 20.0, 35.0, 55.0, 80.0)
"""Knot stations (metres ahead of the actor): half a lookahead apart near the actor, where a
turn out of a driveway happens, wider later; 80 m is 6 s at 13 m/s."""

DEFAULT_MAX_CURVATURE = 0.2
"""1/m: a 5 m radius, a car's tightest turn, below the decoder's 0.3 1/m limit."""

BASE_CLIP = 0.99
"""The base path's curvature enters the atanh clipped to this fraction of the bound."""

TURN_LENGTH = 10.0
"""Metres: the first two reserve modes start turning left and right over the knots up to this
far ahead of the actor (:meth:`MapFreePath.turn_starts`), straight on beyond."""

TURN_RAW = 0.5
"""The raw curvature value of those knots: ``B tanh(0.5)``, 0.09 1/m at B = 0.2 (an 11 m
radius), a turn of about 65 degrees over the first 20 m from a straight base path."""

MIN_LENGTH = 1e-3
"""Metres; points whose adjacent segments are shorter on average have no curvature (padding)."""


def check_stations(stations: tuple[float, ...]) -> tuple[float, ...]:
    """``stations`` as floats; raises naming ``model.map_free_path.stations`` unless they start
    at 0 m, have >= 2 knots and increase."""
    stations = tuple(float(s) for s in stations)
    if len(stations) < 2 or stations[0] != 0.0:
        raise ValueError(
            f"model.map_free_path.stations must start at 0 m and have >= 2 knots, got {stations}"
        )
    if any(b <= a for a, b in zip(stations, stations[1:], strict=False)):
        raise ValueError(f"model.map_free_path.stations must increase, got {stations}")
    return stations


def check_max_curvature(max_curvature: float, decoder_max_curvature: float) -> float:
    """``max_curvature``; raises naming ``model.map_free_path.max_curvature`` unless
    ``0 < max_curvature <= decoder_max_curvature`` (1/m)."""
    if not (math.isfinite(max_curvature) and 0 < max_curvature <= decoder_max_curvature):
        raise ValueError(
            f"model.map_free_path.max_curvature must be in (0, {decoder_max_curvature}] 1/m "
            f"(model.decoder.max_curvature), got {max_curvature}"
        )
    return float(max_curvature)


def segment_deltas(paths: Tensor) -> tuple[Tensor, Tensor]:
    """The x and y components ``[..., P - 1]`` (metres) of the segments of ``paths [..., P, 2]``,
    each its own tensor: the geometry below works on them, not on interleaved pairs, whose
    elementwise operations and reductions over a last dimension of 2 cost several times more on
    the CPU."""
    return paths[..., 0].diff(dim=-1), paths[..., 1].diff(dim=-1)


def base_curvature(paths: Tensor) -> tuple[Tensor, Tensor]:
    """Discrete curvature ``[..., P - 2]`` (1/m, zero where the segments are degenerate) and
    mean adjacent segment length ``[..., P - 2]`` (metres) of the interior points of
    ``paths [..., P, 2]``."""
    return segment_curvature(*segment_deltas(paths))


def segment_curvature(dx: Tensor, dy: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`base_curvature` of the path with segments ``dx``, ``dy [..., P - 1]``
    (:func:`segment_deltas`): each interior point's turn (radians, left +) over the mean length
    of its two segments."""
    segment = torch.hypot(dx, dy)
    before_x, before_y, after_x, after_y = dx[..., :-1], dy[..., :-1], dx[..., 1:], dy[..., 1:]
    turn = torch.atan2(
        before_x * after_y - before_y * after_x, before_x * after_x + before_y * after_y
    )
    length = (segment[..., :-1] + segment[..., 1:]) / 2
    usable = length > MIN_LENGTH
    return torch.where(usable, turn / length.clamp(min=MIN_LENGTH), 0.0), length


class CurvatureProfile(nn.Module):
    """Curvature profiles over knots at fixed stations bending a path (module docstring); no
    parameters.

    Args:
        stations: knot stations in metres, increasing, the first 0 (where ``r = 0``); a profile
            has ``len(stations) - 1`` raw values.
        max_curvature: B, 1/m, at most ``decoder_max_curvature``.
        decoder_max_curvature: the decoder's curvature limit, 1/m.
        implementation: ``model.decoder.implementation``: the bent paths from the fused
            kernel (:mod:`ptnet.models.decoders.path_fused`; ``auto``: on the CPU, where the
            base paths and stations carry no gradient) or from the torch expressions below
            (``reference``).
    """

    def __init__(
        self,
        stations: tuple[float, ...] = DEFAULT_STATIONS,
        max_curvature: float = DEFAULT_MAX_CURVATURE,
        decoder_max_curvature: float = 0.3,
        implementation: str = "auto",
    ):
        super().__init__()
        self.implementation = check_implementation(implementation)
        stations = check_stations(stations)
        self.max_curvature = check_max_curvature(max_curvature, decoder_max_curvature)
        self.register_buffer("stations", torch.tensor(stations), persistent=False)

    @property
    def knots(self) -> int:
        """Raw values per profile (the knots after the first)."""
        return len(self.stations) - 1

    def _base_atanh(self, base: Tensor) -> Tensor:
        return torch.atanh((base / self.max_curvature).clamp(-BASE_CLIP, BASE_CLIP))

    def curvatures(self, paths: Tensor, raw: Tensor, stations: Tensor) -> Tensor:
        """Curvature ``[..., N, P - 2]`` (1/m) of the bent paths at the interior points of
        ``paths [..., P, 2]`` (point ``stations [..., P]``, metres) for ``raw [..., N, K]``."""
        base, _ = base_curvature(paths)
        return self._bent(base, raw, stations)[0]

    def _bent(self, base: Tensor, raw: Tensor, stations: Tensor) -> tuple[Tensor, Tensor]:
        """Bent curvature ``[..., N, P - 2]`` and its change from ``base [..., P - 2]``.

        By tanh's addition theorem, with ``c`` the clipped base over the bound and ``t``
        ``tanh r``: ``B tanh(atanh(c) + r) = B (c + t) / (1 + c t)``, so the change from the
        clipped base is ``B (1 - c^2) t / (1 + c t)``, with no atanh per point; the clip's own
        change (zero inside the clip) is added."""
        bound = self.max_curvature
        clipped = base.clamp(-BASE_CLIP * bound, BASE_CLIP * bound)
        slope = clipped / bound
        knots = torch.nn.functional.pad(raw, (1, 0))
        lift = torch.tanh(interpolate_knots(knots, stations[..., 1:-1], self.stations))
        gain = (bound * (1 - slope * slope))[..., None, :]
        change = gain * lift / (1 + slope[..., None, :] * lift) + (clipped - base)[..., None, :]
        return base[..., None, :] + change, change

    def raw_values(self, paths: Tensor, stations: Tensor, wanted: Tensor) -> Tensor:
        """Raw values ``[..., N, K]`` whose knots have the curvatures ``wanted [..., N, K]``
        (1/m, clipped inside the bound) on ``paths [..., P, 2]`` (``stations [..., P]``): the
        inverse of the profile at the knots after the first (at the nearest point)."""
        base, _ = base_curvature(paths)
        nearest = (stations[..., 1:-1, None] - self.stations[1:].to(stations.dtype)).abs()
        base_at_knots = base.gather(-1, nearest.argmin(-2))[..., None, :]
        inside = (wanted / self.max_curvature).clamp(-BASE_CLIP, BASE_CLIP)
        return torch.atanh(inside) - self._base_atanh(base_at_knots)

    def forward(self, paths: Tensor, raw: Tensor, stations: Tensor) -> Tensor:
        """Bent paths ``[..., N, P, 2]`` of ``paths [..., P, 2]`` (actor frame, metres; their
        points' ``stations [..., P]`` from the actor's projection) for ``raw [..., N, K]``."""
        if raw.shape[-1] != self.knots or raw.shape[:-2] != paths.shape[:-2]:
            raise ValueError(
                f"expected raw curvatures [..., N, {self.knots}] for paths "
                f"{tuple(paths.shape)}, got {tuple(raw.shape)}"
            )
        fused = fused_kernels(self.implementation, paths.device, PATH_KERNELS, (paths, stations))
        if fused is not None:
            return fused.fused_bent_paths(
                paths, raw, stations, self.stations, self.max_curvature, BASE_CLIP, MIN_LENGTH
            )
        dx, dy = segment_deltas(paths)
        base, length = segment_curvature(dx, dy)
        _, change = self._bent(base, raw, stations)
        turn = torch.cumsum(change * length[..., None, :], dim=-1)
        turn = torch.nn.functional.pad(turn, (1, 0))  # [..., N, P - 1], one per segment
        dx, dy = dx[..., None, :], dy[..., None, :]
        cos, sin = torch.cos(turn), torch.sin(turn)
        shift = torch.stack(
            [
                torch.cumsum(cos * dx - sin * dy - dx, dim=-1),
                torch.cumsum(sin * dx + cos * dy - dy, dim=-1),
            ],
            dim=-1,
        )
        return paths[..., None, :, :] + torch.nn.functional.pad(shift, (0, 0, 1, 0))


class MapFreePath(nn.Module):
    """Predicts, per map-free goal and mode, a :class:`CurvatureProfile` and puts the bent
    paths in the map-free goals' rows of the paths Pure Pursuit tracks (module docstring).

    Its raw values are a linear layer on the profile MLP's last hidden layer, as the lateral
    offsets' are (:class:`~ptnet.models.decoders.lateral_offset.LateralOffset`), starting at
    zero, so every temporal mode first tracks the sample's map-free path. The head's reserve
    profiles (:mod:`ptnet.models.heads.mlps`) get theirs from a layer on their own MLP's hidden
    layer (on the detached input), as their profiles do, so the paper's net keeps its
    gradients; its first two modes start turning left and right (:meth:`turn_starts`), the
    others straight, so that winner-takes-all training sees left, straight and right map-free
    futures from the first step.

    Args:
        hidden_dim: size of the head's hidden layers.
        temporal_modes: N, the temporal modes per goal.
        profile: the :class:`CurvatureProfile`.
        reserve_modes: the reserve profiles per goal after them.
    """

    def __init__(
        self,
        hidden_dim: int,
        temporal_modes: int,
        profile: CurvatureProfile,
        reserve_modes: int = 0,
    ):
        super().__init__()
        require_at_least("temporal_modes", temporal_modes, 1)
        require_at_least("reserve_modes", reserve_modes, 0)
        self.modes = temporal_modes + reserve_modes
        self.profile = profile
        self.out = zero_layer(hidden_dim, temporal_modes * profile.knots)
        self.reserve_out = None
        if reserve_modes:
            self.reserve_out = zero_layer(hidden_dim, reserve_modes * profile.knots)
            with torch.no_grad():
                self.reserve_out.bias.copy_(self.turn_starts(reserve_modes).flatten())

    def turn_starts(self, reserve_modes: int) -> Tensor:
        """``[R, K]`` the reserve modes' initial raw values: :data:`TURN_RAW` to the left
        (mode 0) and to the right (mode 1) at the knots within :data:`TURN_LENGTH` metres
        ahead, zero elsewhere and for the other modes."""
        starts = torch.zeros(reserve_modes, self.profile.knots)
        near = (self.profile.stations[1:] <= TURN_LENGTH).float()
        for mode, side in zip(range(reserve_modes), (1.0, -1.0), strict=False):
            starts[mode] = side * TURN_RAW * near
        return starts

    def forward(
        self,
        paths: Tensor,
        goal_paths: Tensor,
        map_free: Tensor,
        stations: Tensor,
        hidden: Tensor,
        reserve_hidden: Tensor | None,
    ) -> Tensor:
        """Per-mode paths ``[B, G, M, P, 2]``: ``paths`` (``[B, G, P, 2]`` or
        ``[B, G, M, P, 2]``, e.g. offset paths) with the rows of the ``map_free [B, G]`` goals
        replaced by their bent ``goal_paths [B, G, P, 2]`` (points' ``stations [B, G, P]``),
        from the head's hidden layers (``hidden``, ``reserve_hidden [B, G, hidden_dim]``)."""
        if paths.ndim == goal_paths.ndim:
            paths = paths[:, :, None].expand(-1, -1, self.modes, -1, -1)
        rows = map_free.nonzero(as_tuple=True)  # one search for the four lookups
        reserve_rows = None if reserve_hidden is None else reserve_hidden[rows]
        raw = mode_values(
            self.out, self.reserve_out, hidden[rows], reserve_rows, self.profile.knots
        )
        bent = self.profile(goal_paths[rows], raw, stations[rows])
        return paths.index_put(rows, bent.to(paths.dtype))


def map_free_path(
    enabled: bool,
    hidden_dim: int,
    temporal_modes: int,
    stations: tuple[float, ...],
    max_curvature: float,
    decoder_max_curvature: float,
    fill_modes: int | None = None,
    implementation: str = "auto",
) -> MapFreePath | None:
    """The :class:`MapFreePath` of ``model.map_free_path`` (None while not ``enabled``: the
    paper's fixed arc), one curvature profile for each of the head's modes per goal
    (:func:`~ptnet.models.heads.mlps.profiles_per_goal` of ``temporal_modes`` and
    ``fill_modes``); ``implementation``: ``model.decoder.implementation``."""
    if not enabled:
        return None
    profile = CurvatureProfile(
        tuple(stations), max_curvature, decoder_max_curvature, implementation
    )
    reserves = profiles_per_goal(temporal_modes, fill_modes) - temporal_modes
    return MapFreePath(hidden_dim, temporal_modes, profile, reserves)
