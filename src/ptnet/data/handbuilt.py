"""Hand-built lane graphs and scenes: the T-junction of the tests and of
:mod:`ptnet.tools.interaction_check` (metres, seconds, radians; x east, y north)."""

from __future__ import annotations

import numpy as np

from ptnet.data.geometry import resample_polyline
from ptnet.data.samples.store import SampleSet
from ptnet.data.scenario import VEHICLE, Lane, Scenario, Track

TURN_RADIUS = 10.0
"""Radius of the T-junction's connectors, metres."""

APPROACH = 5.0
"""The stopped-car scene's actor is this far (metres) before the junction at the current step."""


def straight(start, end, spacing: float = 1.0) -> np.ndarray:
    """``[P, 2]`` points from ``start`` to ``end`` about ``spacing`` apart."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    n = max(2, int(np.ceil(np.linalg.norm(end - start) / spacing)) + 1)
    return np.linspace(start, end, n)


def arc(centre, radius: float, start_angle: float, end_angle: float, spacing: float = 1.0):
    """``[P, 2]`` points of a circular arc about ``spacing`` apart."""
    n = max(3, int(np.ceil(abs(end_angle - start_angle) * radius / spacing)) + 1)
    angles = np.linspace(start_angle, end_angle, n)
    return np.asarray(centre, float) + radius * np.stack([np.cos(angles), np.sin(angles)], -1)


def t_junction_lanes(marks_intersection: bool = False) -> dict[str, Lane]:
    """A stem road heading north (x = 0, y from -100 to -10) ending at a T-junction with an
    east-west road at y = 0: a left connector into the westbound lane and a right connector
    into the eastbound lane (radius 10 m). With ``marks_intersection`` the connectors are the
    intersection lanes (``in_intersection``); without, the map does not say."""
    r = TURN_RADIUS
    road, junction = (False, True) if marks_intersection else (None, None)
    lanes = [
        Lane(
            "stem",
            straight((0, -100), (0, -r)),
            successors=("left", "right"),
            in_intersection=road,
        ),
        Lane(
            "left",
            arc((-r, -r), r, 0.0, np.pi / 2),
            successors=("west",),
            predecessors=("stem",),
            in_intersection=junction,
        ),
        Lane(
            "right",
            arc((r, -r), r, np.pi, np.pi / 2),
            successors=("east",),
            predecessors=("stem",),
            in_intersection=junction,
        ),
        Lane("west", straight((-r, 0), (-200, 0)), predecessors=("left",), in_intersection=road),
        Lane("east", straight((r, 0), (200, 0)), predecessors=("right",), in_intersection=road),
    ]
    return {lane.id: lane for lane in lanes}


def track(track_id: str, positions: np.ndarray, dt: float, kind: str = VEHICLE) -> Track:
    """A fully valid track along ``positions`` ``[T, 2]`` with headings and velocities from
    finite differences."""
    velocity = np.gradient(positions, dt, axis=0)
    heading = np.arctan2(velocity[:, 1], velocity[:, 0])
    return Track(track_id, kind, positions, heading, velocity, np.ones(len(positions), bool))


def branch_route(lanes: dict[str, Lane], turn: str) -> np.ndarray:
    """``[P, 2]`` the stem, the ``turn`` ("left" or "right") connector and the road it joins."""
    road = "west" if turn == "left" else "east"
    return np.concatenate(
        [lanes["stem"].centerline, lanes[turn].centerline[1:], lanes[road].centerline[1:]]
    )


def stopped_car_scene(
    parked_on: str | None = "right",
    speed: float = 8.0,
    past_accel: float = 0.0,
    gap: float = 15.0,
    future_shift: float = 0.0,
    marks_intersection: bool = False,
    dt: float = 0.1,
    history: int = 20,
    future: int = 60,
) -> Scenario:
    """An actor driving north up the stem of :func:`t_junction_lanes`, :data:`APPROACH` metres
    before the junction at the current step at ``speed`` (m/s), having held ``past_accel``
    (m/s^2) over its history and holding its speed afterwards; and a car standing on the
    ``parked_on`` branch ("left", "right" or None for none), ``gap`` metres ahead of the actor
    along that branch. The standing car's positions after the current step are moved by
    ``future_shift`` metres (its velocities stay zero)."""
    lanes = t_junction_lanes(marks_intersection)
    t = dt * np.arange(-history, future + 1)
    past = np.minimum(t, 0.0)
    along = speed * t + 0.5 * past_accel * past**2
    actor = np.stack([np.zeros_like(t), -TURN_RADIUS - APPROACH + along], axis=-1)
    tracks = [track("car", actor, dt)]
    if parked_on is not None:
        route = branch_route(lanes, parked_on)
        stem_length = float(np.linalg.norm(np.diff(lanes["stem"].centerline, axis=0), axis=1).sum())
        station = stem_length - APPROACH + gap
        ends = resample_polyline(route, np.array([station, station + 0.5]))
        heading = float(np.arctan2(*(ends[1] - ends[0])[::-1]))
        steps = len(t)
        position = np.repeat(ends[:1], steps, axis=0)
        position[history + 1 :] += future_shift
        tracks.append(
            Track(
                "parked",
                VEHICLE,
                position,
                np.full(steps, heading),
                np.zeros((steps, 2)),
                np.ones(steps, bool),
            )
        )
    name = f"stopped-car-{parked_on}-{speed:g}-{past_accel:g}-{gap:g}"
    return Scenario(name, "handbuilt", dt, history, lanes, tracks)


def branch_goals(samples: SampleSet, actor: int = 0) -> dict[str, int]:
    """The goal index of each T-junction branch ("left", "right": the lane path ending west or
    east of the stem) of sample ``actor`` of ``samples`` built from a scene of
    :func:`t_junction_lanes` (actor frame: x north, y west)."""
    ends = samples.tensors["goal_paths"][actor, :, -1, 1].numpy()
    tensors = samples.tensors
    lane = (tensors["goal_mask"][actor] & ~tensors["goal_is_map_free"][actor]).numpy()
    lateral = np.where(lane, ends, np.nan)
    return {"left": int(np.nanargmax(lateral)), "right": int(np.nanargmin(lateral))}
