"""Physical-feasibility metrics: the yardstick every trajectory in the project is measured by.

A trajectory is given as ``positions [..., T, 2]`` (metres) at times ``dt, 2 dt, ..., T dt``
(seconds), optional bounding-box ``headings [..., T]`` (radians, counter-clockwise from +x), and
the actor's current state ``start_position [..., 2]`` / ``start_heading [...]``, which is
prepended: the trajectory has T + 1 points ``p_0 .. p_T`` and headings ``h_0 .. h_T``.

Definitions (never loosen them; a trajectory violates a limit if ANY of its points does):

* Heading. With ``headings`` given, ``h_0 = start_heading`` and ``h_1 .. h_T = headings``.
  With ``headings=None`` the motion heading is used: ``h_i`` (i = 1..T) is the direction of the
  displacement ``dp_i = p_i - p_{i-1}``; where ``|dp_i| < min_step`` the previous heading is
  carried forward (starting from ``h_0 = start_heading``).
* Curvature of step i = 1..T: ``kappa_i = 2 sin(|dh_i| / 2) / |dp_i|`` with ``dh_i = h_i - h_{i-1}``
  wrapped to [-pi, pi] (1/m). Steps with ``|dp_i| < min_step`` are skipped: they never violate.
  Violation: ``kappa_i > max_curvature``.
* Velocity at the interior points i = 1..T-1 by central differences,
  ``v_i = (p_{i+1} - p_{i-1}) / (2 dt)`` (m/s). Lateral speed: ``|v_i . n(h_i)|`` with ``n(h)``
  the unit normal (left) of the box heading. Violation: lateral speed ``> max_lateral_speed``.
* Acceleration at the interior points i = 1..T-1 by second differences,
  ``a_i = (p_{i+1} - 2 p_i + p_{i-1}) / dt^2`` (m/s^2), split along (traversal, signed) and across
  (centripetal, absolute) the unit direction ``e_i = v_i / |v_i|``; where
  ``|v_i| < MIN_DIRECTION_SPEED`` the box heading ``h_i`` is the direction instead.
  Violations: centripetal ``> max_centripetal_accel``; traversal ``< min_traversal_accel``;
  traversal ``> max_traversal_accel``.

All functions are vectorised over the leading dims and time, work in float32 and float64, and
are differentiable without NaN gradients (zero-length steps and zero velocities are guarded).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

VIOLATION_KEYS = (
    "curvature",
    "lateral_speed",
    "centripetal_accel",
    "traversal_accel_min",
    "traversal_accel_max",
)

MIN_DIRECTION_SPEED = 1e-6
"""Central-difference speed (m/s) below which the box heading gives the acceleration split."""


@dataclass(frozen=True)
class FeasibilityLimits:
    """Limits of a physically feasible vehicle trajectory.

    Attributes:
        max_curvature: 1/m.
        max_lateral_speed: m/s, across the bounding-box heading.
        max_centripetal_accel: m/s^2, absolute.
        min_traversal_accel: m/s^2 (strongest allowed braking, negative).
        max_traversal_accel: m/s^2.
        min_step: m; curvature skips steps shorter than this, and the motion heading is carried
            over them.
    """

    max_curvature: float = 0.3
    max_lateral_speed: float = 1.0
    max_centripetal_accel: float = 10.0
    min_traversal_accel: float = -12.0
    max_traversal_accel: float = 8.0
    min_step: float = 0.05


DEFAULT_LIMITS = FeasibilityLimits()


def _unit(heading: Tensor) -> Tensor:
    """``[...]`` radians -> ``[..., 2]`` unit vectors."""
    return torch.stack([heading.cos(), heading.sin()], dim=-1)


def _dot(a: Tensor, b: Tensor) -> Tensor:
    return (a * b).sum(-1)


def _cross(a: Tensor, b: Tensor) -> Tensor:
    """z-component of ``a x b``: the component of ``b`` to the left of unit vector ``a``."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _check_shapes(
    positions: Tensor, headings: Tensor | None, start_position: Tensor, start_heading: Tensor
) -> None:
    if positions.ndim < 2 or positions.shape[-1] != 2 or positions.shape[-2] < 1:
        raise ValueError(
            f"positions must have shape [..., T, 2] with T >= 1, got {tuple(positions.shape)}"
        )
    lead = tuple(positions.shape[:-2])
    if headings is not None and tuple(headings.shape) != tuple(positions.shape[:-1]):
        raise ValueError(
            f"headings must have shape [..., T] = {tuple(positions.shape[:-1])} to match "
            f"positions {tuple(positions.shape)}, got {tuple(headings.shape)}"
        )
    if tuple(start_position.shape) != (*lead, 2):
        raise ValueError(
            f"start_position must have shape [..., 2] = {(*lead, 2)} to match positions "
            f"{tuple(positions.shape)} (expand it first), got {tuple(start_position.shape)}"
        )
    if tuple(start_heading.shape) != lead:
        raise ValueError(
            f"start_heading must have shape [...] = {lead} to match positions "
            f"{tuple(positions.shape)} (expand it first), got {tuple(start_heading.shape)}"
        )


def _motion_headings(steps: Tensor, long_enough: Tensor, start_heading: Tensor) -> Tensor:
    """Motion headings ``h_0 .. h_T`` ``[..., T + 1]`` (radians) from displacements.

    Args:
        steps: ``[..., T, 2]`` displacements ``dp_1 .. dp_T`` (metres).
        long_enough: ``[..., T]`` bool, ``|dp_i| >= min_step``.
        start_heading: ``[...]`` radians, ``h_0``.

    Short steps take the heading of the latest long-enough step before them (or ``h_0``).
    """
    # Short steps are replaced by +x before atan2 so that atan2(0, 0) never enters the graph.
    safe_steps = torch.where(long_enough.unsqueeze(-1), steps, torch.ones_like(steps))
    candidates = torch.cat(
        [start_heading.unsqueeze(-1), torch.atan2(safe_steps[..., 1], safe_steps[..., 0])], dim=-1
    )
    has_heading = torch.cat([torch.ones_like(long_enough[..., :1]), long_enough], dim=-1)
    index = torch.arange(candidates.shape[-1], device=candidates.device)
    source = torch.where(has_heading, index, 0).cummax(dim=-1).values
    return candidates.gather(-1, source)


def feasibility_profile(
    positions: Tensor,
    headings: Tensor | None,
    start_position: Tensor,
    start_heading: Tensor,
    dt: float,
    min_step: float = DEFAULT_LIMITS.min_step,
) -> dict[str, Tensor]:
    """Per-step feasibility quantities of trajectories (definitions in the module docstring).

    Args:
        positions: ``[..., T, 2]`` metres, the points at ``t = dt .. T dt``.
        headings: ``[..., T]`` bounding-box headings (radians), or None for the motion heading.
        start_position: ``[..., 2]`` metres, the current position (leading dims must match).
        start_heading: ``[...]`` radians, the current bounding-box heading.
        dt: seconds between points.
        min_step: metres; shorter steps have no curvature and carry the motion heading.

    Returns:
        ``"curvature"`` ``[..., T]`` 1/m (0 at skipped steps), ``"curvature_valid"`` ``[..., T]``
        bool (False at skipped steps), ``"lateral_speed"`` ``[..., T-1]`` m/s (absolute),
        ``"centripetal_accel"`` ``[..., T-1]`` m/s^2 (absolute) and ``"traversal_accel"``
        ``[..., T-1]`` m/s^2 (signed), the last three at the interior points ``p_1 .. p_{T-1}``.
    """
    _check_shapes(positions, headings, start_position, start_heading)
    if dt <= 0:
        raise ValueError(f"dt must be positive (seconds), got {dt}")
    points = torch.cat([start_position.unsqueeze(-2), positions], dim=-2)  # [..., T+1, 2]
    steps = points[..., 1:, :] - points[..., :-1, :]  # [..., T, 2]
    step_length = torch.linalg.vector_norm(steps, dim=-1)  # [..., T]
    curvature_valid = step_length >= min_step
    if headings is None:
        all_headings = _motion_headings(steps, curvature_valid, start_heading)
    else:
        all_headings = torch.cat([start_heading.unsqueeze(-1), headings], dim=-1)  # [..., T+1]
    # 2 |sin(dh / 2)| is 2pi-periodic in dh, so it equals 2 sin(|wrap(dh)| / 2) without wrapping.
    chord_turn = 2 * torch.sin(torch.diff(all_headings, dim=-1) / 2).abs()
    curvature = torch.where(
        curvature_valid, chord_turn / torch.where(curvature_valid, step_length, 1.0), 0.0
    )

    velocity = (points[..., 2:, :] - points[..., :-2, :]) / (2 * dt)  # [..., T-1, 2]
    accel = (points[..., 2:, :] - 2 * points[..., 1:-1, :] + points[..., :-2, :]) / dt**2
    box = _unit(all_headings[..., 1:-1])  # [..., T-1, 2]
    speed = torch.linalg.vector_norm(velocity, dim=-1, keepdim=True)
    moving = speed >= MIN_DIRECTION_SPEED
    direction = torch.where(moving, velocity / torch.where(moving, speed, 1.0), box)
    return {
        "curvature": curvature,
        "curvature_valid": curvature_valid,
        "lateral_speed": _cross(box, velocity).abs(),
        "centripetal_accel": _cross(direction, accel).abs(),
        "traversal_accel": _dot(direction, accel),
    }


def feasibility_violations(
    positions: Tensor,
    headings: Tensor | None,
    start_position: Tensor,
    start_heading: Tensor,
    dt: float,
    limits: FeasibilityLimits = DEFAULT_LIMITS,
) -> dict[str, Tensor]:
    """Which trajectories violate each feasibility limit (definitions in the module docstring).

    Args: as :func:`feasibility_profile`, with ``limits`` giving the thresholds and ``min_step``.

    Returns:
        One bool tensor ``[...]`` per key of :data:`VIOLATION_KEYS`, True where any point of the
        trajectory violates that limit.
    """
    profile = feasibility_profile(
        positions, headings, start_position, start_heading, dt, min_step=limits.min_step
    )
    curvature_exceeded = profile["curvature_valid"] & (profile["curvature"] > limits.max_curvature)
    return {
        "curvature": curvature_exceeded.any(-1),
        "lateral_speed": (profile["lateral_speed"] > limits.max_lateral_speed).any(-1),
        "centripetal_accel": (profile["centripetal_accel"] > limits.max_centripetal_accel).any(-1),
        "traversal_accel_min": (profile["traversal_accel"] < limits.min_traversal_accel).any(-1),
        "traversal_accel_max": (profile["traversal_accel"] > limits.max_traversal_accel).any(-1),
    }
