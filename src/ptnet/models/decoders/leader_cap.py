"""No mode drives into the leader: PTNet's commanded accelerations capped behind the actor ahead.

With ``data.samples.interaction=true`` every goal path knows the nearest actor ahead on it at
the current step (:attr:`ptnet.data.batch.Batch.leader`, from
:func:`ptnet.data.samples.interaction.leaders_on_paths`: gap along the path in metres, its
speed and acceleration along the path in m/s and m/s^2). ``model.leader_cap.enabled=true``
caps each commanded profile, before Pure Pursuit executes it, so that the actor can always stop
``standoff`` metres (centre to centre) behind where the leader will be if it holds its speed,
or, when it is braking, brakes to a standstill:

    leader(t) = gap + v_L t                                    (a_L >= 0)
    leader(t) = gap + v_L t_s + a_L t_s^2 / 2, t_s = min(t, v_L / |a_L|)   (a_L < 0)

Per step k (the decoder's update, ``v_{k+1} = v_k + a_k dt``, ``s_{k+1} = s_k + (v_k + v_{k+1})
dt / 2``): braking at ``b = braking`` m/s^2 from ``v`` in such steps stops within ``v^2 / (2 b)
+ b dt^2 / 8`` (the last, partial step's excess at most ``b dt^2 / 8``), so with ``room =
leader(t_{k+1}) - standoff - s_k - v_k dt / 2 - b dt^2 / 8`` the largest speed ``v_{k+1}`` from
which the actor still stops behind the leader is ``v_cap = sqrt((b dt / 2)^2 + 2 b room) - b dt
/ 2``, and the command becomes ``min(a_k, (v_cap - v_k) / dt)``, clamped to ``accel_bounds``.
With the decoder's Euler step (``position_step="euler"``, ``s_{k+1} = s_k + v_k dt``) the
stop from ``v`` takes ``v^2 / (2 b) + v dt / 2 + b dt^2 / 8`` at most and ``room =
leader(t_{k+1}) - standoff - s_{k+1} - b dt^2 / 8``, with the same ``v_cap``. A
profile that keeps its distance is unchanged (up to the decoder's own clamp to its bounds); one
that would close in brakes at ``braking`` as late as it can. Where the actor is already too
close to stop at ``braking``, the command is the lower bound (full braking) and the rollout may
still come nearer than ``standoff``. The speeds simulated here are the decoder's for ``dt ==
sim_dt`` (the default) on a straight path; in a turn the decoder executes a ``cos`` factor of
each command (module ``pure_pursuit``), a little less braking, and the stop may end a little
nearer (tested to 5 cm in the T-junction's 10 m turn).

Feasibility is kept: the capped command stays within ``accel_bounds``, and Pure Pursuit
executes it as it executes any profile (the decoder's guarantees hold unchanged). The cap
reads the leader at the current step only, so it adds no future information. Gradients pass
through ``min`` to the command where the cap does not bind and, where it binds, to the
earlier commands through the speed and distance they set.

What it costs: a leader standing now that moves off within the horizon (the town's stop-sign
queues; docs/models.md, Interaction features) is predicted to stay, so the follower waits behind it.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ptnet.config_checks import require_at_least
from ptnet.contracts.leader import LeaderState
from ptnet.models.decoders.pure_pursuit import DEFAULT_ACCEL_MARGIN, end_speed_weight


def leader_travel(speed: Tensor, accel: Tensor, time: Tensor) -> Tensor:
    """Metres the leader moves along the path by ``time`` (s, broadcast against ``speed`` and
    ``accel``): its speed held (at least 0), or, braking, a stop at its current deceleration."""
    speed = speed.clamp(min=0.0)
    braking = accel < 0
    stop_time = torch.where(braking, speed / accel.abs().clamp(min=1e-6), time)
    until = torch.minimum(time, stop_time)
    return speed * until + torch.where(braking, 0.5 * accel * until**2, torch.zeros_like(until))


class LeaderCap:
    """Caps ``[B, G, N, T]`` commanded accelerations behind each goal path's leader (module
    docstring). ``standoff`` metres centre to centre, ``braking`` m/s^2 (> 0), ``dt`` seconds per
    command, ``accel_bounds`` the decoder's (min, max) m/s^2, shrunk by ``accel_margin`` as the
    decoder shrinks them, ``position_step`` the decoder's (``trapezoid`` or ``euler``)."""

    def __init__(
        self,
        standoff: float,
        braking: float,
        dt: float,
        accel_bounds: tuple[float, float],
        accel_margin: float = DEFAULT_ACCEL_MARGIN,
        position_step: str = "trapezoid",
    ) -> None:
        require_at_least("model.leader_cap.standoff", standoff, 0.0)
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"model.leader_cap needs a positive command step dt, got {dt}")
        low, high = float(accel_bounds[0]) + accel_margin, float(accel_bounds[1]) - accel_margin
        if not 0.0 < braking <= -low:
            raise ValueError(
                f"model.leader_cap.braking must be in (0, {-low:g}] m/s^2 (the decoder's lower "
                f"acceleration bound less its margin), got {braking}"
            )
        self.standoff = float(standoff)
        self.braking = float(braking)
        self.dt = float(dt)
        self.accel_bounds = (low, high)
        self.end_speed_weight = end_speed_weight(position_step)

    def __call__(self, accelerations: Tensor, initial_speed: Tensor, leader: LeaderState) -> Tensor:
        """``accelerations [B, G, N, T]`` (m/s^2), ``initial_speed [B]`` (m/s), ``leader``
        ``[B, G]`` -> the capped ``[B, G, N, T]``; rows without a leader are unchanged."""
        low, high = self.accel_bounds
        dt, braking = self.dt, self.braking
        rows = accelerations.shape[:-1]
        present = leader.present[:, :, None].expand(rows)
        if not present.any():
            return accelerations
        commands = accelerations[present]
        steps = accelerations.shape[-1]
        times = dt * torch.arange(
            1, steps + 1, dtype=accelerations.dtype, device=accelerations.device
        )

        def per_row(values: Tensor) -> Tensor:
            return values[:, :, None].expand(rows)[present]

        ahead = per_row(leader.gap)[:, None] + leader_travel(
            per_row(leader.speed)[:, None], per_row(leader.accel)[:, None], times
        )
        limit_at = ahead - self.standoff
        speed = initial_speed[:, None, None].expand(rows)[present]
        travelled = torch.zeros_like(speed)
        half_step = 0.5 * braking * dt
        weight = self.end_speed_weight  # the end speed's share in a step's travel
        last_step_excess = 0.125 * braking * dt * dt
        capped = []
        for k in range(steps):
            before_command = travelled + (1.0 - weight) * speed * dt + last_step_excess
            room = (limit_at[:, k] - before_command).clamp(min=0.0)
            speed_cap = torch.sqrt(half_step**2 + 2.0 * braking * room) - half_step
            command = torch.minimum(commands[:, k], (speed_cap - speed) / dt).clamp(low, high)
            capped.append(command)
            new_speed = (speed + command * dt).clamp(min=0.0)
            travelled = travelled + (speed + weight * (new_speed - speed)) * dt
            speed = new_speed
        return accelerations.masked_scatter(present[..., None], torch.stack(capped, dim=-1))


def leader_cap(
    enabled: bool,
    interaction: bool,
    standoff: float,
    braking: float,
    dt: float,
    accel_bounds: tuple[float, float],
    position_step: str = "trapezoid",
) -> LeaderCap | None:
    """The cap of ``model.leader_cap`` (None while not ``enabled``); the samples' leaders are
    found only with ``interaction`` (``data.samples.interaction``), so it must be on."""
    if not enabled:
        return None
    if not interaction:
        raise ValueError(
            "model.leader_cap.enabled=true caps behind the goal paths' leaders, which only "
            "data.samples.interaction=true finds: set it as well"
        )
    return LeaderCap(standoff, braking, dt, accel_bounds, position_step=position_step)
