"""The town's rear-axle lane keeping: on the path in steady turns, offsets where drawn."""

from __future__ import annotations

import numpy as np
import pytest

from ptnet.data.sources.synthetic import SyntheticTownConfig, simulation
from ptnet.data.sources.synthetic.drivers import sample_drivers, sample_lane_keeping
from ptnet.data.sources.synthetic.longitudinal import Plan
from ptnet.data.sources.synthetic.reference_paths import resample_paths
from ptnet.data.sources.synthetic.routes import Route

CONFIG = SyntheticTownConfig(
    num_logs=1, vehicles_per_log=1, parked_per_log=0, log_duration=40.0, warmup=0.0
)


def _steady_offset(radius: float, cut: float) -> float:
    """Mean distance (metres, + inside) of the rear axle from a left arc of ``radius`` over
    its steady part (45 to 135 degrees into a half circle, after 80 m straight)."""
    lead = np.arange(-80.0, 0.0, 1.0)
    angle = np.linspace(0.0, np.pi, int(radius * np.pi) * 4 + 2)
    points = np.concatenate(
        [
            np.stack([lead, np.zeros_like(lead)], 1),
            radius * np.stack([np.sin(angle), 1.0 - np.cos(angle)], 1),
        ]
    )
    route = Route(
        points=points,
        speed_limit=np.full(len(points), 8.0),
        stop_arcs=np.zeros(0),
        connectors=(),
        connector_spans=np.zeros((0, 2)),
        off_map=None,
        lane_changes=0,
    )
    drivers = sample_drivers(np.random.default_rng(0), 1, CONFIG)
    paths = resample_paths([route], drivers, np.array([[cut, cut]]), CONFIG)
    plan = Plan(
        stops=np.full((1, 1), np.inf),
        waits=np.zeros((1, 1)),
        span_id=np.zeros((1, 1), dtype=int),
        span_entry=np.full((1, 1), np.inf),
        span_exit=np.full((1, 1), np.inf),
        conflict=np.zeros((1, 1), dtype=bool),
        initial_speed=np.ones(1),
    )
    drift = np.zeros((1, CONFIG.sim_steps))
    x, y, _, _ = (a[0] for a in simulation._run(paths, drivers, plan, drift, 1, CONFIG))
    around = np.arctan2(x, radius - y)
    steady = (around > np.pi / 4) & (around < 3 * np.pi / 4) & (x > 0.0)
    assert steady.sum() > 10
    return float(np.mean(radius - np.hypot(x[steady], y[steady] - radius)))


@pytest.mark.parametrize("radius", [6.0, 9.0, 15.0])
def test_rear_axle_stays_on_the_path_in_steady_turns(radius):
    # The old front-axle law with curvature feed-forward ran 1.2 to 2.2 m inside these arcs.
    assert abs(_steady_offset(radius, cut=0.0)) < 0.03


def test_corner_cut_moves_the_rear_axle_inside_by_the_drawn_amount():
    assert _steady_offset(9.0, cut=0.5) == pytest.approx(0.5, abs=0.05)


def test_lane_drift_has_the_drawn_spread_and_is_smooth():
    config = SyntheticTownConfig(lane_drift_std=(0.3, 0.3), lane_drift_time=(3.0, 3.0))
    _, drift = sample_lane_keeping(np.random.default_rng(1), 400, 3000, config)
    assert drift.std() == pytest.approx(0.3, rel=0.1)
    lateral_speed = np.diff(drift, axis=1) / config.sim_dt
    assert np.percentile(np.abs(lateral_speed), 99) < 0.5
