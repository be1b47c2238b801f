"""Placing one log of the synthetic town: where its driven vehicles start, the route each
drives (some leaving the map, some with a halt in their lane) and where its parked vehicles
stand.

Driven vehicles start on road lanes at least :data:`START_SPACING` apart; parked ones stand
pulled over to the right of kerb lanes, :data:`PARKED_SPACING` apart. With
``halt_probability``, a route gets a halt: a point away from junctions and stop lines
(:data:`HALT_CLEARANCE`) where the vehicle stands for ``halt_duration``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.drivers import Drivers
from ptnet.data.sources.synthetic.routes import DRIVEWAY, PULL_OVER, Route, build_route
from ptnet.data.sources.synthetic.town import Town, polyline_normals

START_SPACING = 15.0
"""Metres between the start positions of the driven vehicles (and from parked ones)."""

PARKED_SPACING = 8.0
"""Metres between parked vehicles."""

HALT_CLEARANCE = 15.0
"""A halt keeps this far (metres of route) from connectors, stop lines and the route's end."""

HALT_START = 30.0
"""A halt lies at least this far (metres) along the route: farther than any vehicle needs to
stop from its initial speed, so no halt is skipped as too close at the start."""


def place_log(
    town: Town,
    rng: np.random.Generator,
    drivers: Drivers,
    config: SyntheticTownConfig,
) -> tuple[list[Route], np.ndarray, np.ndarray]:
    """Routes of one log's driven vehicles and the poses ``[P, 2]``, ``[P]`` of its parked ones."""
    taken: list[np.ndarray] = []
    starts = _random_lane_points(
        town, rng, town.road_lane_ids, config.vehicles_per_log, START_SPACING, taken
    )
    parked = _random_lane_points(
        town,
        rng,
        town.rightmost_road_lane_ids,
        config.parked_per_log,
        PARKED_SPACING,
        taken,
        margin=3,
    )
    duration = config.warmup + config.log_duration
    routes = []
    for n, (lane_id, index) in enumerate(starts):
        factor = float(drivers.desired_speed_factor[n])
        reach = factor * town.max_speed_limit * duration
        off_map = None
        if rng.random() < config.off_map_probability:
            off_map = DRIVEWAY if rng.random() < config.driveway_fraction else PULL_OVER
        routes.append(
            build_route(
                town,
                rng,
                lane_id,
                index,
                reach + 60.0,
                factor,
                off_map,
                rng.uniform(*config.off_map_after),
                config,
            )
        )
    poses = []
    for lane_id, index in parked:
        tangent, right = polyline_normals(town.lanes[lane_id].centerline)
        offset = rng.uniform(*config.pull_over_offset)
        point = town.lanes[lane_id].centerline[index] + offset * right[index]
        poses.append((point, np.arctan2(tangent[index, 1], tangent[index, 0])))
    positions = np.array([p for p, _ in poses]).reshape(-1, 2)
    headings = np.array([h for _, h in poses])
    if config.halt_probability > 0:
        routes = [_with_halt(route, rng, config) for route in routes]
    return routes, positions, headings


def _random_lane_points(
    town: Town,
    rng: np.random.Generator,
    lane_ids: tuple[str, ...],
    count: int,
    min_distance: float,
    taken: list[np.ndarray],
    margin: int = 0,
) -> list[tuple[str, int]]:
    """``count`` (lane id, point index) picks on ``lane_ids`` (weighted by length), each at least
    ``min_distance`` metres from the others and from ``taken`` (extended in place)."""
    lengths = np.array([len(town.lanes[i].centerline) for i in lane_ids], dtype=np.float64)
    picks: list[tuple[str, int]] = []
    for _ in range(200 * count):
        if len(picks) == count:
            break
        lane_id = lane_ids[rng.choice(len(lane_ids), p=lengths / lengths.sum())]
        line = town.lanes[lane_id].centerline
        if len(line) <= 2 * margin + 2:
            continue
        index = int(rng.integers(margin, len(line) - 1 - margin))
        if all(np.linalg.norm(line[index] - other) >= min_distance for other in taken):
            picks.append((lane_id, index))
            taken.append(line[index])
    if len(picks) < count:
        raise ValueError(f"town {town.index}: no room for {count} vehicles {min_distance} m apart")
    return picks


def _with_halt(route: Route, rng: np.random.Generator, config: SyntheticTownConfig) -> Route:
    """``route`` with a halt, with probability ``config.halt_probability``: after a distance
    drawn from ``halt_after`` (at least :data:`HALT_START`), moved forward out of the
    :data:`HALT_CLEARANCE` of every connector and stop line, standing for a time drawn from
    ``halt_duration``; none where that leaves no room before the route's end."""
    if rng.random() >= config.halt_probability:
        return route
    arc = max(rng.uniform(*config.halt_after), HALT_START)
    duration = rng.uniform(*config.halt_duration)
    kept_clear = sorted(
        [(entry, exit_) for entry, exit_ in route.connector_spans]
        + [(stop, stop) for stop in route.stop_arcs]
    )
    for start, end in kept_clear:
        if start - HALT_CLEARANCE <= arc <= end + HALT_CLEARANCE:
            arc = end + HALT_CLEARANCE
    if arc > route.length - HALT_CLEARANCE:
        return route
    return replace(route, halt=(float(arc), float(duration)))
