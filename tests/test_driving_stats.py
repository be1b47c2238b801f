"""Driving statistics on hand-built tracks with known offsets, accelerations and lane changes."""

from __future__ import annotations

import numpy as np
import pytest

from ptnet.data.scenario import Lane
from ptnet.tools.calibration.driving_stats import (
    LaneMatcher,
    count_lane_changes,
    driving_statistics,
    measure_drive,
    smooth_motion,
)

DT = 0.1


def _straight_lanes() -> dict[str, Lane]:
    """Two parallel eastbound lanes 3.5 m apart (``a`` at y = 0, ``b`` to its left)."""
    x = np.linspace(-50.0, 250.0, 31)
    return {
        "a": Lane("a", np.stack([x, np.zeros_like(x)], 1), left_neighbours=("b",)),
        "b": Lane("b", np.stack([x, np.full_like(x, 3.5)], 1), right_neighbours=("a",)),
    }


def test_straight_track_at_known_offset_has_that_offset_and_no_drift():
    t = np.arange(100) * DT
    position = np.stack([10.0 * t, np.full_like(t, -0.4)], 1)
    stats = driving_statistics([measure_drive(position, DT, LaneMatcher(_straight_lanes()))])
    assert stats["offset straight (+left)"].mean == pytest.approx(-0.4, abs=1e-6)
    assert stats["offset straight (+left)"].count == 100
    assert stats["vehicle offset std"].mean == pytest.approx(0.0, abs=1e-6)
    assert stats["offset left (+left)"].count == 0
    assert stats["longitudinal accel"].mean == pytest.approx(0.0, abs=1e-6)
    assert stats["lane changes per km"].count == 0


def test_arc_at_known_radius_and_speed_gives_v_squared_over_r():
    radius, speed = 20.0, 8.0
    angle = speed / radius * np.arange(80) * DT
    position = radius * np.stack([np.sin(angle), 1.0 - np.cos(angle)], 1)
    motion = smooth_motion(position, DT)
    assert motion.lateral_accel == pytest.approx(speed**2 / radius, rel=0.02)
    assert motion.curvature == pytest.approx(1.0 / radius, rel=0.02)
    inner = (radius - 0.3) * np.stack([np.sin(angle), 1.0 - np.cos(angle)], 1) + [0.0, 0.3]
    stats = driving_statistics(
        [measure_drive(position, DT, LaneMatcher({"arc": Lane("arc", inner)}))]
    )
    # The lane runs 0.3 m inside the track (to its left): the track is 0.3 m right of it.
    assert stats["offset left (+left)"].count == 80
    assert stats["offset left (+left)"].mean == pytest.approx(-0.3, abs=0.01)
    assert stats["|lateral accel| in turns"].mean == pytest.approx(3.2, rel=0.01)


def test_known_constant_jerk_is_recovered():
    jerk, a0, v0 = 0.5, -1.0, 12.0
    t = np.arange(60) * DT
    x = v0 * t + a0 * t**2 / 2 + jerk * t**3 / 6
    motion = smooth_motion(np.stack([x, np.zeros_like(x)], 1), DT)
    assert motion.jerk == pytest.approx(np.full_like(t, jerk), abs=1e-6)
    assert motion.accel == pytest.approx(a0 + jerk * t, abs=1e-6)


def test_lane_change_over_two_lane_road_counts_once_per_km_driven():
    t = np.arange(150) * DT
    shift = 3.5 / (1.0 + np.exp(-(t - 7.5) * 2.0))  # smooth change from lane a into b
    position = np.stack([10.0 * t, shift], 1)
    drive = measure_drive(position, DT, LaneMatcher(_straight_lanes()))
    assert drive.lane_changes == 1
    stats = driving_statistics([drive])
    assert stats["lane changes per km"].mean == pytest.approx(1.0 / (drive.distance / 1000.0))
    assert drive.distance == pytest.approx(149.0 * DT * 10.0 + 10.0 * DT, rel=0.02)


def test_jitter_across_a_lane_boundary_is_no_lane_change():
    lanes = np.array([0, 0, 0] * 5 + [1, 0] * 4 + [0] * 12)
    assert count_lane_changes(lanes, {0: {1}, 1: {0}}) == 0
    assert count_lane_changes(np.array([0] * 12 + [-1] * 3 + [1] * 12), {0: {1}}) == 1
