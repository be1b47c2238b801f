"""The synthetic town's drivers: per-vehicle driver and vehicle parameters, lane-keeping habits.

:func:`sample_drivers` draws each driver's IDM parameters, curve comfort, stop-line wait and
vehicle size (:class:`Drivers`); :func:`sample_lane_keeping` draws each driver's corner cutting
(a per-driver amount for left and right turns) and smooth Ornstein-Uhlenbeck lane drift
(per-driver std and time constant). All ranges come from the config; the lane-keeping ones from
``python -m ptnet.tasks.calibrate`` on real AV2 recordings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig


@dataclass(frozen=True)
class Drivers:
    """Per-vehicle driver and vehicle parameters, each an array ``[M]``.

    Attributes:
        desired_speed_factor: desired speed / speed limit.
        time_headway: IDM time gap, seconds.
        min_gap: IDM standstill gap, metres.
        max_acceleration: IDM maximum acceleration, m/s^2.
        comfortable_deceleration: IDM comfortable deceleration, m/s^2 (positive).
        lateral_acceleration_comfort: curve comfort, m/s^2.
        stop_wait: seconds standing at a stop line.
        wheelbase, front_overhang, rear_overhang: metres.
    """

    desired_speed_factor: np.ndarray
    time_headway: np.ndarray
    min_gap: np.ndarray
    max_acceleration: np.ndarray
    comfortable_deceleration: np.ndarray
    lateral_acceleration_comfort: np.ndarray
    stop_wait: np.ndarray
    wheelbase: np.ndarray
    front_overhang: np.ndarray
    rear_overhang: np.ndarray

    @property
    def length(self) -> np.ndarray:
        """``[M]`` bumper-to-bumper length, metres."""
        return self.wheelbase + self.front_overhang + self.rear_overhang


def sample_drivers(rng: np.random.Generator, count: int, config: SyntheticTownConfig) -> Drivers:
    """Draw ``count`` drivers from the ranges in ``config``."""
    names = (
        "desired_speed_factor",
        "time_headway",
        "min_gap",
        "max_acceleration",
        "comfortable_deceleration",
        "lateral_acceleration_comfort",
        "stop_wait",
        "wheelbase",
    )
    values = {name: rng.uniform(*getattr(config, name), size=count) for name in names}
    values["front_overhang"] = rng.uniform(*config.overhang, size=count)
    values["rear_overhang"] = rng.uniform(*config.overhang, size=count)
    return Drivers(**values)


def sample_lane_keeping(
    rng: np.random.Generator, count: int, steps: int, config: SyntheticTownConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Corner-cutting amounts ``[count, 2]`` (metres, left and right turns) and lane drift
    ``[count, steps]`` (metres, + left, every ``sim_dt``) of ``count`` drivers.

    The drift is an Ornstein-Uhlenbeck process passed through a first-order lag of the same
    time constant (so the lateral offset is smooth), with per-driver stationary standard
    deviation ``config.lane_drift_std`` and time constant ``config.lane_drift_time``, started
    from its stationary distribution.
    """
    corner_cut = np.stack(
        [
            rng.uniform(*config.corner_cut_left, size=count),
            rng.uniform(*config.corner_cut_right, size=count),
        ],
        axis=1,
    )
    std = rng.uniform(*config.lane_drift_std, size=count)
    tau = rng.uniform(*config.lane_drift_time, size=count)
    white = rng.standard_normal((steps + 1, count))
    decay = np.exp(-config.sim_dt / tau)
    # A lag of time constant tau halves the OU variance: drive it with sqrt(2) std.
    innovation = np.sqrt(2.0 * (1.0 - decay**2)) * std
    lag = config.sim_dt / tau
    driver = np.sqrt(2.0) * std * white[0]
    drift = np.empty((count, steps))
    drift[:, 0] = std * rng.standard_normal(count)
    for step in range(1, steps):
        driver = decay * driver + innovation * white[step]
        drift[:, step] = drift[:, step - 1] + lag * (driver - drift[:, step - 1])
    return corner_cut, drift
