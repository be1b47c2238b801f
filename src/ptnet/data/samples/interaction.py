"""Interaction features, per goal path, from the other actors at the current step.

The paper's inputs hold the actor, its past and the map; no other actor. These features add,
per goal path:

* the leader (:func:`leaders_on_paths`, a :class:`~ptnet.contracts.leader.LeaderState`): the
  tracked actor nearest ahead along the path, its gap (metres along the path from the actor),
  its speed and acceleration along the path, and whether there is one. An actor is on a path
  when its current position lies within ``leader_lateral`` of it, ahead of the actor and
  within ``leader_reach`` along it.
* the junction conflict (:func:`conflicts_on_paths`): where the map marks intersection lanes
  (:attr:`ptnet.data.scenario.Lane.in_intersection`), the path's conflict area is its first
  stretch over them ahead of the actor. The features are the distance to it, whether there is
  one, and whether another actor, not driving along the path, is in it or enters it within
  ``conflict_horizon`` seconds at its current velocity, and how soon.

Only the current step and the past are read (the acceleration is the change of the speed along
the path over the last ``accel_dt`` seconds; the conflict extrapolates the current velocity),
so a sample built from a scenario whose future is unknown gets the same features.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ptnet.contracts.leader import LeaderState, no_leaders
from ptnet.data.geometry import project_onto_polylines


class OnPaths(NamedTuple):
    """The other actors projected onto one actor's goal paths (:func:`project_onto_paths`).

    Attributes:
        along: ``[G, N]`` arc length of each projection, metres from the path's first point.
        cross: ``[G, N]`` signed distance from the path, metres (+ left).
        tangent: ``[G, N, 2]`` the path's unit direction there.
    """

    along: np.ndarray
    cross: np.ndarray
    tangent: np.ndarray


def project_onto_paths(paths: np.ndarray, position: np.ndarray) -> OnPaths:
    """The other actors' positions ``[N, 2]`` projected onto the goal paths ``[G, P, 2]``
    (both in the actor frame), once for both feature groups."""
    along, cross, heading = project_onto_polylines(
        np.broadcast_to(position[None], (len(paths), *position.shape)), paths
    )
    return OnPaths(along, cross, np.stack([np.cos(heading), np.sin(heading)], axis=-1))


def leaders_on_paths(
    paths: np.ndarray,
    mask: np.ndarray,
    on_paths: OnPaths,
    velocity: np.ndarray,
    past_velocity: np.ndarray,
    behind: float,
    reach: float,
    lateral: float,
    accel_dt: float,
) -> LeaderState:
    """The nearest actor ahead on each of one actor's goal paths, ``[G]`` each.

    Args:
        paths: ``[G, P, 2]`` goal paths in the actor frame, metres, starting ``behind`` metres
            behind the actor.
        mask: ``[G]`` real paths (padding gets no leader).
        on_paths: the other actors' current positions projected onto ``paths``.
        velocity: ``[N, 2]`` their current velocities (m/s) in the actor frame.
        past_velocity: ``[N, 2]`` their velocities ``accel_dt`` seconds earlier (NaN where not
            observed: acceleration 0).
        behind / reach / lateral: metres (module docstring).
        accel_dt: seconds.
    """
    leaders = no_leaders((len(paths),), reach)
    if len(velocity) == 0 or not mask.any():
        return leaders
    along, cross, tangent = on_paths
    gap = along - behind
    length = np.linalg.norm(np.diff(paths, axis=1), axis=-1).sum(-1)
    on_path = (
        (gap > 0)
        & (gap <= reach)
        & (along <= length[:, None])
        & (np.abs(cross) <= lateral)
        & mask[:, None]
    )
    speed = np.einsum("gnk,nk->gn", tangent, velocity)
    past = np.einsum("gnk,nk->gn", tangent, past_velocity)
    accel = np.where(np.isfinite(past), (speed - past) / accel_dt, 0.0)
    nearest = np.where(on_path, gap, np.inf).argmin(-1)[:, None]
    has = on_path.any(-1)

    def of_nearest(values: np.ndarray, without: np.ndarray) -> np.ndarray:
        return np.where(has, np.take_along_axis(values, nearest, -1)[:, 0], without)

    return LeaderState(
        of_nearest(gap, leaders.gap),
        of_nearest(speed, leaders.speed),
        of_nearest(accel, leaders.accel),
        has,
    )


CONFLICT_TIME_STEP = 0.25
"""Seconds between the constant-velocity positions tested against a conflict area."""
ALONG_PATH_HEADING = np.pi / 4
"""An actor on the path moving within this angle (radians) of its direction drives along it
(a leader or a follower, not a conflict)."""
STOPPED_SPEED = 0.5
"""m/s; a stopped actor standing on the path is its leader's business, not a conflict."""


def conflicts_on_paths(
    paths: np.ndarray,
    areas: np.ndarray,
    on_paths: OnPaths,
    position: np.ndarray,
    velocity: np.ndarray,
    behind: float,
    reach: float,
    lateral: float,
    horizon: float,
    radius: float,
) -> np.ndarray:
    """The other actors about to enter each of one actor's junction conflict areas.

    Args:
        paths: ``[G, P, 2]`` goal paths in the actor frame, metres, starting ``behind`` metres
            behind the actor.
        areas: ``[G, 2]`` start and end of each path's conflict area, metres along the path
            from its first point; NaN where the path has none.
        on_paths: the other actors' current positions projected onto ``paths``.
        position / velocity: ``[N, 2]`` the other actors' current positions (metres) and
            velocities (m/s) in the actor frame.
        behind / reach / lateral: metres (module docstring); ``reach`` is the distance given
            to a path without an area.
        horizon: seconds of constant-velocity motion tested.
        radius: metres from the path's centerline within the area that count as in it.

    Returns:
        ``[G, 4]``: distance from the actor to the area along the path (metres; 0 inside it,
        ``reach`` without an area), has-area, seconds until the first other actor is in the
        area (0: one is in it now; ``horizon`` without one), has-conflicting-actor.
    """
    features = np.zeros((len(paths), 4))
    features[:, 0] = reach
    features[:, 2] = horizon
    with_area = np.flatnonzero(np.isfinite(areas[:, 0]))
    features[with_area, 0] = np.maximum(areas[with_area, 0] - behind, 0.0)
    features[with_area, 1] = 1.0
    if len(position) == 0 or len(with_area) == 0:
        return features
    along_path = _drives_along(on_paths, with_area, velocity, lateral)
    times = np.arange(0.0, horizon + 1e-9, CONFLICT_TIME_STEP)
    moved = (position[:, None] + velocity[:, None] * times[:, None]).reshape(-1, 2)
    stretches, start, end = _area_stretches(paths[with_area], areas[with_area])
    along, cross, _ = project_onto_polylines(
        np.broadcast_to(moved[None], (len(with_area), *moved.shape)), stretches
    )
    inside = (along >= start[:, None]) & (along <= end[:, None]) & (np.abs(cross) <= radius)
    inside = inside.reshape(len(with_area), len(position), len(times)) & ~along_path[..., None]
    first = np.where(inside, times, np.inf).min(axis=(1, 2))
    entered = np.isfinite(first)
    features[with_area[entered], 2] = first[entered]
    features[with_area, 3] = entered
    return features


def _drives_along(
    on_paths: OnPaths, goals: np.ndarray, velocity: np.ndarray, lateral: float
) -> np.ndarray:
    """``[len(goals), N]`` True for the actors within ``lateral`` of the paths ``goals`` that
    stand still or move within :data:`ALONG_PATH_HEADING` of their direction."""
    cross, tangent = on_paths.cross[goals], on_paths.tangent[goals]
    speed = np.linalg.norm(velocity, axis=-1)
    along_speed = np.einsum("gnk,nk->gn", tangent, velocity)
    aligned = (speed < STOPPED_SPEED) | (along_speed > np.cos(ALONG_PATH_HEADING) * speed)
    return (np.abs(cross) <= lateral) & aligned


def _area_stretches(
    paths: np.ndarray, areas: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The path points spanning each area, ``[G, Q, 2]`` (shorter spans padded with their last
    point), and the area's start and end ``[G]`` in metres along that span."""
    stations = np.concatenate(
        [np.zeros((len(paths), 1)), np.cumsum(np.linalg.norm(np.diff(paths, axis=1), axis=-1), 1)],
        axis=1,
    )
    rows = np.arange(len(paths))
    first = (stations <= areas[:, :1]).sum(1) - 1
    last = (stations < areas[:, 1:]).sum(1) + 1
    first = np.clip(first, 0, paths.shape[1] - 2)
    last = np.clip(last, first + 2, paths.shape[1])
    index = np.minimum(first[:, None] + np.arange(int((last - first).max())), last[:, None] - 1)
    start = stations[rows, first]
    return (
        np.take_along_axis(paths, index[..., None], axis=1),
        areas[:, 0] - start,
        areas[:, 1] - start,
    )
