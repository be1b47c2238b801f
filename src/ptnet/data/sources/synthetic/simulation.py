"""Traffic simulation: varied drivers on random routes, IDM + lane keeping, kinematic bicycle.

:func:`simulate_logs` draws every log's drivers (:mod:`~ptnet.data.sources.synthetic.drivers`),
places its vehicles on routes through the lane graph
(:mod:`~ptnet.data.sources.synthetic.placement`, :mod:`~ptnet.data.sources.synthetic.routes`),
resamples the routes into reference paths (:mod:`~ptnet.data.sources.synthetic.reference_paths`)
and plans the stops and right-of-way spans along them. Then, per simulation step (``sim_dt``),
vectorised over all vehicles of all logs at once (vehicles of different logs never interact;
pairwise terms are ``[L, N, N]``):

* longitudinal: IDM car following, braking for stop lines, halts, the path's end and vehicles
  with right of way (:mod:`~ptnet.data.sources.synthetic.longitudinal`);
* lateral: rear-axle lane keeping with each driver's corner cut and lane drift, within the
  steering limits (:mod:`~ptnet.data.sources.synthetic.lane_keeping`);
* dynamics: the kinematic bicycle model about the rear axle; speed never negative and the
  acceleration within ``acceleration_limits`` (:mod:`~ptnet.data.sources.synthetic.vehicles`).

The recorded state is the rear-axle midpoint (the point whose velocity is along the heading, so
the vehicle has no lateral slip there), the yaw and the speed, every ``dt`` seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.drivers import Drivers, sample_drivers, sample_lane_keeping
from ptnet.data.sources.synthetic.lane_keeping import limited_steer
from ptnet.data.sources.synthetic.longitudinal import (
    STOP_LINE_MARGIN,
    Plan,
    acceleration,
    count_stop_wait,
    make_plan,
)
from ptnet.data.sources.synthetic.placement import place_log
from ptnet.data.sources.synthetic.reference_paths import Paths, PathSampler, resample_paths
from ptnet.data.sources.synthetic.routes import Route
from ptnet.data.sources.synthetic.town import Town
from ptnet.data.sources.synthetic.vehicles import Vehicles, bicycle_step

SKIP_DECELERATION = 0.8
"""At the start a stop is skipped if making it would take more than this fraction of the
hardest allowed braking."""


@dataclass(frozen=True)
class SimulatedLogs:
    """True motion of every vehicle of every log at the recording rate.

    Vehicles ``[:vehicles_per_log]`` of a log are driven, the rest are parked.

    Attributes:
        town_of_log: ``[L]`` town index of each log.
        position: ``[L, V, T, 2]`` rear-axle midpoint, metres.
        heading: ``[L, V, T]`` yaw in [-pi, pi), radians.
        speed: ``[L, V, T]`` m/s, never negative (velocity = speed * (cos, sin) heading).
        parked: ``[V]`` True for the parked vehicles.
        off_map: ``[L, V]`` :data:`~ptnet.data.sources.synthetic.routes.PULL_OVER`,
            :data:`~ptnet.data.sources.synthetic.routes.DRIVEWAY` or "" (parked: "").
        lane_changes: ``[L, V]`` number of lane changes on each vehicle's route.
        halted: ``[L, V]`` True for the vehicles whose route has a halt in its lane.
    """

    town_of_log: np.ndarray
    position: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    parked: np.ndarray
    off_map: np.ndarray
    lane_changes: np.ndarray
    halted: np.ndarray


def simulate_logs(
    towns: list[Town],
    town_of_log: np.ndarray,
    rngs: list[np.random.Generator],
    config: SyntheticTownConfig,
) -> SimulatedLogs:
    """Place, route and simulate the vehicles of every log (log ``l`` in town
    ``towns[town_of_log[l]]`` with randomness from ``rngs[l]``) and record them every ``dt``."""
    logs, count = len(town_of_log), config.vehicles_per_log
    routes: list[Route] = []
    driver_list: list[Drivers] = []
    parked_position, parked_heading = [], []
    for log, rng in enumerate(rngs):
        drivers = sample_drivers(rng, count, config)
        log_routes, position, heading = place_log(towns[town_of_log[log]], rng, drivers, config)
        routes.extend(log_routes)
        driver_list.append(drivers)
        parked_position.append(position)
        parked_heading.append(heading)
    drivers = Drivers(
        **{
            item.name: np.concatenate([getattr(d, item.name) for d in driver_list])
            for item in fields(Drivers)
        }
    )
    initial_speed = np.concatenate([rng.uniform(0.3, 1.0, count) for rng in rngs])
    keeping = [sample_lane_keeping(rng, count, config.sim_steps, config) for rng in rngs]
    corner_cut = np.concatenate([cut for cut, _ in keeping])
    drift = np.concatenate([d for _, d in keeping])
    paths = resample_paths(routes, drivers, corner_cut, config)
    plan = make_plan(routes, towns, np.repeat(town_of_log, count), drivers, initial_speed)
    x_rec, y_rec, heading_rec, speed_rec = _run(paths, drivers, plan, drift, logs, config)
    records = config.recorded_steps
    position = np.zeros((logs, count + config.parked_per_log, records, 2))
    heading = np.zeros((logs, count + config.parked_per_log, records))
    position[:, :count, :, 0] = x_rec.reshape(logs, count, records)
    position[:, :count, :, 1] = y_rec.reshape(logs, count, records)
    heading[:, :count] = heading_rec.reshape(logs, count, records)
    position[:, count:] = np.stack(parked_position)[:, :, None, :]
    heading[:, count:] = np.stack(parked_heading)[:, :, None]
    speed = np.zeros_like(heading)
    speed[:, :count] = speed_rec.reshape(logs, count, records)
    parked = np.arange(count + config.parked_per_log) >= count
    off_map = np.full((logs, len(parked)), "", dtype=object)
    off_map[:, :count] = np.array([r.off_map or "" for r in routes], dtype=object).reshape(
        logs, count
    )
    lane_changes = np.zeros((logs, len(parked)), dtype=np.int64)
    lane_changes[:, :count] = np.array([r.lane_changes for r in routes]).reshape(logs, count)
    halted = np.zeros((logs, len(parked)), dtype=bool)
    halted[:, :count] = np.array([r.halt is not None for r in routes]).reshape(logs, count)
    return SimulatedLogs(
        town_of_log=np.asarray(town_of_log),
        position=position,
        heading=heading,
        speed=speed,
        parked=parked,
        off_map=off_map,
        lane_changes=lane_changes,
        halted=halted,
    )


def _run(
    paths: Paths,
    drivers: Drivers,
    plan: Plan,
    drift: np.ndarray,
    logs: int,
    config: SyntheticTownConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Simulate all vehicles along ``paths`` as ``plan`` says, each keeping the lateral offset
    ``paths.cut + drift`` (``drift`` ``[M, config.sim_steps]`` metres, + left) from its path;
    returns x, y, yaw, speed ``[M, T]`` at the recording steps."""
    sampler = PathSampler(paths)
    dt = config.sim_dt
    ratio = int(round(config.dt / dt))
    warmup_steps = int(round(config.warmup / dt))
    steps = config.sim_steps - 1
    end_target = paths.end - drivers.wheelbase - drivers.front_overhang - STOP_LINE_MARGIN
    vehicles = _start_vehicles(sampler, drivers, plan, config)
    out = np.empty((4, len(paths.end), config.recorded_steps))
    for step in range(steps + 1):
        if step >= warmup_steps and (step - warmup_steps) % ratio == 0:
            k = (step - warmup_steps) // ratio
            out[:, :, k] = vehicles.x, vehicles.y, vehicles.heading, vehicles.speed
        if step == steps:
            break
        vehicles.arc = sampler.project(vehicles.x, vehicles.y, vehicles.arc)
        vehicles.steer = limited_steer(vehicles, drift[:, step], sampler, drivers, config)
        accel, at_stop = acceleration(vehicles, sampler, drivers, plan, end_target, logs, config)
        new_speed = np.maximum(vehicles.speed + accel * dt, 0.0)
        count_stop_wait(vehicles, at_stop, new_speed, plan, dt)
        bicycle_step(vehicles, new_speed, drivers.wheelbase, dt)
    out[2] = np.angle(np.exp(1j * out[2]))
    return out[0], out[1], out[2], out[3]


def _start_vehicles(
    sampler: PathSampler, drivers: Drivers, plan: Plan, config: SyntheticTownConfig
) -> Vehicles:
    """Every vehicle at the start of its path, heading along it at its initial speed with the
    curvature feed-forward steering; stop lines it could not stop for (within
    :data:`SKIP_DECELERATION` of the strongest braking) are skipped."""
    paths = sampler.paths
    total = len(paths.end)
    start = sampler.locate(np.zeros(total))
    speed = sampler.at(paths.speed, start) * plan.initial_speed
    braking = speed**2 / (2.0 * SKIP_DECELERATION * -config.acceleration_limits[0])
    return Vehicles(
        x=sampler.at(paths.x, start),
        y=sampler.at(paths.y, start),
        heading=sampler.at(paths.heading, start),
        speed=speed,
        arc=np.zeros(total),
        steer=np.arctan(drivers.wheelbase * sampler.at(paths.curvature, start)),
        next_stop=(plan.stops < braking[:, None]).sum(axis=1),
        waited=np.zeros(total),
    )
