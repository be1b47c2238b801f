"""Stopped vehicles and their followers on hand-built tracks along a straight lane."""

from __future__ import annotations

import numpy as np
import pytest

from ptnet.data.scenario import Lane
from ptnet.tools.calibration.driving_stats import LaneMatcher
from ptnet.tools.calibration.stopped_leaders import (
    LanePaths,
    VehicleTracks,
    measure_record,
    moves_off_within,
    stopped_statistics,
)

DT = 0.1
LEADER_X = 100.0
FOLLOWER_SPEED, FOLLOWER_DECEL, STOP_BEHIND = 8.0, 2.1, 10.0
STOPPING_DISTANCE = FOLLOWER_SPEED**2 / (2 * FOLLOWER_DECEL)  # 15.24 m
FIRST_GAP = STOP_BEHIND + STOPPING_DISTANCE
MOVING_FOLLOWER_STEPS = 34
"""The braking follower is faster than 1 m/s at steps 0..33 (1.07 m/s at 3.3 s)."""


def _lanes() -> dict[str, Lane]:
    """Eastbound lane ``a`` (y = 0, x in [-50, 100]) leading into ``c`` (x in [100, 300])."""
    a = np.stack([np.linspace(-50.0, 100.0, 16), np.zeros(16)], 1)
    c = np.stack([np.linspace(100.0, 300.0, 21), np.zeros(21)], 1)
    return {"a": Lane("a", a, successors=("c",)), "c": Lane("c", c, predecessors=("a",))}


def _vehicles(x: np.ndarray, y: np.ndarray, ego: list[bool] | None = None) -> VehicleTracks:
    """Eastbound vehicles at positions ``x`` ``[N, T]`` and ``y`` ``[N]`` (metres)."""
    position = np.stack([x, np.broadcast_to(np.asarray(y)[:, None], x.shape)], -1)
    return VehicleTracks(
        position=position,
        heading=np.zeros(x.shape),
        velocity=np.gradient(position, DT, axis=1),
        valid=np.ones(x.shape, bool),
        ego=np.array(ego or [False] * len(x)),
        dt=DT,
    )


def _braking_follower(t: np.ndarray) -> np.ndarray:
    """x ``[T]`` of a vehicle braking at a constant rate to stand STOP_BEHIND behind the leader."""
    stop_time = FOLLOWER_SPEED / FOLLOWER_DECEL
    driven = np.minimum(t, stop_time)
    return LEADER_X - FIRST_GAP + FOLLOWER_SPEED * driven - FOLLOWER_DECEL * driven**2 / 2


def _measure(vehicles: VehicleTracks):
    lanes = _lanes()
    return measure_record(vehicles, LaneMatcher(lanes), LanePaths(lanes))


def _never_moving_leader_record(steps: int = 60):
    """A leader standing in the lane for the whole record, a follower braking towards it, a
    car parked 3 m right of the lane and a standing ego vehicle behind them all."""
    t = np.arange(steps) * DT
    x = np.stack(
        [np.full_like(t, LEADER_X), _braking_follower(t), np.full_like(t, 60.0), np.zeros_like(t)]
    )
    return _measure(_vehicles(x, np.array([0.2, 0.0, -3.0, 0.0]), [False, False, False, True]))


def _leader_moving_off_after_2_s_record():
    """A leader standing for 2 s and then accelerating at 2 m/s^2, a follower at a constant
    5 m/s starting 40 m behind it."""
    t = np.arange(100) * DT
    pulling = np.maximum(t - 2.0, 0.0)
    x = np.stack([LEADER_X + pulling**2, LEADER_X - 40.0 + 5.0 * t])
    return _measure(_vehicles(x, np.zeros(2)))


def test_stationary_share_counts_the_car_standing_in_the_lane_not_the_parked_or_ego_one():
    record = _never_moving_leader_record()
    assert len(record.top_speed) == 3  # the ego vehicle is no candidate
    stats = stopped_statistics([record])
    stationary = stats["stationary (< 0.5 m/s, >= 5 s seen)"]
    assert (stationary.hits, stationary.total) == (2, 3)
    in_lane = stats["of them in a lane (<= 1.5 m)"]
    assert (in_lane.hits, in_lane.total) == (1, 2)
    # Distances to the centreline's points every 0.25 m: within 0.125 m along the lane.
    assert record.lane_distance == pytest.approx([0.2, 0.0, 3.0], abs=0.13)


def test_record_shorter_than_5_s_has_no_stationary_candidates():
    assert len(_never_moving_leader_record(steps=49).top_speed) == 0


def test_every_moving_step_of_the_braking_follower_is_an_event_with_its_gap():
    events = _never_moving_leader_record().events
    assert events.follower_steps == MOVING_FOLLOWER_STEPS
    assert len(events.step) == MOVING_FOLLOWER_STEPS
    assert set(events.leader) == {0} and set(events.follower) == {1}
    t = events.step * DT
    travelled = FOLLOWER_SPEED * t - FOLLOWER_DECEL * t**2 / 2
    assert events.gap == pytest.approx(FIRST_GAP - travelled, abs=1e-6)
    assert events.follower_speed == pytest.approx(FOLLOWER_SPEED - FOLLOWER_DECEL * t, abs=1e-6)
    assert np.median(events.follower_accel) == pytest.approx(-FOLLOWER_DECEL, abs=1e-6)
    required = stopped_statistics([_never_moving_leader_record()])[
        "required decel v^2/2(gap-7) (m/s^2)"
    ]
    speed, gap = FOLLOWER_SPEED - FOLLOWER_DECEL * t, FIRST_GAP - travelled
    assert required.count == MOVING_FOLLOWER_STEPS
    assert required.median == pytest.approx(np.median(speed**2 / (2 * (gap - 7.0))))
    assert required.p90 < FOLLOWER_SPEED**2 / (2 * (FIRST_GAP - 7.0))  # 1.75 m/s^2 at first


def test_leader_on_the_successor_lane_is_followed_along_the_rolled_forward_path():
    t = np.arange(30) * DT
    x = np.stack([np.full_like(t, 130.0), 80.0 + 5.0 * t])
    events = _measure(_vehicles(x, np.array([-1.0, 0.0]))).events
    assert len(events.step) == 30
    assert events.gap == pytest.approx(50.0 - 5.0 * t, abs=1e-6)


def test_only_a_vehicle_on_the_path_facing_along_it_and_within_60_m_leads():
    t = np.arange(30) * DT
    follower = 30.0 + 5.0 * t
    x = np.stack([np.full_like(t, 80.0), np.full_like(t, 70.0), np.full_like(t, 99.95), follower])
    vehicles = _vehicles(x, np.array([1.8, 0.0, 0.0, 0.0]))  # vehicle 0 is 1.8 m off the lane
    heading = vehicles.heading.copy()
    heading[1] = np.pi  # vehicle 1 stands in the lane facing the follower
    events = _measure(VehicleTracks(**{**vars(vehicles), "heading": heading})).events
    assert events.follower_steps == 30
    # Vehicle 2 comes within 60 m (59.95 m) at 2 s, when the follower reaches x = 40.
    np.testing.assert_array_equal(events.step, np.arange(20, 30))
    assert set(events.leader) == {2}
    assert events.gap == pytest.approx(99.95 - follower[20:], abs=1e-6)


def test_move_off_share_counts_the_leader_leaving_after_2_s_and_censors_at_the_record_end():
    never, leaving = _never_moving_leader_record(), _leader_moving_off_after_2_s_record()
    assert len(leaving.events.step) > 0
    assert np.all(leaving.events.moves_off[3.0] == 1.0)
    # Never moving, 6 s record: 0 within 3 s up to step 29, censored from step 30 on.
    expected = np.where(never.events.step + 30 >= 60, np.nan, 0.0)
    np.testing.assert_array_equal(never.events.moves_off[3.0], expected)
    assert np.isnan(never.events.moves_off[6.0]).all()
    stats = stopped_statistics([never, leaving])
    within_3 = stats["leader moving again within 3 s"]
    assert within_3.censored == MOVING_FOLLOWER_STEPS - 30
    assert within_3.total == 30 + len(leaving.events.step)
    assert within_3.hits == len(leaving.events.step)
    assert within_3.leaders == 2
    assert stats["leader moving again within 6 s"].total == len(leaving.events.step)


def test_moves_off_within_a_window_or_censored_at_the_end():
    speed = np.zeros((1, 10))
    speed[0, 6] = 2.0
    vehicle = np.zeros(4, int)
    moved = moves_off_within(speed, vehicle, np.array([2, 3, 6, 7]), 3)
    # (2, 5]: no; (3, 6]: yes; (6, 9]: no; (7, 10] passes the last step 9: censored.
    np.testing.assert_array_equal(moved, [0.0, 1.0, 0.0, np.nan])
