"""Hand-built lane graphs and scenarios for tests."""

from __future__ import annotations

import numpy as np

from ptnet.data.geometry import resample_polyline
from ptnet.data.handbuilt import TURN_RADIUS, straight, t_junction_lanes, track
from ptnet.data.scenario import STOP_SIGN, Lane, Scenario, TrafficControl


def t_junction_scenario(
    future_lane: str = "right",
    dt: float = 0.1,
    history: int = 20,
    future: int = 60,
    speed: float = 8.0,
) -> Scenario:
    """One actor driving up the stem at ``speed`` and turning into ``future_lane``, with a stop
    sign at the end of the stem."""
    lanes = t_junction_lanes()
    route = np.concatenate(
        [
            lanes["stem"].centerline,
            lanes[future_lane].centerline[1:],
            lanes["east" if future_lane == "right" else "west"].centerline[1:],
        ]
    )
    stations = 60.0 + speed * dt * np.arange(-history, future + 1)
    positions = resample_polyline(route, stations)
    return Scenario(
        id="t-junction",
        log_id="log0",
        dt=dt,
        current_index=history,
        lanes=lanes,
        tracks=[track("car", positions, dt)],
        traffic_controls=[TrafficControl(STOP_SIGN, np.array([0.0, -TURN_RADIUS]), "stem")],
    )


def stem_scenario(
    speed: float, accel: float, dt: float = 0.1, history: int = 20, future: int = 60
) -> Scenario:
    """One actor driving up the stem of the T-junction at ``speed`` that holds ``accel``
    (m/s^2) over its future and stays on the stem."""
    lanes = t_junction_lanes()
    t = dt * np.arange(-history, future + 1)
    along = speed * t + 0.5 * accel * np.clip(t, 0, None) ** 2
    positions = np.stack([np.zeros_like(t), -95.0 + along], axis=-1)
    name = f"stem-{speed}-{accel}"
    return Scenario(
        id=name,
        log_id=name,
        dt=dt,
        current_index=history,
        lanes=lanes,
        tracks=[track("car", positions, dt)],
    )


def batch_of(scenarios: list[Scenario]):
    """The samples of ``scenarios`` (default sample config, 20 past / 60 future steps at
    0.1 s) as one Batch."""
    from ptnet.data.batch import Batch
    from ptnet.data.samples.builder import build_samples
    from ptnet.data.samples.config import SampleConfig

    samples = build_samples(scenarios, SampleConfig(), 20, 60, 0.1)
    return Batch.from_tensors(samples.tensors, slice(None)).trim_goals()


def junction_batch():
    """Four actors at the T-junction; left turners drive slower than right turners, so the
    inputs tell the two apart."""
    return batch_of(
        [
            t_junction_scenario(turn, speed=speed)
            for turn, speed in (("left", 6.0), ("left", 7.0), ("right", 8.5), ("right", 9.5))
        ]
    )


LANE_WIDTH = 3.5


def two_lane_road_lanes(length: float = 300.0) -> dict[str, Lane]:
    """A straight road along +x with two same-direction lanes: ``right`` at y = 0 and ``left`` at
    y = 3.5 m, neighbours of each other."""
    lanes = [
        Lane("right", straight((0, 0), (length, 0)), left_neighbours=("left",)),
        Lane("left", straight((0, LANE_WIDTH), (length, LANE_WIDTH)), right_neighbours=("right",)),
    ]
    return {lane.id: lane for lane in lanes}


def two_lane_scenario(
    lateral, dt: float = 0.1, history: int = 20, future: int = 60, speed: float = 10.0
) -> Scenario:
    """One actor at ``speed`` along the right lane of :func:`two_lane_road_lanes`; its lateral
    position (m, + left) at every step is ``lateral(time)`` with time 0 the current step."""
    times = dt * np.arange(-history, future + 1)
    positions = np.stack([50.0 + speed * times, lateral(times)], -1)
    return Scenario(
        id="two-lane",
        log_id="log0",
        dt=dt,
        current_index=history,
        lanes=two_lane_road_lanes(),
        tracks=[track("car", positions, dt)],
    )
