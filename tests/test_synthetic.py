"""Tests of the synthetic town: road network, traffic realism, feasibility and determinism."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptnet.data.scenario import STOP_SIGN, VEHICLE, Scenario
from ptnet.data.sources.synthetic import (
    SyntheticTownConfig,
    build_town,
    generate_scenarios,
    moving_vehicle_samples,
    simulate_town_logs,
)
from ptnet.data.sources.synthetic.town import LEFT, RIGHT, ROAD, STRAIGHT, Town
from ptnet.metrics.feasibility import VIOLATION_KEYS, FeasibilityLimits, feasibility_violations

SMALL = SyntheticTownConfig(
    num_logs=2, vehicles_per_log=8, parked_per_log=2, log_duration=10.0, warmup=3.0, towns=2
)
"""Two short logs: enough for the per-scenario properties, built in well under a second."""

REALISM = SyntheticTownConfig(num_logs=6, log_duration=30.0, towns=3, off_map_probability=0.3)
"""Six full-length logs in three towns for the behaviour statistics."""

MARGINS = FeasibilityLimits(
    max_curvature=0.25,
    max_lateral_speed=0.5,
    max_centripetal_accel=7.0,
    min_traversal_accel=-8.0,
    max_traversal_accel=4.0,
)
"""Well inside the feasibility limits: the ground truth keeps this much margin."""


@pytest.fixture(scope="module")
def small_scenarios() -> list[Scenario]:
    return generate_scenarios(SMALL, seed=0)


@pytest.fixture(scope="module")
def realism():
    return simulate_town_logs(REALISM, seed=1)


def _arrays(scenarios: list[Scenario]) -> np.ndarray:
    return np.stack(
        [
            np.concatenate([t.position.ravel(), t.heading, t.velocity.ravel()])
            for s in scenarios
            for t in s.tracks
        ]
    )


def _lane_points(town: Town, kinds: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centerline points ``[Q, 2]``, unit directions ``[Q, 2]`` and lane ids ``[Q]``."""
    points, directions, ids = [], [], []
    for lane_id, lane in town.lanes.items():
        if town.kinds[lane_id] not in kinds:
            continue
        line = lane.centerline
        tangent = np.gradient(line, axis=0)
        points.append(line)
        directions.append(tangent / np.linalg.norm(tangent, axis=1, keepdims=True))
        ids.extend([lane_id] * len(line))
    return np.concatenate(points), np.concatenate(directions), np.array(ids)


def _nearest(
    queries: np.ndarray,
    points: np.ndarray,
    directions: np.ndarray | None = None,
    headings: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance to and index of the nearest point (aligned within 30 degrees when directions
    and headings are given) for each query ``[P, 2]``."""
    distance, index = np.empty(len(queries)), np.empty(len(queries), dtype=np.int64)
    for start in range(0, len(queries), 2048):
        chunk = slice(start, start + 2048)
        d2 = ((queries[chunk, None, :] - points[None]) ** 2).sum(-1)
        if directions is not None:
            unit = np.stack([np.cos(headings[chunk]), np.sin(headings[chunk])], -1)
            d2[unit @ directions.T < np.cos(np.radians(30))] = np.inf
        index[chunk] = np.argmin(d2, axis=1)
        distance[chunk] = np.sqrt(d2[np.arange(len(d2)), index[chunk]])
    return distance, index


def test_same_seed_same_scenarios_other_seed_differs(small_scenarios):
    again = generate_scenarios(SMALL, seed=0)
    assert [s.id for s in again] == [s.id for s in small_scenarios]
    np.testing.assert_array_equal(_arrays(again), _arrays(small_scenarios))
    other = generate_scenarios(SMALL, seed=1)
    assert not np.array_equal(_arrays(other)[:, :100], _arrays(small_scenarios)[:, :100])


def test_scenarios_have_configured_layout(small_scenarios):
    windows = len(SMALL.window_starts)
    assert windows == 2
    assert len(small_scenarios) == SMALL.num_logs * windows
    vehicles = SMALL.vehicles_per_log + SMALL.parked_per_log
    for index, scenario in enumerate(small_scenarios):
        log, w = divmod(index, windows)
        assert scenario.id == f"town{log % SMALL.towns}-log{log:04d}-w{w:02d}"
        assert scenario.log_id == f"log{log:04d}"
        assert scenario.dt == SMALL.dt
        assert scenario.current_index == SMALL.history_steps
        assert scenario.num_steps == SMALL.window_steps
        assert len(scenario.tracks) == vehicles
        assert all(t.type == VEHICLE and t.valid.all() for t in scenario.tracks)
        assert all(isinstance(lane_id, str) for lane_id in scenario.lanes)
        assert any(c.kind == STOP_SIGN for c in scenario.traffic_controls)
        Scenario(
            scenario.id,
            scenario.log_id,
            scenario.dt,
            scenario.current_index,
            scenario.lanes,
            scenario.tracks,
            scenario.traffic_controls,
        )


def test_history_is_noisy_current_and_future_are_true(small_scenarios):
    _, logs = simulate_town_logs(SMALL, seed=0)
    start = SMALL.window_starts[1]
    steps = slice(start, start + SMALL.window_steps)
    now = SMALL.history_steps
    for v, track in enumerate(small_scenarios[1].tracks):
        position, heading = logs.position[0, v, steps], logs.heading[0, v, steps]
        velocity = logs.speed[0, v, steps, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
        np.testing.assert_array_equal(track.position[now:], position[now:])
        np.testing.assert_allclose(track.heading[now:], heading[now:])
        np.testing.assert_allclose(track.velocity[now:], velocity[now:])
        error = np.linalg.norm(track.position[:now] - position[:now], axis=1)
        heading_error = np.abs(np.angle(np.exp(1j * (track.heading[:now] - heading[:now]))))
        if logs.parked[v]:
            assert 0.0 < error.max() < 0.1
            assert np.all(track.position[now:] == track.position[now])
            assert np.all(track.velocity[now:] == 0.0)
        else:
            assert 0.01 < error.mean() < 0.6
            assert 0.0 < heading_error.max() < 0.15


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_every_future_is_feasible(seed):
    scenarios = generate_scenarios(SMALL, seed)
    now = SMALL.history_steps
    position = torch.from_numpy(np.stack([[t.position for t in s.tracks] for s in scenarios]))
    heading = torch.from_numpy(np.stack([[t.heading for t in s.tracks] for s in scenarios]))
    future = (position[..., now + 1 :, :], heading[..., now + 1 :])
    current = (position[..., now, :], heading[..., now])
    for limits in (FeasibilityLimits(), MARGINS):
        violations = feasibility_violations(*future, *current, SMALL.dt, limits)
        for key in VIOLATION_KEYS:
            assert not violations[key].any(), f"{key} violated (seed {seed}, {limits})"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lane_graph_is_consistent(seed):
    town = build_town(0, SyntheticTownConfig(), np.random.default_rng(seed))
    lanes = town.lanes
    for lane_id, lane in lanes.items():
        assert lane.successors, f"{lane_id} is a dead end"
        assert 11.0 <= lane.speed_limit <= 17.0
        for successor in lane.successors:
            assert lane_id in lanes[successor].predecessors
            np.testing.assert_allclose(
                lanes[successor].centerline[0], lane.centerline[-1], atol=1e-9
            )
        for predecessor in lane.predecessors:
            assert lane_id in lanes[predecessor].successors
        for other in lane.left_neighbours:
            assert lane_id in lanes[other].right_neighbours
        for other in lane.right_neighbours:
            assert lane_id in lanes[other].left_neighbours
        spacing = np.linalg.norm(np.diff(lane.centerline, axis=0), axis=1)
        assert spacing.max() <= 2.0 and spacing.min() > 0.05
    kinds = set(town.kinds.values())
    assert kinds == {ROAD, LEFT, STRAIGHT, RIGHT}
    assert any(lane.left_neighbours for lane in lanes.values())
    stop_lanes = [c.lane_id for c in town.traffic_controls if c.kind == STOP_SIGN]
    assert stop_lanes
    for control in town.traffic_controls:
        assert town.kinds[control.lane_id] == ROAD
        np.testing.assert_allclose(control.position, lanes[control.lane_id].centerline[-1])


@pytest.mark.parametrize("seed", [0, 1])
def test_connectors_turn_from_the_right_lanes_with_realistic_radii(seed):
    town = build_town(0, SyntheticTownConfig(), np.random.default_rng(seed))
    for lane_id, kind in town.kinds.items():
        if kind == ROAD:
            continue
        (source,) = town.lanes[lane_id].predecessors
        (target,) = town.lanes[lane_id].successors
        line = np.concatenate(
            [
                town.lanes[source].centerline[-2:-1],
                town.lanes[lane_id].centerline,
                town.lanes[target].centerline[1:2],
            ]
        )
        tangent = np.diff(line, axis=0)
        heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
        turn = heading[-1] - heading[0]
        curvature = np.abs(np.diff(heading)) / np.linalg.norm(tangent[1:], axis=1)
        assert curvature.max() < 1 / 4.5
        if kind == STRAIGHT:
            assert abs(turn) < 0.03
            continue
        assert abs(abs(turn) - np.pi / 2) < 0.05 and np.sign(turn) == (1 if kind == LEFT else -1)
        radius = 1.0 / np.median(curvature[curvature > 0.02])
        siblings = [s for s in town.lanes[source].successors if town.kinds[s] == kind]
        primary = (
            not town.lanes[source].left_neighbours
            if kind == LEFT
            else not town.lanes[source].right_neighbours
        )
        if primary:
            low, high = (12.0, 18.0) if kind == LEFT else (6.0, 9.0)
            assert low - 0.3 <= radius <= high + 0.3, (lane_id, radius)
        else:  # a dual turn lane, only where the road offers no other way on
            straight = [s for s in town.lanes[source].successors if town.kinds[s] == STRAIGHT]
            assert not straight and siblings == [lane_id]


def test_vehicles_stop_fully_at_stop_signs(realism):
    towns, logs = realism
    crossings = 0
    for log, town_index in enumerate(logs.town_of_log):
        town = towns[town_index]
        for control in town.traffic_controls:
            line = town.lanes[control.lane_id].centerline
            direction = (line[-1] - line[-2]) / np.linalg.norm(line[-1] - line[-2])
            offset = logs.position[log] - control.position
            along = offset @ direction
            across = np.abs(offset[..., 0] * direction[1] - offset[..., 1] * direction[0])
            aligned = np.cos(logs.heading[log] - np.arctan2(direction[1], direction[0])) > 0.9
            for v, t in zip(*np.nonzero((along[:, :-1] < 0) & (along[:, 1:] >= 0)), strict=True):
                approach = (along[v, : t + 1] > -8.0) & (across[v, : t + 1] < 1.0)
                if not (aligned[v, t] and across[v, t] < 1.0 and (along[v, : t + 1] < -8).any()):
                    continue
                crossings += 1
                assert logs.speed[log, v, : t + 1][approach].min() < 0.05
    assert crossings >= 5


def test_some_vehicles_change_lanes_smoothly(realism):
    towns, logs = realism
    changes = 0
    driven = ~logs.parked
    for log, town_index in enumerate(logs.town_of_log):
        town = towns[town_index]
        points, directions, ids = _lane_points(town, (ROAD,))
        position = logs.position[log, driven, ::2]
        distance, index = _nearest(
            position.reshape(-1, 2), points, directions, logs.heading[log, driven, ::2].ravel()
        )
        lane = np.where(distance < 0.5, ids[index], "").reshape(position.shape[:2])
        travelled = np.concatenate(
            [
                np.zeros((len(position), 1)),
                np.cumsum(np.linalg.norm(np.diff(position, axis=1), axis=2), axis=1),
            ],
            axis=1,
        )
        for row, arc in zip(lane, travelled, strict=True):
            on_lane = np.flatnonzero(row != "")
            for t1, t2 in zip(on_lane[:-1], on_lane[1:], strict=True):
                here, there = row[t1], row[t2]
                if there in town.lanes[here].left_neighbours + town.lanes[here].right_neighbours:
                    changes += 1
                    assert arc[t2] - arc[t1] > 15.0, "a lane change is a smooth transition"
    assert changes >= 3
    assert logs.lane_changes.sum() >= changes


def test_some_vehicles_leave_the_map(realism):
    towns, logs = realism
    far = 0
    for log, town_index in enumerate(logs.town_of_log):
        points, _, _ = _lane_points(towns[town_index], (ROAD, LEFT, STRAIGHT, RIGHT))
        distance, _ = _nearest(logs.position[log, :, -1], points)
        assert np.all(distance[logs.parked] > 2.5)
        off = (distance > 2.5) & ~logs.parked
        assert np.all(logs.off_map[log][off] != ""), "only vehicles leaving the map end off it"
        far += int(off.sum())
    assert far >= 3


def test_speeds_respect_limits_and_nobody_reverses(realism):
    towns, logs = realism
    assert np.all(logs.speed >= 0.0)
    step = np.diff(logs.position, axis=2)
    forward = step[..., 0] * np.cos(logs.heading[:, :, :-1]) + step[..., 1] * np.sin(
        logs.heading[:, :, :-1]
    )
    assert forward.min() > -1e-6
    for log, town_index in enumerate(logs.town_of_log):
        town = towns[town_index]
        points, directions, ids = _lane_points(town, (ROAD,))
        limits = np.array([town.lanes[i].speed_limit for i in ids])
        queries = logs.position[log, ~logs.parked, ::5].reshape(-1, 2)
        speed = logs.speed[log, ~logs.parked, ::5].ravel()
        distance, index = _nearest(
            queries, points, directions, logs.heading[log, ~logs.parked, ::5].ravel()
        )
        on_road = distance < 1.0
        assert np.all(speed[on_road] <= 1.3 * limits[index[on_road]])
    moving = logs.speed[:, ~logs.parked]
    assert np.median(moving) > 3.0
    assert np.percentile(moving, 95) > 9.0


def test_most_driven_vehicles_move_in_each_window(small_scenarios):
    assert moving_vehicle_samples(small_scenarios) >= 0.6 * len(small_scenarios) * 8


HALTING = SyntheticTownConfig(
    num_logs=3,
    log_duration=30.0,
    towns=2,
    off_map_probability=0.0,
    halt_probability=0.5,
    halt_after=(0.0, 40.0),
    halt_duration=(100.0, 100.0),
)
"""Half the vehicles halt early in their lane and stand beyond the end of the log."""


def test_halted_vehicles_stand_in_their_lane_and_the_traffic_behind_them_queues():
    towns, logs = simulate_town_logs(HALTING, seed=0)
    assert logs.halted.any() and not logs.halted[:, logs.parked].any()
    standing = (logs.speed[..., -50:] < 0.05).all(-1)  # the last 5 s of the log
    others = ~logs.halted & ~logs.parked[None]
    # a halt outlasting the log ends it standing (unless moved so far along the route, out of
    # the clearance of junctions and stop lines, that the log ends before it is reached)
    assert standing[logs.halted].mean() >= 0.9 > 0.5 > standing[others].mean()
    queued = 0
    for log, town_index in enumerate(logs.town_of_log):
        town = towns[town_index]
        points, _, ids = _lane_points(town, (ROAD,))
        halted = np.flatnonzero(logs.halted[log] & standing[log])
        distance, index = _nearest(logs.position[log, halted, -1], points)
        assert np.all(distance < 1.5), "halted in the lane, not at the kerb"
        for lane in set(ids[index]):
            centre = logs.position[log, :, -1]
            near, lane_index = _nearest(centre, points)
            behind = (ids[lane_index] == lane) & (near < 1.5) & ~logs.halted[log]
            queued += int((behind & standing[log]).sum())
    assert queued >= 1, "some vehicle stands behind a halted one"


def test_a_halt_probability_outside_zero_one_is_refused_by_name():
    with pytest.raises(ValueError, match="halt_probability"):
        SyntheticTownConfig(halt_probability=1.5)
