"""Interaction features: the nearest other actor ahead on each goal path, at the current step.

The paper's inputs hold the actor, its past and the map; no other actor. These features add,
per goal path, the tracked actor nearest ahead along it: the gap (metres along the path from
the actor), its speed and acceleration along the path, and whether there is one. An actor is
on a path when its current position lies within ``leader_lateral`` of it, ahead of the actor
and within ``leader_reach`` along it. Only the current step and the past are read (the
acceleration is the change of the speed along the path over the last ``accel_dt`` seconds), so
a sample built from a scenario whose future is unknown gets the same features.
"""

from __future__ import annotations

import numpy as np

from ptnet.data.geometry import project_onto_polylines


def leaders_on_paths(
    paths: np.ndarray,
    mask: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    past_velocity: np.ndarray,
    behind: float,
    reach: float,
    lateral: float,
    accel_dt: float,
) -> np.ndarray:
    """The nearest actor ahead on each of one actor's goal paths.

    Args:
        paths: ``[G, P, 2]`` goal paths in the actor frame, metres, starting ``behind`` metres
            behind the actor.
        mask: ``[G]`` real paths (padding gets no leader).
        position / velocity: ``[N, 2]`` the other actors' current positions (metres) and
            velocities (m/s) in the actor frame.
        past_velocity: ``[N, 2]`` their velocities ``accel_dt`` seconds earlier (NaN where not
            observed: acceleration 0).
        behind / reach / lateral: metres (module docstring).
        accel_dt: seconds.

    Returns:
        ``[G, 4]``: gap along the path (metres; ``reach`` without a leader), the leader's speed
        along the path (m/s) and its acceleration (m/s^2; both 0 without one), has-leader.
    """
    features = np.zeros((len(paths), 4))
    features[:, 0] = reach
    if len(position) == 0 or not mask.any():
        return features
    goals = len(paths)
    along, cross, heading = project_onto_polylines(
        np.broadcast_to(position[None], (goals, *position.shape)), paths
    )
    gap = along - behind
    length = np.linalg.norm(np.diff(paths, axis=1), axis=-1).sum(-1)
    on_path = (
        (gap > 0)
        & (gap <= reach)
        & (along <= length[:, None])
        & (np.abs(cross) <= lateral)
        & mask[:, None]
    )
    tangent = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # [G, N, 2]
    speed = np.einsum("gnk,nk->gn", tangent, velocity)
    past = np.einsum("gnk,nk->gn", tangent, past_velocity)
    accel = np.where(np.isfinite(past), (speed - past) / accel_dt, 0.0)
    nearest = np.where(on_path, gap, np.inf).argmin(-1)
    has = on_path.any(-1)
    rows = np.arange(goals)
    features[has, 0] = gap[rows, nearest][has]
    features[has, 1] = speed[rows, nearest][has]
    features[has, 2] = accel[rows, nearest][has]
    features[:, 3] = has
    return features
