"""Longitudinal control of the simulated vehicles: car following, stops, halts and yielding.

:func:`acceleration` is the Intelligent Driver Model towards the desired speed, read
:data:`SPEED_PREVIEW` seconds ahead on the path's speed profile, following the leader found
geometrically ahead on the vehicle's own path (:data:`LEADER_RANGE`), and braking at constant
deceleration (from :data:`BRAKE_ONSET` of the comfortable deceleration) for the next stop target
of the :class:`Plan` (a stop line: full stop, wait ``stop_wait``, go; or a halt in the lane,
with its own wait ``halt_duration``, so that the traffic behind queues), for the end of the path
and, at intersections, for a vehicle with right of way on a crossing or merging connector (first
come, first served; vehicles that can no longer stop comfortably go first). The result is within
``acceleration_limits``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.drivers import Drivers
from ptnet.data.sources.synthetic.reference_paths import PathSampler
from ptnet.data.sources.synthetic.routes import Route
from ptnet.data.sources.synthetic.town import Town
from ptnet.data.sources.synthetic.vehicles import Vehicles

STOP_LINE_MARGIN = 0.3
"""The front bumper stops this far (metres) before the stop line or the end of the path."""

STOP_REACHED = 1.0
"""A stop is made once the rear axle is this close (metres) to its target and the speed is 0."""

SPEED_PREVIEW = 0.5
"""The desired speed is read this many seconds of travel ahead on the profile."""

BRAKE_ONSET = 0.6
"""Drivers start braking for a stop once it takes this fraction of their comfortable
deceleration."""

LEADER_RANGE = 80.0
"""Leaders are looked for up to this far ahead (metres)."""

LEADER_LATERAL = 2.0
"""A vehicle is on the path when its centre is within this distance (metres) of it."""

LEADER_MAX_ANGLE = np.pi / 3
"""A leader's heading is within this angle (radians) of the path direction where it stands."""

YIELD_HORIZON = 10.0
"""Vehicles this close (metres, front bumper to box) to an intersection take part in its
right-of-way (or closer than :data:`YIELD_TIME` seconds of travel)."""

YIELD_TIME = 4.0
"""Seconds of travel to an intersection box within which a vehicle takes part in its right of
way."""


@dataclass(frozen=True)
class Plan:
    """What lies along each of the ``M`` paths, arc lengths in metres along the path.

    Attributes:
        stops: ``[M, S]`` rear-axle targets of the stop lines and halts, ascending, inf-padded.
        waits: ``[M, S]`` seconds to stand at each of them before going on.
        span_id: ``[M, C]`` global index of each connector on the route (``G``: none).
        span_entry / span_exit: ``[M, C]`` where each connector starts / ends (inf-padded).
        conflict: ``[G + 1, G + 1]`` True where two connectors cross or merge.
        initial_speed: ``[M]`` initial speed as a fraction of the profile speed at the start.
    """

    stops: np.ndarray
    waits: np.ndarray
    span_id: np.ndarray
    span_entry: np.ndarray
    span_exit: np.ndarray
    conflict: np.ndarray
    initial_speed: np.ndarray


def make_plan(
    routes: list[Route],
    towns: list[Town],
    town_of_vehicle: np.ndarray,
    drivers: Drivers,
    initial_speed: np.ndarray,
) -> Plan:
    """Stop targets (stop lines and halts, with their waits) and connector spans of
    ``routes``, with a conflict matrix over the connectors of all ``towns``."""
    index: dict[tuple[int, str], int] = {}
    for t, town in enumerate(towns):
        for connector in town.conflicts:
            index[(t, connector)] = len(index)
    conflict = np.zeros((len(index) + 1, len(index) + 1), dtype=bool)
    for t, town in enumerate(towns):
        for connector, others in town.conflicts.items():
            conflict[index[(t, connector)], [index[(t, o)] for o in others]] = True
    count = len(routes)
    stops = np.full(
        (count, 1 + max(len(r.stop_arcs) + (r.halt is not None) for r in routes)), np.inf
    )
    waits = np.zeros_like(stops)
    width = 1 + max(len(r.connectors) for r in routes)
    span_id = np.full((count, width), len(index))
    span_entry = np.full((count, width), np.inf)
    span_exit = np.full((count, width), np.inf)
    to_front = drivers.wheelbase + drivers.front_overhang + STOP_LINE_MARGIN
    for m, route in enumerate(routes):
        targets = [(arc, drivers.stop_wait[m]) for arc in route.stop_arcs - to_front[m]]
        targets = sorted(targets + ([route.halt] if route.halt else []))
        stops[m, : len(targets)] = [arc for arc, _ in targets]
        waits[m, : len(targets)] = [wait for _, wait in targets]
        used = len(route.connectors)
        span_id[m, :used] = [index[(town_of_vehicle[m], c)] for c in route.connectors]
        span_entry[m, :used], span_exit[m, :used] = route.connector_spans.T
    return Plan(
        stops=stops,
        waits=waits,
        span_id=span_id,
        span_entry=span_entry,
        span_exit=span_exit,
        conflict=conflict,
        initial_speed=initial_speed,
    )


def acceleration(
    vehicles: Vehicles,
    sampler: PathSampler,
    drivers: Drivers,
    plan: Plan,
    end_target: np.ndarray,
    logs: int,
    config: SyntheticTownConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Acceleration ``[M]`` (m/s^2) of the sim step and ``[M]`` whether each vehicle is at its
    next stop line: IDM towards the previewed profile speed behind the leader, braking for the
    stop line, the path's end (``end_target`` ``[M]``, metres) and vehicles with right of way,
    within ``acceleration_limits``; vehicles (nearly) standing at a stop hold still."""
    v = vehicles
    lo, hi = config.acceleration_limits
    preview = sampler.locate(v.arc + SPEED_PREVIEW * v.speed)
    desired = np.maximum(sampler.at(sampler.paths.speed, preview), 0.5)
    free = drivers.max_acceleration * (1.0 - (v.speed / desired) ** 4)
    gap, leader_speed = _leaders(v.x, v.y, v.heading, v.speed, v.arc, sampler, drivers, logs)
    yield_target = _yield_target(v, drivers, plan, logs)
    stop_target = plan.stops[np.arange(len(v.arc)), v.next_stop]
    following = free + _idm_brake(gap, v.speed, v.speed - leader_speed, drivers)
    stopping = np.minimum.reduce(
        [
            _stopping(target - v.arc, v.speed, drivers)
            for target in (stop_target, end_target, yield_target)
        ]
    )
    accel = np.clip(np.minimum(following, stopping), lo, hi)
    at_stop = v.arc >= stop_target - STOP_REACHED
    at_end = v.arc >= end_target - STOP_REACHED
    accel = np.where(
        (at_stop | at_end) & (v.speed < 0.5),
        np.minimum(accel, -drivers.comfortable_deceleration),
        accel,
    )
    return accel, at_stop


def _idm_brake(
    gap: np.ndarray, speed: np.ndarray, closing: np.ndarray, drivers: Drivers
) -> np.ndarray:
    """IDM interaction term (m/s^2, <= 0) for a ``gap`` (metres) closed at ``closing`` m/s."""
    desired = drivers.min_gap + np.maximum(
        0.0,
        speed * drivers.time_headway
        + speed
        * closing
        / (2.0 * np.sqrt(drivers.max_acceleration * drivers.comfortable_deceleration)),
    )
    return -drivers.max_acceleration * (desired / np.maximum(gap, 0.1)) ** 2


def _stopping(distance: np.ndarray, speed: np.ndarray, drivers: Drivers) -> np.ndarray:
    """Acceleration (m/s^2; +inf where not braking yet) to stop ``distance`` metres ahead: the
    constant deceleration that stops there, once it exceeds :data:`BRAKE_ONSET` times the
    comfortable deceleration (drivers hold their speed until then)."""
    need = speed**2 / (2.0 * np.maximum(distance, 0.05))
    return np.where(need > BRAKE_ONSET * drivers.comfortable_deceleration, -need, np.inf)


def _leaders(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    arc: np.ndarray,
    sampler: PathSampler,
    drivers: Drivers,
    logs: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Gap (metres, front bumper to rear bumper; inf when none) to the nearest vehicle ahead on
    each vehicle's own path within its log, and that leader's speed along the path (m/s)."""
    count = len(x) // logs
    centre_offset = drivers.length / 2.0 - drivers.rear_overhang
    cx = (x + centre_offset * np.cos(heading)).reshape(logs, count)
    cy = (y + centre_offset * np.sin(heading)).reshape(logs, count)
    rx, ry = x.reshape(logs, count), y.reshape(logs, count)
    dx = cx[:, None, :] - rx[:, :, None]
    dy = cy[:, None, :] - ry[:, :, None]
    distance2 = dx * dx + dy * dy
    forward = (
        dx * np.cos(heading).reshape(logs, count)[:, :, None]
        + dy * np.sin(heading).reshape(logs, count)[:, :, None]
    ) > 0.0
    candidate = forward & (distance2 < LEADER_RANGE**2)
    candidate &= ~np.eye(count, dtype=bool)[None]
    log, row, other = np.nonzero(candidate)
    me, them = log * count + row, log * count + other
    px, py = cx.ravel()[them], cy.ravel()[them]
    foot = sampler.project(px, py, arc[me] + np.sqrt(distance2[log, row, other]), me)
    where = sampler.locate(foot, me)
    path_heading = sampler.at(sampler.paths.heading, where)
    lateral = np.cos(path_heading) * (py - sampler.at(sampler.paths.y, where)) - np.sin(
        path_heading
    ) * (px - sampler.at(sampler.paths.x, where))
    alignment = np.cos(heading[them] - path_heading)
    ahead = foot - arc[me]
    valid = (
        (np.abs(lateral) < LEADER_LATERAL)
        & (alignment > np.cos(LEADER_MAX_ANGLE))
        & (ahead > 0.0)
        & (ahead < LEADER_RANGE)
    )
    gaps = np.full((len(x), count), np.inf)
    leads = np.full((len(x), count), np.inf)
    speeds = np.zeros((len(x), count))
    me, other = me[valid], other[valid]
    gaps[me, other] = (
        ahead[valid]
        - drivers.wheelbase[me]
        - drivers.front_overhang[me]
        - drivers.length[them[valid]] / 2.0
    )
    leads[me, other] = ahead[valid]
    speeds[me, other] = speed[them[valid]] * alignment[valid]
    # Two vehicles side by side can each see the other ahead; only the one behind follows.
    leads = leads.reshape(logs, count, count)
    swapped = leads.transpose(0, 2, 1)
    behind = (leads > swapped) | (
        (leads == swapped) & ~np.eye(count, dtype=bool) & np.tri(count, k=-1, dtype=bool)
    )
    gaps[~(np.isinf(swapped) | behind).reshape(len(x), count)] = np.inf
    nearest = np.argmin(gaps, axis=1)
    rows = np.arange(len(x))
    return gaps[rows, nearest], speeds[rows, nearest]


def _yield_target(vehicles: Vehicles, drivers: Drivers, plan: Plan, logs: int) -> np.ndarray:
    """Rear-axle arc length ``[M]`` (metres; inf where free to go) at which each vehicle must
    stop to give way at its next intersection (see :func:`_must_yield`)."""
    arc, speed = vehicles.arc, vehicles.speed
    rows = np.arange(len(arc))
    to_front = drivers.wheelbase + drivers.front_overhang
    upcoming = (plan.span_exit <= arc[:, None]).sum(axis=1)
    entry = plan.span_entry[rows, upcoming]
    to_box = entry - arc - to_front
    active = to_box < np.maximum(YIELD_HORIZON, YIELD_TIME * speed)
    committed = (to_box < -0.5) | (
        (speed > 0.5) & (to_box < speed**2 / (2.0 * drivers.comfortable_deceleration))
    )
    order = np.where(committed, -1.0, np.maximum(to_box, 0.0) / np.maximum(speed, 1.0))
    waits = _must_yield(plan.span_id[rows, upcoming], active, committed, order, plan.conflict, logs)
    return np.where(waits, entry - to_front - STOP_LINE_MARGIN, np.inf)


def _must_yield(
    connector: np.ndarray,
    active: np.ndarray,
    committed: np.ndarray,
    order: np.ndarray,
    conflict: np.ndarray,
    logs: int,
) -> np.ndarray:
    """``[M]`` True where a vehicle must wait for a conflicting vehicle of its log that comes
    first (smaller ``order``, ties by index) at the next intersection; committed vehicles (that
    cannot stop before the box any more) never wait."""
    count = len(connector) // logs
    connector, active, order = (a.reshape(logs, count) for a in (connector, active, order))
    clash = conflict[connector[:, :, None], connector[:, None, :]]
    clash &= active[:, :, None] & active[:, None, :]
    index = np.arange(count)
    first = (order[:, None, :] < order[:, :, None]) | (
        (order[:, None, :] == order[:, :, None]) & (index[None, :] < index[:, None])
    )
    return (clash & first).any(axis=2).ravel() & ~committed


def count_stop_wait(
    vehicles: Vehicles, at_stop: np.ndarray, new_speed: np.ndarray, plan: Plan, dt: float
) -> None:
    """Add the sim step (``dt`` seconds) to the wait of the vehicles standing at their stop
    (``at_stop`` and ``new_speed`` ``[M]``); those that waited its :attr:`Plan.waits` move on
    to their next stop."""
    waiting = at_stop & (new_speed == 0.0)
    vehicles.waited = np.where(waiting, vehicles.waited + dt, 0.0)
    wait = plan.waits[np.arange(len(waiting)), vehicles.next_stop]
    released = waiting & (vehicles.waited >= wait)
    vehicles.next_stop = vehicles.next_stop + released
    vehicles.waited[released] = 0.0
