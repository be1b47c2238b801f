"""The simulated vehicles' state at a sim step (:class:`Vehicles`) and the dynamics that move
it: the kinematic bicycle model about the rear axle (:func:`bicycle_step`).

The state's position is the rear-axle midpoint, the point whose velocity is along the heading,
so the vehicle has no lateral slip there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Vehicles:
    """The state of the ``M`` simulated vehicles at the start of a sim step.

    Attributes:
        x, y: ``[M]`` rear-axle midpoint, metres.
        heading: ``[M]`` yaw, radians (not wrapped).
        speed: ``[M]`` m/s, >= 0.
        arc: ``[M]`` arc length of the rear axle's foot on its path, metres.
        steer: ``[M]`` steering angle, radians.
        next_stop: ``[M]`` column of the next stop line in
            :attr:`~ptnet.data.sources.synthetic.longitudinal.Plan.stops`.
        waited: ``[M]`` seconds stood still at that stop line so far.
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    arc: np.ndarray
    steer: np.ndarray
    next_stop: np.ndarray
    waited: np.ndarray


def bicycle_step(
    vehicles: Vehicles, new_speed: np.ndarray, wheelbase: np.ndarray, dt: float
) -> None:
    """Move the kinematic bicycle (rear-axle reference) over one sim step of ``dt`` seconds at
    the mean of its speed and ``new_speed`` ``[M]`` (m/s), with the midpoint heading."""
    v = vehicles
    mean_speed = 0.5 * (v.speed + new_speed)
    yaw_rate = mean_speed * np.tan(v.steer) / wheelbase
    mid = v.heading + 0.5 * yaw_rate * dt
    v.x = v.x + mean_speed * np.cos(mid) * dt
    v.y = v.y + mean_speed * np.sin(mid) * dt
    v.heading = v.heading + yaw_rate * dt
    v.speed = new_speed
