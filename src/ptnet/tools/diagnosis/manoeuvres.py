"""Ground-truth manoeuvre classes of actor samples, from their futures and labels.

Every actor falls in exactly one class of :data:`MANOEUVRES`, decided in this order:

1. ``map_free``: its only labels are map-free paths (no lane path matches its future).
2. ``left_turn`` / ``right_turn``: net heading change over the future beyond
   ±:data:`TURN_HEADING` (positive = left).
3. ``lane_change``: net heading change within :data:`LANE_CHANGE_HEADING` (it ends about
   parallel to where it started) and a final lateral displacement beyond
   :data:`LANE_CHANGE_LATERAL` both from the line ahead (the actor frame's y) and from the
   constant-curvature arc with the same net heading change through the start and the end's
   distance (``y_T - |p_T| sin(dh / 2)``), so that a gentle curve (up to 6 m of y over 60 m at
   0.2 rad) is not a lane change.
4. ``stop_and_go``: its future speed drops below :data:`STOP_SPEED` while it moves at
   :data:`MOVING_SPEED` or faster at the current step or some future step.
5. ``straight``: everything else (gentle curves included).

Frame and units: the actor frame (x forward, y left), metres, radians, m/s.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

MANOEUVRES = ("straight", "left_turn", "right_turn", "lane_change", "stop_and_go", "map_free")
"""Class names; :func:`classify_manoeuvres` returns indices into this tuple."""

TURN_HEADING = 0.5
"""rad: a net heading change beyond this (about 29 degrees) over the future is a turn."""

LANE_CHANGE_LATERAL = 2.0
"""m: a final lateral displacement beyond this (over half a lane) may be a lane change."""

LANE_CHANGE_HEADING = 0.2
"""rad: a lane change ends within this net heading change of the start (a curve does not)."""

STOP_SPEED = 0.5
"""m/s: a future speed below this is a stop."""

MOVING_SPEED = 2.0
"""m/s: an actor that stops is stop-and-go if it reaches this speed at some step."""


def net_heading_change(future_heading: Tensor) -> Tensor:
    """``[B, T]`` headings relative to the current one (radians, possibly wrapped) to ``[B]``
    net change in radians, unwrapped step by step (a U-turn is about ±pi, not ∓pi)."""
    headings = torch.cat([torch.zeros_like(future_heading[:, :1]), future_heading], dim=1)
    steps = torch.diff(headings, dim=1)
    return torch.remainder(steps + math.pi, 2 * math.pi).sub(math.pi).sum(1)


def classify_manoeuvres(
    future: Tensor,
    future_heading: Tensor,
    future_speed: Tensor,
    current_speed: Tensor,
    map_free_only: Tensor,
) -> Tensor:
    """The manoeuvre class of every actor (see the module docstring for the rules).

    Args:
        future: ``[B, T, 2]`` future positions in the actor frame, metres.
        future_heading: ``[B, T]`` future headings relative to the current one, radians.
        future_speed: ``[B, T]`` m/s.
        current_speed: ``[B]`` m/s.
        map_free_only: ``[B]`` True where the actor's only labels are map-free paths.

    Returns:
        ``[B]`` long indices into :data:`MANOEUVRES`.
    """
    batch = future.shape[0]
    if future.ndim != 3 or future.shape[-1] != 2 or future.shape[1] < 1:
        raise ValueError(f"future must have shape [B, T, 2], got {tuple(future.shape)}")
    steps = future.shape[1]
    for name, value, shape in (
        ("future_heading", future_heading, (batch, steps)),
        ("future_speed", future_speed, (batch, steps)),
        ("current_speed", current_speed, (batch,)),
        ("map_free_only", map_free_only, (batch,)),
    ):
        if tuple(value.shape) != shape:
            raise ValueError(f"{name} must have shape {list(shape)}, got {tuple(value.shape)}")
    turn = net_heading_change(future_heading)
    lateral = future[:, -1, 1]
    off_arc = lateral - torch.linalg.vector_norm(future[:, -1], dim=-1) * torch.sin(turn / 2)
    top_speed = torch.maximum(future_speed.max(1).values, current_speed)
    rules = [
        (map_free_only.bool(), "map_free"),
        (turn > TURN_HEADING, "left_turn"),
        (turn < -TURN_HEADING, "right_turn"),
        (
            (lateral.abs() > LANE_CHANGE_LATERAL)
            & (off_arc.abs() > LANE_CHANGE_LATERAL)
            & (turn.abs() <= LANE_CHANGE_HEADING),
            "lane_change",
        ),
        (
            (future_speed.min(1).values < STOP_SPEED) & (top_speed >= MOVING_SPEED),
            "stop_and_go",
        ),
    ]
    classes = torch.full(
        (batch,), MANOEUVRES.index("straight"), dtype=torch.long, device=future.device
    )
    for condition, name in reversed(rules):  # the first rule that holds is written last
        classes[condition] = MANOEUVRES.index(name)
    return classes
