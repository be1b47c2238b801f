"""The constant-velocity baseline: the physics floor every learned model must beat."""

from __future__ import annotations

from torch import nn

from ptnet.config_checks import require_at_least
from ptnet.data.batch import Batch
from ptnet.models.fallback import kinematic_modes
from ptnet.models.prediction import Prediction


class ConstantVelocity(nn.Module):
    """The actor keeps its current speed and heading (straight along +x): the most probable
    mode; with ``modes > 1`` a ladder of constant accelerations around it fills the
    benchmark's K (:func:`~ptnet.models.fallback.kinematic_modes`).

    Args:
        future_steps: T, number of predicted steps.
        dt: seconds between steps.
        modes: K, the modes per actor.
    """

    def __init__(self, future_steps: int, dt: float, modes: int = 1):
        super().__init__()
        require_at_least("modes", modes, 1)
        self.future_steps = future_steps
        self.dt = dt
        self.modes = modes

    def forward(self, batch: Batch) -> Prediction:
        return kinematic_modes(
            "constant_velocity", batch.current_speed, self.dt, self.future_steps, self.modes
        )
