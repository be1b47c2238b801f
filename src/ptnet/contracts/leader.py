"""The leader on each goal path: what the sample builder finds
(:func:`ptnet.data.samples.interaction.leaders_on_paths`) and the leader cap of the decoder
reads (:mod:`ptnet.models.decoders.leader_cap`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from torch import Tensor


class LeaderState(NamedTuple):
    """The nearest other actor ahead on each goal path at the current step (``[..., G]`` each;
    numpy arrays in the builder, tensors in a :class:`~ptnet.data.batch.Batch`): gap along the
    path from the actor (metres), its speed and acceleration along the path (m/s, m/s^2),
    present (bool). Without a leader (:func:`no_leaders`): gap ``leader_reach``, speed and
    acceleration 0, not present."""

    gap: np.ndarray | Tensor
    speed: np.ndarray | Tensor
    accel: np.ndarray | Tensor
    present: np.ndarray | Tensor


def no_leaders(shape: tuple[int, ...], reach: float) -> LeaderState:
    """``shape`` goal paths without a leader: gap ``reach`` metres, speed and acceleration 0."""
    zeros = np.zeros(shape)
    return LeaderState(np.full(shape, reach), zeros, zeros.copy(), np.zeros(shape, bool))
