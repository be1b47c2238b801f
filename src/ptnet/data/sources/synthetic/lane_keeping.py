"""Lateral control of the simulated vehicles: rear-axle lane keeping within steering limits.

The command (:func:`_lane_keeping_steer`) is the curvature feed-forward ``atan(wheelbase k)``
plus the rear axle's heading error and a Stanley-like cross-track term
``-atan(gain e / (1 + v))``, so that without offsets the rear axle stays on the path, in steady
turns too (the curvature is counted once). The reference is shifted sideways by each driver's
behaviour: the path's corner-cutting offset plus the driver's lane drift, together within
``max_lane_offset``. :func:`limited_steer` limits the steering angle and rate, the angle also by
the grip limit ``max_lateral_acceleration / v^2``.
"""

from __future__ import annotations

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.drivers import Drivers
from ptnet.data.sources.synthetic.reference_paths import PathSampler
from ptnet.data.sources.synthetic.vehicles import Vehicles

STANLEY_SOFTENING = 1.0
"""Speed (m/s) added to the cross-track term's denominator so it stays finite at rest."""


def limited_steer(
    vehicles: Vehicles,
    drift: np.ndarray,
    sampler: PathSampler,
    drivers: Drivers,
    config: SyntheticTownConfig,
) -> np.ndarray:
    """Steering angle ``[M]`` (radians) after one sim step: the lane-keeping command (with this
    step's ``drift`` ``[M]``, metres) within the steering rate, the steering angle limit and
    the grip limit ``atan(wheelbase a_lat / v^2)``."""
    v, wheelbase = vehicles, drivers.wheelbase
    command = _lane_keeping_steer(
        v.x, v.y, v.heading, v.speed, v.arc, drift, sampler, wheelbase, config
    )
    grip = np.arctan(wheelbase * config.max_lateral_acceleration / np.maximum(v.speed**2, 1e-6))
    limit = np.minimum(config.max_steering_angle, grip)
    max_rate = config.max_steering_rate * config.sim_dt
    return np.clip(v.steer + np.clip(command - v.steer, -max_rate, max_rate), -limit, limit)


def _lane_keeping_steer(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    arc: np.ndarray,
    drift: np.ndarray,
    sampler: PathSampler,
    wheelbase: np.ndarray,
    config: SyntheticTownConfig,
) -> np.ndarray:
    """Commanded steering angle ``[M]`` (radians) of the rear-axle lane-keeping law.

    The reference is the path at rear-axle arc length ``arc`` shifted to the left by
    ``clip(cut + drift, -max_lane_offset, max_lane_offset)`` (metres). With ``e`` the rear
    axle's cross-track error to it (+ left), ``psi_e`` the heading error to its tangent and
    ``k`` its curvature, the command is ``atan(wheelbase k) + psi_e - atan(gain e / (1 + v))``:
    the kinematic bicycle turns its rear axle at curvature ``tan(steer) / wheelbase``, so on the
    reference (``e = psi_e = 0``) the feed-forward alone holds it there, in steady turns too.
    """
    paths = sampler.paths
    where = sampler.locate(arc)
    path_heading = sampler.at(paths.heading, where)
    curvature = sampler.at(paths.curvature, where)
    lateral = np.cos(path_heading) * (y - sampler.at(paths.y, where)) - np.sin(path_heading) * (
        x - sampler.at(paths.x, where)
    )
    limit = config.max_lane_offset
    offset = np.clip(sampler.at(paths.cut, where) + drift, -limit, limit)
    slope = sampler.at(paths.cut_slope, where)
    reference_curvature = curvature / np.maximum(1.0 - curvature * offset, 0.5)
    heading_error = np.angle(np.exp(1j * (path_heading + np.arctan(slope) - heading)))
    return (
        np.arctan(wheelbase * reference_curvature)
        + heading_error
        - np.arctan(config.stanley_gain * (lateral - offset) / (STANLEY_SOFTENING + speed))
    )
