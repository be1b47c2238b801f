"""Differentiable Pure Pursuit path tracking: the PTNet decoder.
One job, one file (about 850 lines, a hundred of them this docstring): the reference rollout,
the checks of its inputs and the decoder module that runs it (or the fused rollout of the same
law) hold the guarantees this docstring derives, and a change to the law changes all three;
``conf/model/ptnet.yaml`` and every checkpoint name the decoder by this module's path.

PTNet predicts, per goal path, a longitudinal acceleration profile and executes it with a Pure
Pursuit path tracker. Every trajectory is therefore the rollout of a kinematic vehicle with
bounded curvature and bounded acceleration, i.e. physically feasible by construction, and the
rollout is differentiable in the accelerations and in the path points, so the model trains end to
end through it.

Two implementations of the same law (``implementation=``, see :data:`IMPLEMENTATIONS`): the
torch operations below, the reference, which runs on any device under autograd; and the fused
CPU rollout of :mod:`ptnet.models.decoders.pure_pursuit_fused`, compiled loops with a hand-derived
adjoint, about 6x faster (docs/performance.md). They agree to float64 rounding in outputs and
gradients (property-tested), and every guarantee below is tested on both.

The lookahead is the paper's fixed L (10 m), or, beyond the paper, adapts to the actor's speed:
``L = clip(lookahead_time v_0, min_lookahead, lookahead)`` from its initial speed ``v_0``, one
per rollout. A fixed 10 m lookahead cuts tight, slow turns: on the town's right turns the
decoder floor with fitted lateral offsets was 0.25 m with it and 0.15 m with ``clip(1 s v_0,
5 m, 10 m)`` (docs/samples.md, Decoder floor). The lookahead is data, like the path: nothing is
differentiated through it, and the guarantees below hold for any L > 0.

Lookahead floor: each sim step j tracks with ``L_j = max(L, MIN_LOOKAHEAD_STEPS t_hat_j)``, at
least twice its travel bound ``t_hat_j`` (below). Reason: linearised about a straight path, a
step of travel ``t`` maps the lateral error ``e`` and heading error ``psi`` by ``e' = e + t
psi``, ``psi' = psi - 2 t (e + L psi) / L^2``, with eigenvalues ``(1 - r) +- i r``, ``r = t /
L``, and ``|lambda|^2 = 1 - 2 r + 2 r^2``: unstable for ``r > 1`` on any path, an endless
straight one included (above 40 m/s at L = 4 m and ``sim_dt = 0.1``), and damped most per step
at ``r = 1/2`` (``|lambda|^2 = 1/2``), beyond which each step damps less and turns the error
further (45 degrees a step at 1/2, 90 at 1). The floor keeps ``r <= 1/2``; like L it is data
(the gradient holds it fixed), the same in both implementations, and every guarantee below
holds for it as for any L > 0. It is inactive while ``v_hat_j <= L / (2 sim_dt)``: below 50
m/s at the paper's 10 m, and, under ``clip(1 s v_0, 5 m, 10 m)``, below 5 v_0 (25 m/s from
under 5 m/s). The first rollout of a process on which it engages logs on how many lanes. On
tests/test_rollout_stability.py's grid (lookahead 2-20 m, 0-70 m/s, curvature up to the limit,
then straight) the positions past the path's end stay within 0.73 m of its extension (18.5 m
without the floor). Internal sub-steps would keep L, but guarantee 1 rests on one sim step per
output step (guarantee 3 shows what coarser steps cost) and their cost would grow with speed.

Frame and units: the actor frame (x forward, y left), the actor at the origin heading along +x.
Metres, seconds, radians, m/s, m/s^2; curvature in 1/m, positive = turning left.

Guarantees, checked by ``ptnet.metrics.feasibility.feasibility_violations`` on the rollout's
``(positions, headings)`` with the actor's current state (origin, heading 0) prepended, under its
default ``FeasibilityLimits`` (curvature 0.3 1/m, traversal acceleration [-12, 8] m/s^2,
centripetal acceleration 10 m/s^2), with ``max_curvature <= 0.3`` and ``accel_bounds`` inside
[-12, 8]:

1. With ``output_dt == sim_dt`` the "curvature", "traversal_accel_min" and "traversal_accel_max"
   columns are all False for any finite input: any paths (degenerate segments and all-zero
   padded paths included), any accelerations and any ``initial_speed >= 0``. In float32 this
   needs the rounding of the positions to stay below the margins, which holds while
   ``ulp(max |position|) / sim_dt**2 < accel_margin / 2`` (at ``sim_dt = 0.1`` and the default
   margins: positions within 2 km of the actor); float64 has no such condition.
2. With ``max_centripetal_accel`` given, at most 9 m/s^2, ``output_dt == sim_dt`` and the default
   ``sim_dt`` and ``accel_bounds``, the "centripetal_accel" column is False as well: with
   ``s0, s1`` two consecutive steps' mean speeds (each at most its bound ``v_hat``, below) and
   ``d`` the turn between them, the metric's value is at most ``2 sqrt(s0 s1) sin(d / 2) / dt
   <= min(K v_hat^2, a_c) sqrt(1 + a_max dt / v_hat)``, below 9.63 m/s^2 for ``a_c = 9`` (worst
   at v_hat = 5.5 m/s).
3. With ``output_dt = m * sim_dt``, ``m > 1``, and the default ``sim_dt``, ``accel_bounds`` and
   margins, the "curvature" column stays False whenever ``v_max * output_dt * K <= 2.5``, with
   ``v_max`` the largest speed reached (``initial_speed`` included) and
   ``K = max_curvature - curvature_margin``: the actor travels at most 2.5 / K per output step.
   Reason: by Schur's chord comparison a smooth curve of curvature <= K and length s <= pi / K
   has a chord at least that of the circular arc of radius 1 / K and length s, so its
   chord-based curvature is <= K up to ``v_max * output_dt * K = pi``. The sub-step polygon
   is not smooth: under full braking its heading change outruns its chord by up to 1.8%
   relative near pi, more than the 1.7% curvature margin, and by at most 1.2% up to 2.5 (the
   maximum found by an adversarial search over curvature sequences, accelerations and speeds
   for 2 <= m <= 40), which the margin covers. Beyond that, e.g. a loop followed by a straight
   within one output step, the chord can be far shorter than the arc and the column can be True.
   The traversal and centripetal columns are guaranteed only for ``output_dt == sim_dt``.

How the guarantees are kept (the known traps):

- The step: sim step j moves from speed ``v_j`` to ``v_{j+1} = max(v_j + e_j dt, 0)`` and
  travels ``t_j = (v_j + v_{j+1}) dt / 2``, at the mean of its two speeds (trapezoidal; a step
  at its starting speed lags an accelerating actor by ``a t dt / 2``: executing the ground
  truth's profile along its labelled path left 0.059 m of along-track error at 1 s that way,
  docs/samples.md, Decoder floor), and turns by ``d_j = t_j kappa_j``. The travel is bounded
  before the step's acceleration is known: ``t_j <= t_hat_j = v_hat_j dt`` with ``v_hat_j =
  v_j + half_step_gain`` and ``half_step_gain = (accel_bounds[1] - accel_margin) dt / 2``. With
  ``position_step="euler"`` (the paper's update) the step travels ``t_j = v_j dt``, so
  ``half_step_gain = 0``, ``t_hat_j = t_j`` and the metric's acceleration between steps j and
  j + 1 is ``e_j`` alone: the previous turn's factor below is dropped.
- Curvature: ``kappa = K * tanh(kappa_raw / K)`` never exceeds ``K``, and the metric's chord
  curvature ``2 sin(|t_j kappa_j| / 2) / t_j`` of one sim step is at most ``|kappa_j|``.
  ``curvature_margin`` keeps float32 rounding of headings and positions off the threshold.
- Traversal acceleration: between steps j and j + 1 (directions ``u_j``, ``u_{j+1}``, the turn
  ``d_j`` apart) the metric's second difference projected on the central velocity is
  ``(t_{j+1}^2 - t_j^2) / (dt^2 |t_j u_j + t_{j+1} u_{j+1}|)``, up to ``1 / cos(d_j / 2)`` times
  ``(t_{j+1} - t_j) / dt^2 = (e_j + e_{j+1}) / 2``. Each step's executed acceleration is
  therefore the commanded one clamped to ``accel_bounds`` shrunk by ``accel_margin`` and then
  scaled by ``cos(d_{j-1} / 2)`` (the turn before it) and by ``cos(t_hat_j kappa_j / 2)`` (a
  bound of the turn after it, which depends on the step's end speed).
- ``d`` is capped at :data:`MAX_HEADING_STEP` per sim step (through the same saturation, with
  the limit ``MAX_HEADING_STEP / t_hat_j``), which keeps ``cos(d / 2) >= cos(pi / 4)`` and the
  metric's central velocity well defined. The cap is inactive below ``MAX_HEADING_STEP /
  (sim_dt K) - half_step_gain`` (53 m/s at the defaults). The centripetal limit, where given,
  is ``max_centripetal_accel / v_hat_j^2``.

Stops: the speed is clamped at zero (a vehicle brakes to a standstill, it does not reverse),
and the clamp's gradient passes straight through (``d new_speed / d(speed + a dt) = 1`` also
while clamped). A plain clamp passes none, so a rollout that stopped too early, short of the
ground truth, could not learn to brake less (on the town's stop-and-go test actors, measured
with PTNet-1T seed 0, this cut the best-matching ATE at 3 / 4 s from 0.77 / 1.05 m to
0.71 / 0.96 m). Only gradients change; the forward pass, and so every guarantee, does not.
"""

from __future__ import annotations

import functools
import importlib
import logging
import math
from types import ModuleType
from typing import NamedTuple

import torch
from torch import Tensor, nn

MIN_SEGMENT_LENGTH = 1e-3
"""Path segments shorter than this (metres) are degenerate and never hold the target point."""

MAX_HEADING_STEP = math.pi / 2
"""Largest heading change (radians) in one sim step."""

MIN_LOOKAHEAD_STEPS = 2.0
"""A sim step's lookahead spans at least this many of its travel bounds ``t_hat``: the floor
``L_j = max(L, 2 t_hat_j)`` keeps ``t_j / L_j <= 1/2``, where the discrete tracking of a straight
path damps its error fastest per step (module docstring, Lookahead floor)."""

TANGENCY_TOLERANCE = 1e-6
"""A segment whose line passes within ``lookahead * (1 - TANGENCY_TOLERANCE / 2)`` .. lookahead
of the actor only grazes the lookahead circle and is not intersected (keeps gradients bounded)."""

DEFAULT_CURVATURE_MARGIN = 5e-3
"""1/m subtracted from ``max_curvature`` (1.7% of 0.3 1/m): float32 rounding of the metric's
chord curvature stays below 1% relative for trajectories within 2 km (steps >= 0.05 m), and the
rest covers the sub-step polygon of coarse outputs (guarantee 3 of the module docstring)."""

DEFAULT_ACCEL_MARGIN = 0.05
"""m/s^2 by which ``accel_bounds`` are shrunk: float32 rounding of the metric's second
differences is about ``ulp(|position|) / sim_dt**2`` (0.025 m/s^2 at 2 km and 0.1 s)."""

DEFAULT_SEARCH_WINDOW = 16
"""Segments searched per sim step: 16 m at 1 m spacing, four times the 4 m travelled per 0.1 s
step at 40 m/s."""

_SPEED_EPS = 1e-6
_DT_TOLERANCE = 1e-6

POSITION_STEPS = ("trapezoid", "euler")
"""How a sim step moves the actor: ``trapezoid`` at the mean of the step's start and end speed
(the default), ``euler`` at its start speed (the paper's update equations)."""

IMPLEMENTATIONS = ("auto", "fused", "reference")


def end_speed_weight(position_step: str) -> float:
    """The end speed's share in a sim step's travel, ``t = (v + w (v' - v)) dt``: 0.5 for
    ``trapezoid`` (the mean speed), 0 for ``euler`` (the start speed).

    Raises:
        ValueError: ``position_step`` is not one of :data:`POSITION_STEPS`.
    """
    if position_step not in POSITION_STEPS:
        raise ValueError(
            f"model.decoder.position_step must be one of {', '.join(POSITION_STEPS)}, got "
            f"{position_step!r}"
        )
    return 0.5 if position_step == "trapezoid" else 0.0


"""Rollout implementations: ``fused`` (numba loops with a hand-written adjoint, CPU tensors;
:mod:`ptnet.models.decoders.pure_pursuit_fused`), ``reference`` (the torch operations below,
any device, autograd), ``auto`` (fused on the CPU where numba imports, else reference)."""

log = logging.getLogger(__name__)

_floor_logged = False
"""Whether this process has logged the lookahead floor engaging (:func:`_log_lookahead_floor`)."""


class RolloutResult(NamedTuple):
    """A Pure Pursuit rollout at the output steps ``t = output_dt, 2 output_dt, ..., T output_dt``.

    Attributes:
        positions: ``[..., T, 2]`` metres, actor frame.
        headings: ``[..., T]`` radians, counter-clockwise from +x, not wrapped.
        speeds: ``[..., T]`` m/s, >= 0.
        accelerations: ``[..., T]`` executed longitudinal acceleration (after the bounds, the
            turn scaling and the stop at zero speed), m/s^2, mean over the output step's sim steps.
        curvatures: ``[..., T]`` executed curvature, 1/m, mean over the output step's sim steps.
    """

    positions: Tensor
    headings: Tensor
    speeds: Tensor
    accelerations: Tensor
    curvatures: Tensor


def _substeps(output_dt: float, sim_dt: float) -> int:
    """Number of sim steps per output step; raises ValueError unless it is a positive integer."""
    if not (sim_dt > 0 and output_dt > 0):
        raise ValueError(f"sim_dt and output_dt must be > 0, got {sim_dt=} and {output_dt=}")
    ratio = round(output_dt / sim_dt)
    if ratio < 1 or abs(ratio * sim_dt - output_dt) > _DT_TOLERANCE:
        raise ValueError(
            f"output_dt ({output_dt}) must be an integer multiple of sim_dt ({sim_dt}) within "
            f"{_DT_TOLERANCE}"
        )
    return ratio


def check_implementation(implementation: str, setting: str = "model.decoder.implementation") -> str:
    """``implementation``; raises naming ``setting`` unless it is one of
    :data:`IMPLEMENTATIONS`."""
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(
            f"{setting} must be one of {', '.join(IMPLEMENTATIONS)}, got {implementation!r}"
        )
    return implementation


PATH_KERNELS = "ptnet.models.decoders.path_fused"
"""The path layers' fused kernels' module (the lateral offsets and the map-free bend)."""


@functools.cache
def _fused_module(module: str) -> ModuleType | None:
    """The fused kernels' module ``module`` (dotted), or None (logged once) where numba is
    missing."""
    try:
        return importlib.import_module(module)
    except ImportError as error:
        log.warning("fused kernels %s unavailable (%s): using the torch reference", module, error)
        return None


def fused_kernels(
    implementation: str,
    device: torch.device,
    module: str = "ptnet.models.decoders.pure_pursuit_fused",
    data: tuple[Tensor, ...] = (),
    setting: str = "model.decoder.implementation",
) -> ModuleType | None:
    """The fused kernels' module ``module`` (the rollout's,
    :mod:`ptnet.models.decoders.path_fused` for the path layers or
    :mod:`ptnet.models.encoders.attention_fused` for the scene encoder's attention) when
    ``implementation`` (the config's ``setting``, one of :data:`IMPLEMENTATIONS`) asks for it
    on ``device``, else None (the torch reference). ``data``: inputs the kernels do not
    differentiate; where one needs a gradient, ``auto`` takes the reference too (``fused``
    gets the kernels, which refuse it)."""
    check_implementation(implementation, setting)
    elsewhere = device.type != "cpu" or any(tensor.requires_grad for tensor in data)
    if implementation == "reference" or (implementation == "auto" and elsewhere):
        return None
    if device.type != "cpu":
        raise ValueError(
            f"the fused kernels run on CPU tensors, got {device}: use {setting}=auto or reference"
        )
    fused = _fused_module(module)
    if fused is None and implementation == "fused":
        raise ImportError(
            f"{setting}=fused needs numba (pip install numba); implementation=auto falls back "
            "to the torch reference"
        )
    return fused


def _check_config(
    lookahead: float,
    lookahead_time: float | None,
    min_lookahead: float | None,
    max_curvature: float,
    max_centripetal_accel: float | None,
    accel_bounds: tuple[float, float],
    curvature_margin: float,
    accel_margin: float,
    search_window: int,
    implementation: str = "auto",
    position_step: str = "trapezoid",
) -> None:
    end_speed_weight(position_step)
    check_implementation(implementation)
    if not 0 < lookahead < math.inf:
        raise ValueError(
            f"model.decoder.lookahead must be a finite distance > 0 m, got {lookahead}"
        )
    if (lookahead_time is None) != (min_lookahead is None):
        raise ValueError(
            "lookahead_time and min_lookahead go together (a speed-adaptive lookahead) or are "
            f"both None (a fixed one), got {lookahead_time=} and {min_lookahead=}"
        )
    if lookahead_time is not None and not lookahead_time > 0:
        raise ValueError(f"model.decoder.lookahead_time must be > 0 s, got {lookahead_time}")
    if min_lookahead is not None and not 0 < min_lookahead <= lookahead:
        raise ValueError(
            "need 0 < model.decoder.min_lookahead <= model.decoder.lookahead, got "
            f"{min_lookahead=} and {lookahead=}"
        )
    if not 0 <= curvature_margin < max_curvature:
        raise ValueError(
            f"need 0 <= curvature_margin < max_curvature, got {curvature_margin=} and "
            f"{max_curvature=}"
        )
    if max_centripetal_accel is not None and not max_centripetal_accel > 0:
        raise ValueError(f"max_centripetal_accel must be > 0 m/s^2, got {max_centripetal_accel}")
    if accel_margin < 0:
        raise ValueError(f"accel_margin must be >= 0 m/s^2, got {accel_margin}")
    low, high = accel_bounds
    if not low + accel_margin <= 0 <= high - accel_margin:
        raise ValueError(
            f"accel_bounds shrunk by accel_margin must contain 0, got {accel_bounds=} and "
            f"{accel_margin=}"
        )
    if search_window < 2:
        raise ValueError(
            f"search_window must be >= 2 (to move on in the fallback), got {search_window}"
        )


def _segment_table(paths: Tensor) -> Tensor:
    """``[M, P, 2]`` polylines to ``[M * (P - 1), 7]`` segment rows: start x, start y, dx, dy,
    squared length, end x and end y, metres."""
    start = paths[:, :-1]
    delta = paths[:, 1:] - start
    sq_len = (delta * delta).sum(-1, keepdim=True)
    return torch.cat([start, delta, sq_len, paths[:, 1:]], dim=-1).reshape(-1, 7)


def _ray_segments(table: Tensor, num_segments: int) -> Tensor:
    """``[M_p]`` index of each path's last segment at least :data:`MIN_SEGMENT_LENGTH` long
    (its ray segment, see :func:`_target_point`), -1 for a path without one; ``table`` is
    ``[M_p * S, 7]`` from :func:`_segment_table`."""
    long_enough = table[:, 4].reshape(-1, num_segments) > MIN_SEGMENT_LENGTH**2
    last = num_segments - 1 - long_enough.flip(-1).long().argmax(-1)
    return torch.where(long_enough.any(-1), last, -1)


def _target_point(
    table: Tensor,
    row: Tensor,
    ray: Tensor,
    segment: Tensor,
    offsets: Tensor,
    num_segments: int,
    x: Tensor,
    y: Tensor,
    lookahead: Tensor,
) -> tuple[Tensor, Tensor, Tensor]:
    """Target point of every actor and the segment it lies on.

    Searches segments ``segment + offsets`` (clipped to the last segment) for the first exit of
    the path from the circle of radius ``lookahead`` around ``(x, y)``, with segment ``ray``
    (the path's last non-degenerate one) extended beyond its end point as a ray: past the
    path's end the target is the circle's exit from that straight extension. Without an exit,
    falls back to the end point of the window's segment whose squared distance from the actor
    is closest to ``lookahead**2`` (the nearest point when the path is farther than the
    lookahead), the first one of equal distances. The distance is that of the end point itself,
    so coincident points (a zero-length segment after the segment that ends there) tie exactly
    and the earlier segment wins, whatever the rounding of the actor's position.

    Args:
        table: ``[M_p * S, 7]`` segment rows from :func:`_segment_table`.
        row: ``[M]`` row of each actor's segment 0 in ``table``.
        ray: ``[M]`` each actor's ray segment (from :func:`_ray_segments`; -1 for none).
        segment: ``[M]`` segment of the previous target (search start).
        offsets: ``[W]`` segment offsets searched.
        num_segments: S, segments per path.
        x, y: ``[M]`` actor position, metres.
        lookahead: ``[M]`` circle radius, metres.

    Returns:
        target x, target y (``[M]``, metres) and the target's segment ``[M]``.
    """
    sq_lookahead = lookahead * lookahead
    sq_window = sq_lookahead[:, None]
    index = (segment[:, None] + offsets).clamp(max=num_segments - 1)
    # The search only picks a segment: it runs without autograd, and the exit point is then
    # recomputed, differentiably, on the chosen segment alone (same operations, same values).
    with torch.no_grad():
        seg = table.index_select(0, (row[:, None] + index).reshape(-1)).view(*index.shape, 7)
        start_x, start_y, delta_x, delta_y, sq_len, end_x, end_y = seg.unbind(-1)
        rel_x = start_x - x[:, None]
        rel_y = start_y - y[:, None]
        half_b = rel_x * delta_x + rel_y * delta_y
        disc = half_b * half_b - sq_len * (rel_x * rel_x + rel_y * rel_y - sq_window)
        usable = (sq_len > MIN_SEGMENT_LENGTH**2) & (disc > TANGENCY_TOLERANCE * sq_len * sq_window)
        exit_s = (torch.sqrt(torch.where(usable, disc, 1.0)) - half_b) / torch.where(
            usable, sq_len, 1.0
        )
        valid = usable & (exit_s >= 0) & ((exit_s <= 1) | (index == ray[:, None]))
        # One argmin picks the first exit (keys -W .. -1 for exits, in window order) or,
        # without one, the fallback (keys = misses >= 0).
        end_x = end_x - x[:, None]
        end_y = end_y - y[:, None]
        miss = (end_x * end_x + end_y * end_y - sq_window).abs()
        key = torch.where(valid, offsets - float(len(offsets)), miss)
        column = key.argmin(-1, keepdim=True)
        found = valid.gather(1, column).squeeze(1)
        chosen_index = index.gather(1, column).squeeze(1)

    chosen = table.index_select(0, row + chosen_index)
    start_x, start_y, delta_x, delta_y, sq_len = chosen[:, :5].unbind(-1)
    rel_x = start_x - x
    rel_y = start_y - y
    half_b = rel_x * delta_x + rel_y * delta_y
    disc = half_b * half_b - sq_len * (rel_x * rel_x + rel_y * rel_y - sq_lookahead)
    exit_s = (torch.sqrt(torch.where(found, disc, 1.0)) - half_b) / torch.where(found, sq_len, 1.0)
    fraction = torch.where(found, exit_s, 1.0)
    target_x = start_x + fraction * delta_x
    target_y = start_y + fraction * delta_y
    return target_x, target_y, chosen_index


def pure_pursuit_rollout(
    paths: Tensor,
    accelerations: Tensor,
    initial_speed: Tensor,
    *,
    output_dt: float,
    sim_dt: float = 0.1,
    lookahead: float = 10.0,
    lookahead_time: float | None = None,
    min_lookahead: float | None = None,
    max_curvature: float = 0.3,
    max_centripetal_accel: float | None = None,
    accel_bounds: tuple[float, float] = (-8.0, 8.0),
    curvature_margin: float = DEFAULT_CURVATURE_MARGIN,
    accel_margin: float = DEFAULT_ACCEL_MARGIN,
    search_window: int = DEFAULT_SEARCH_WINDOW,
    implementation: str = "auto",
    position_step: str = "trapezoid",
) -> RolloutResult:
    """Execute acceleration profiles along goal paths with a differentiable Pure Pursuit tracker.

    The actor starts at the origin heading along +x at ``initial_speed``. Its lookahead L is
    ``lookahead``, or, with ``lookahead_time``, ``clip(lookahead_time v_0, min_lookahead,
    lookahead)`` from its initial speed ``v_0``, held over the rollout (data: the rollout is not
    differentiated through it). Each sim step:

    1. Target point: the first exit, at or after the previous target's segment (segment 0 at the
       start), of the path from the circle of radius ``L_j = max(L, MIN_LOOKAHEAD_STEPS v_hat
       sim_dt)`` (the lookahead floor, module docstring; ``v_hat`` in step 2) around the actor,
       interpolated on its segment. The first step searches the whole path, later ones the
       ``search_window`` segments from the previous target's segment. The path's last segment
       of at least :data:`MIN_SEGMENT_LENGTH` extends beyond its end point as a ray: past the
       path's end (its end point inside the circle, or the path wholly behind the actor) the
       target is the circle's exit from that straight extension, L_j ahead on it. Fallback when
       none exits there (path or ray farther than L_j, target beyond the window): the end point
       of the window's segment whose squared distance from the actor is closest to L_j^2, i.e.
       the nearest window point. Shorter segments never hold the target, so all-zero padded
       paths (no ray) steer to the origin; outputs and gradients stay finite for them.
    2. Curvature ``kappa_raw = 2 y_g / L_j^2`` (y_g the target's lateral coordinate in the
       vehicle frame), saturated as ``kappa = K_t tanh(kappa_raw / K_t)`` with
       ``K_t = min(max_curvature - curvature_margin, max_centripetal_accel / v_hat^2,
       MAX_HEADING_STEP / (v_hat sim_dt))`` (the centripetal term only when given:
       "ptnet_plus"), ``v_hat = v + (accel_bounds[1] - accel_margin) sim_dt / 2`` the most
       the step's mean speed can be.
    3. Executed acceleration: the commanded one clamped to ``accel_bounds`` shrunk by
       ``accel_margin``, times ``cos(v_hat sim_dt kappa / 2)`` and ``cos(d_prev / 2)``, with
       ``d_prev`` the previous step's turn (0 at the first step).
    4. Trapezoidal update from the state at the start of the step: ``v' = max(v + a dt, 0)``
       (vehicles stop and never reverse), travel ``t = (v + v') dt / 2``, ``x += cos(h) t``,
       ``y += sin(h) t``, ``h += t kappa``.

    Guarantees: see the module docstring (zero curvature and traversal-acceleration violations
    for ``output_dt == sim_dt``, zero centripetal violations as well with
    ``max_centripetal_accel <= 9``, and the condition ``v_max * output_dt * K <= 2.5`` for the
    curvature of coarser outputs).

    Args:
        paths: ``[..., P, 2]`` goal-path polylines in the actor frame, metres, P >= 2.
        accelerations: ``[..., T]`` commanded acceleration per output step, m/s^2, held over its
            sim steps.
        initial_speed: ``[...]`` m/s, >= 0.
        output_dt: seconds per output step, an integer multiple of ``sim_dt`` (within 1e-6).
        sim_dt: seconds per simulation step.
        lookahead: Pure Pursuit lookahead distance L, metres (the largest one with
            ``lookahead_time``).
        lookahead_time: seconds of the initial speed the lookahead reaches ahead, or None
            for the fixed ``lookahead`` (the paper's).
        min_lookahead: metres, the shortest lookahead with ``lookahead_time`` (None without).
        max_curvature: curvature limit, 1/m.
        max_centripetal_accel: optional centripetal acceleration limit, m/s^2.
        accel_bounds: (min, max) commanded acceleration, m/s^2.
        curvature_margin: 1/m subtracted from ``max_curvature`` against float rounding.
        accel_margin: m/s^2 by which ``accel_bounds`` are shrunk against float rounding.
        search_window: segments searched for the target per sim step after the first.
        implementation: one of :data:`IMPLEMENTATIONS`; ``fused`` and ``reference`` give the
            same outputs and gradients (to float64 rounding; tested).
        position_step: one of :data:`POSITION_STEPS`: ``trapezoid`` (step 4 above) or
            ``euler``, the paper's ``x += cos(h) v dt``, ``h += v dt kappa``, with the speed
            bound ``v_hat = v`` and no ``cos(d_prev / 2)`` factor.

    The leading dimensions of the three inputs are broadcast together (to ``[...]``); paths
    shared by several rows (e.g. over temporal modes) are not copied.

    Returns:
        :class:`RolloutResult` with ``[..., T, 2]`` positions and ``[..., T]`` headings, speeds,
        executed accelerations and curvatures at ``t = output_dt, ..., T output_dt``.

    Raises:
        ValueError: on bad shapes, non-floating inputs, a negative initial speed, an
            ``output_dt`` that is not a multiple of ``sim_dt`` or an invalid configuration.
    """
    substeps = _substeps(output_dt, sim_dt)
    _check_config(
        lookahead,
        lookahead_time,
        min_lookahead,
        max_curvature,
        max_centripetal_accel,
        accel_bounds,
        curvature_margin,
        accel_margin,
        search_window,
        implementation,
        position_step,
    )
    batch = _check_inputs(paths, accelerations, initial_speed)
    dtype = torch.promote_types(
        torch.promote_types(paths.dtype, accelerations.dtype), initial_speed.dtype
    )
    low, high = accel_bounds
    flat_paths, rows, commands, speed = _lanes(
        paths.to(dtype),
        accelerations.to(dtype).clamp(low + accel_margin, high - accel_margin),
        initial_speed.to(dtype),
        batch,
    )
    curvature_limit = max_curvature - curvature_margin
    weight = end_speed_weight(position_step)
    half_step_gain = weight * (high - accel_margin) * sim_dt  # the step's speed bound, less v
    lookaheads = lane_lookaheads(speed, lookahead, lookahead_time, min_lookahead)
    fused = fused_kernels(implementation, paths.device)
    if fused is not None:
        law = _fused_law(
            fused,
            substeps,
            search_window,
            sim_dt,
            curvature_limit,
            max_centripetal_accel,
            half_step_gain,
            weight,
        )
        columns = fused.fused_rollout(flat_paths, commands, speed, rows, lookaheads, law)
    else:
        columns = _reference_columns(
            flat_paths,
            rows,
            commands,
            speed,
            substeps=substeps,
            sim_dt=sim_dt,
            lookahead=lookaheads,
            curvature_limit=curvature_limit,
            max_centripetal_accel=max_centripetal_accel,
            half_step_gain=half_step_gain,
            end_speed_weight=weight,
            search_window=search_window,
        )
    _log_lookahead_floor(speed, columns[2], lookaheads.to(columns[2]), half_step_gain, sim_dt)
    num_steps = accelerations.shape[-1]
    positions, headings, speeds, accels, curvatures = (
        column.reshape(*batch, num_steps, *column.shape[2:]) for column in columns
    )
    return RolloutResult(
        positions=positions,
        headings=headings,
        speeds=speeds,
        accelerations=accels,
        curvatures=curvatures,
    )


def _check_inputs(paths: Tensor, accelerations: Tensor, initial_speed: Tensor) -> torch.Size:
    """The broadcast leading shape ``[...]`` of the rollout inputs (paths ``[..., P, 2]``,
    accelerations ``[..., T]``, initial speed ``[...]``); raises ValueError on bad shapes,
    non-floating inputs or a negative initial speed."""
    if paths.ndim < 2 or paths.shape[-1] != 2 or paths.shape[-2] < 2:
        raise ValueError(f"paths must be [..., P, 2] with P >= 2, got {tuple(paths.shape)}")
    if accelerations.ndim < 1 or accelerations.shape[-1] < 1:
        raise ValueError(f"accelerations must be [..., T] with T >= 1, got {accelerations.shape}")
    tensors = (paths, accelerations, initial_speed)
    if not all(t.is_floating_point() for t in tensors):
        raise ValueError("paths, accelerations and initial_speed must be floating point")
    try:
        batch = torch.broadcast_shapes(
            paths.shape[:-2], accelerations.shape[:-1], initial_speed.shape
        )
    except RuntimeError as error:
        raise ValueError(
            f"leading dimensions do not broadcast: paths {tuple(paths.shape)}, accelerations "
            f"{tuple(accelerations.shape)}, initial_speed {tuple(initial_speed.shape)}"
        ) from error
    if bool((initial_speed < 0).any()):
        raise ValueError("initial_speed must be >= 0 m/s")
    return batch


def _lanes(
    paths: Tensor, commands: Tensor, initial_speed: Tensor, batch: torch.Size
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The rollout as R = prod(``batch``) independent lanes: the distinct paths ``[M, P, 2]``
    (not copied where shared), each lane's path row ``[R]``, its commands ``[R, T]`` (m/s^2)
    and initial speed ``[R]`` (m/s)."""
    num_points = paths.shape[-2]
    num_steps = commands.shape[-1]
    flat_paths = paths.reshape(-1, num_points, 2)
    path_rows = torch.arange(flat_paths.shape[0], device=paths.device).reshape(paths.shape[:-2])
    rows = path_rows.expand(batch).reshape(-1)
    commands = commands.expand(*batch, num_steps).reshape(-1, num_steps)
    speed = initial_speed.expand(batch).reshape(-1)
    return flat_paths, rows, commands, speed


def lane_lookaheads(
    speed: Tensor, lookahead: float, lookahead_time: float | None, min_lookahead: float | None
) -> Tensor:
    """``[R]`` lookahead of each lane (metres) from its initial ``speed [R]`` (m/s, detached):
    ``lookahead``, or ``clip(lookahead_time speed, min_lookahead, lookahead)``."""
    if lookahead_time is None or min_lookahead is None:
        return torch.full_like(speed, lookahead).detach()
    return (speed.detach() * lookahead_time).clamp(min_lookahead, lookahead)


def _log_lookahead_floor(
    initial_speed: Tensor, speeds: Tensor, lookaheads: Tensor, half_step_gain: float, sim_dt: float
) -> None:
    """Logs, once per process, the first rollout whose lookahead floor engaged, with on how many
    of its lanes: those whose speed (``initial_speed [R]`` or ``speeds [R, T]``, m/s) reached
    ``lookaheads [R] / (MIN_LOOKAHEAD_STEPS sim_dt) - half_step_gain``. Checks nothing after."""
    global _floor_logged
    if _floor_logged:
        return
    peak = torch.maximum(initial_speed, speeds.amax(-1)).detach()
    engaged = (peak + half_step_gain) * sim_dt * MIN_LOOKAHEAD_STEPS > lookaheads
    if not bool(engaged.any()):
        return
    _floor_logged = True
    log.info(
        "Pure Pursuit lookahead floor engaged on %d of %d rollout lanes (lookaheads %.3g-%.3g "
        "m, up to %.1f m/s): a sim step's lookahead is at least %g times its travel, which "
        "keeps the tracking stable (ptnet.models.decoders.pure_pursuit, Lookahead floor); "
        "logged once per process",
        int(engaged.sum()),
        engaged.numel(),
        float(lookaheads[engaged].min()),
        float(lookaheads[engaged].max()),
        float(peak[engaged].max()),
        MIN_LOOKAHEAD_STEPS,
    )


def _fused_law(
    fused: ModuleType,
    substeps: int,
    search_window: int,
    sim_dt: float,
    curvature_limit: float,
    max_centripetal_accel: float | None,
    half_step_gain: float,
    end_speed_weight: float,
) -> tuple:
    """The fused kernels' :class:`~ptnet.models.decoders.pure_pursuit_fused.Law` of this
    configuration (seconds, metres, 1/m, m/s^2; see :func:`pure_pursuit_rollout`)."""
    return fused.Law(
        substeps=substeps,
        window=search_window,
        sim_dt=float(sim_dt),
        curvature_limit=float(curvature_limit),
        max_centripetal=0.0 if max_centripetal_accel is None else float(max_centripetal_accel),
        half_step_gain=float(half_step_gain),
        end_speed_weight=float(end_speed_weight),
        min_segment_sq=MIN_SEGMENT_LENGTH**2,
        tangency=TANGENCY_TOLERANCE,
        max_heading_step=MAX_HEADING_STEP,
        min_lookahead_steps=MIN_LOOKAHEAD_STEPS,
        speed_eps=_SPEED_EPS,
    )


def _reference_columns(
    flat_paths: Tensor,
    rows: Tensor,
    commands: Tensor,
    speed: Tensor,
    *,
    substeps: int,
    sim_dt: float,
    lookahead: Tensor,
    curvature_limit: float,
    max_centripetal_accel: float | None,
    half_step_gain: float,
    end_speed_weight: float,
    search_window: int,
) -> tuple[Tensor, ...]:
    """The rollout in torch operations (autograd differentiates it): lane ``r`` of ``R``
    executes ``commands [R, T]`` (clamped) from ``speed [R]`` along ``flat_paths[rows[r]]``
    (``[M, P, 2]``) with lookahead ``lookahead[r]`` (metres); ``half_step_gain`` (m/s) is half
    the speed a sim step can add and ``end_speed_weight`` the end speed's share in its travel
    (both 0 for the Euler step). Returns the positions ``[R, T, 2]`` and the heading, speed,
    executed acceleration and curvature, each ``[R, T]`` (the fused kernels' layout)."""
    num_segments = flat_paths.shape[1] - 1
    table = _segment_table(flat_paths)
    row = rows * num_segments
    ray = _ray_segments(table.detach(), num_segments)[rows]
    size = speed.shape[0]
    x = torch.zeros(size, dtype=speed.dtype, device=speed.device)
    y = torch.zeros_like(x)
    heading = torch.zeros_like(x)
    previous_turn = torch.zeros_like(x)
    segment = torch.zeros(size, dtype=torch.long, device=speed.device)
    full_offsets = torch.arange(num_segments, device=speed.device)
    window_offsets = full_offsets[:search_window]
    step_commands = commands.unbind(-1)

    outputs: list[tuple[Tensor, ...]] = []
    accel_sum = curvature_sum = torch.zeros_like(x)
    for step in range(len(step_commands) * substeps):
        offsets = full_offsets if step == 0 else window_offsets
        speed_bound = speed + half_step_gain
        travel_bound = speed_bound * sim_dt
        step_lookahead = torch.maximum(lookahead, MIN_LOOKAHEAD_STEPS * travel_bound.detach())
        target_x, target_y, segment = _target_point(
            table, row, ray, segment, offsets, num_segments, x, y, step_lookahead
        )
        cos_h, sin_h = torch.cos(heading), torch.sin(heading)
        lateral = cos_h * (target_y - y) - sin_h * (target_x - x)
        limit = (MAX_HEADING_STEP / travel_bound.clamp(min=_SPEED_EPS)).clamp(max=curvature_limit)
        if max_centripetal_accel is not None:
            limit = torch.minimum(
                limit, max_centripetal_accel / (speed_bound * speed_bound).clamp(min=_SPEED_EPS)
            )
        curvature = limit * torch.tanh(2 * lateral / (step_lookahead * step_lookahead * limit))
        accel = step_commands[step // substeps] * torch.cos(0.5 * travel_bound * curvature)
        if end_speed_weight > 0:
            accel = accel * torch.cos(0.5 * previous_turn)
        raw_speed = speed + accel * sim_dt  # the clamp's gradient passes straight through
        new_speed = raw_speed + (raw_speed.clamp(min=0) - raw_speed).detach()
        travel = (speed + end_speed_weight * (new_speed - speed)) * sim_dt
        previous_turn = travel * curvature

        x = x + cos_h * travel
        y = y + sin_h * travel
        heading = heading + previous_turn
        accel_sum = accel_sum + (new_speed - speed) / sim_dt
        curvature_sum = curvature_sum + curvature
        speed = new_speed
        if (step + 1) % substeps == 0:
            outputs.append((x, y, heading, speed, accel_sum / substeps, curvature_sum / substeps))
            accel_sum = curvature_sum = torch.zeros_like(x)
    xs, ys, *columns = (torch.stack(column, dim=-1) for column in zip(*outputs, strict=True))
    return torch.stack([xs, ys], dim=-1), *columns


class PurePursuitDecoder(nn.Module):
    """PTNet decoder: executes ``N`` acceleration profiles per goal path with Pure Pursuit.

    Holds the keyword configuration of :func:`pure_pursuit_rollout` (see there for units and
    the guarantees, and :data:`IMPLEMENTATIONS` for ``implementation``) and has no parameters.
    """

    def __init__(
        self,
        *,
        output_dt: float,
        sim_dt: float = 0.1,
        lookahead: float = 10.0,
        lookahead_time: float | None = None,
        min_lookahead: float | None = None,
        max_curvature: float = 0.3,
        max_centripetal_accel: float | None = None,
        accel_bounds: tuple[float, float] = (-8.0, 8.0),
        curvature_margin: float = DEFAULT_CURVATURE_MARGIN,
        accel_margin: float = DEFAULT_ACCEL_MARGIN,
        search_window: int = DEFAULT_SEARCH_WINDOW,
        implementation: str = "auto",
        position_step: str = "trapezoid",
    ) -> None:
        super().__init__()
        _substeps(output_dt, sim_dt)
        _check_config(
            lookahead,
            lookahead_time,
            min_lookahead,
            max_curvature,
            max_centripetal_accel,
            accel_bounds,
            curvature_margin,
            accel_margin,
            search_window,
            implementation,
            position_step,
        )
        self.output_dt = output_dt
        self.sim_dt = sim_dt
        self.lookahead = lookahead
        self.lookahead_time = lookahead_time
        self.min_lookahead = min_lookahead
        self.max_curvature = max_curvature
        self.max_centripetal_accel = max_centripetal_accel
        self.accel_bounds = (float(accel_bounds[0]), float(accel_bounds[1]))
        self.curvature_margin = curvature_margin
        self.accel_margin = accel_margin
        self.search_window = search_window
        self.implementation = implementation
        self.position_step = position_step

    def forward(self, paths: Tensor, accelerations: Tensor, initial_speed: Tensor) -> RolloutResult:
        """Roll out every temporal mode of every goal path.

        Args:
            paths: ``[B, G, P, 2]`` goal paths in the actor frame, metres, shared by a goal's
                modes, or ``[B, G, N, P, 2]``, one path per mode (e.g. lateral offset paths).
            accelerations: ``[B, G, N, T]`` commanded accelerations, m/s^2.
            initial_speed: ``[B]`` m/s, >= 0.

        Returns:
            :class:`RolloutResult` with ``[B, G, N, T, 2]`` positions and ``[B, G, N, T]`` rest.
        """
        if paths.ndim not in (4, 5) or accelerations.ndim != 4 or initial_speed.ndim != 1:
            raise ValueError(
                "expected paths [B, G, P, 2] or [B, G, N, P, 2], accelerations [B, G, N, T] and "
                f"initial_speed [B], got {tuple(paths.shape)}, {tuple(accelerations.shape)}, "
                f"{tuple(initial_speed.shape)}"
            )
        batch, goals = paths.shape[:2]
        per_mode = paths.ndim == 5
        if (
            accelerations.shape[:2] != (batch, goals)
            or initial_speed.shape[0] != batch
            or (per_mode and paths.shape[2] != accelerations.shape[2])
        ):
            raise ValueError(
                f"B, G or N disagree: paths {tuple(paths.shape)}, accelerations "
                f"{tuple(accelerations.shape)}, initial_speed {tuple(initial_speed.shape)}"
            )
        return pure_pursuit_rollout(
            paths if per_mode else paths[:, :, None],
            accelerations,
            initial_speed[:, None, None],
            output_dt=self.output_dt,
            sim_dt=self.sim_dt,
            lookahead=self.lookahead,
            lookahead_time=self.lookahead_time,
            min_lookahead=self.min_lookahead,
            max_curvature=self.max_curvature,
            max_centripetal_accel=self.max_centripetal_accel,
            accel_bounds=self.accel_bounds,
            curvature_margin=self.curvature_margin,
            accel_margin=self.accel_margin,
            search_window=self.search_window,
            implementation=self.implementation,
            position_step=self.position_step,
        )
