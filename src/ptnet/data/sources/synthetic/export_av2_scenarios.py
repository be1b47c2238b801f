"""A town scenario as an Argoverse 2 scenario table (the rows of ``scenario_*.parquet``), for
:mod:`ptnet.data.sources.synthetic.export_av2`: AV2's grid, the focal candidates and the track
categories.

Tracks keep the town's ids, positions (rear-axle midpoints, not box centres as in AV2), headings
and velocities; every town vehicle is :class:`ObjectType` VEHICLE. There is no AV track: the
town has no recording vehicle. Categories (the av2 package gives the meaning, no numbers; the
thresholds follow the real sample beside the repo):

* FOCAL_TRACK: one per scenario, drawn with ``default_rng([seed, l, start])`` among the vehicles
  valid at all 110 steps that move at least :data:`FOCAL_MIN_TRAVEL` from their current position
  in the future; a window without one is not exported.
* TRACK_FRAGMENT: a track valid at fewer than all 110 steps (in the sample every such track,
  up to 98 steps, is a fragment). The town's tracks are valid throughout, so none arise.
* SCORED_TRACK: any other track within :data:`SCORED_RADIUS` of the focal at every step (AV2:
  "relevant to the AV"; in the sample the scored track is the one fully observed track within
  30 m of the AV at every step; the town has no AV, so the focal stands in); UNSCORED_TRACK: the
  rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ptnet.data.scenario import Scenario
from ptnet.data.sources.av2.common import AV2_DT, import_av2
from ptnet.data.sources.av2.motion import MOTION_CURRENT_INDEX
from ptnet.data.sources.synthetic.config import SyntheticTownConfig

schema = import_av2("datasets.motion_forecasting.data_schema")
serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
constants = import_av2("datasets.motion_forecasting.constants")

SCENARIO_STEPS = constants.AV2_SCENARIO_TOTAL_TIMESTEPS
OBSERVED_STEPS = constants.AV2_SCENARIO_OBS_TIMESTEPS
STEP_NS = 100_000_000
"""Nanoseconds per 0.1 s step."""
FOCAL_MIN_TRAVEL = 1.0
"""Metres a focal candidate must get from its current position in the future (the rule of
:func:`~ptnet.data.sources.synthetic.generate.moving_vehicle_samples`)."""
SCORED_RADIUS = 30.0
"""Metres from the focal a scored track stays within at every step."""
CITY_NAME = "ptnet_town"
OBJECT_TYPES = {member.value: member for member in schema.ObjectType}
"""av2 ``ObjectType`` by track type; the town's ``"vehicle"`` is VEHICLE."""


def av2_town_config(config: SyntheticTownConfig, num_logs: int) -> SyntheticTownConfig:
    """``config`` with ``num_logs`` logs on AV2's grid: 49 history steps, 60 future steps.

    Raises:
        ValueError: if ``config.dt`` is not AV2's 0.1 s.
    """
    if abs(config.dt - AV2_DT) > 1e-9:
        raise ValueError(f"dt: AV2 scenarios are at {AV2_DT} s per step, got {config.dt}")
    return replace(
        config,
        num_logs=num_logs,
        history_steps=MOTION_CURRENT_INDEX,
        future_steps=SCENARIO_STEPS - 1 - MOTION_CURRENT_INDEX,
    )


def focal_candidates(
    position: np.ndarray, valid: np.ndarray, vehicle: np.ndarray, current: int
) -> np.ndarray:
    """``[N]`` True for vehicles valid at all ``T`` steps that get at least
    :data:`FOCAL_MIN_TRAVEL` metres from their position at step ``current`` after it.

    Args:
        position: ``[N, T, 2]`` metres.
        valid: ``[N, T]`` bool.
        vehicle: ``[N]`` bool, True for vehicles.
        current: index of the current step.
    """
    travel = np.linalg.norm(position[:, current:] - position[:, current : current + 1], axis=-1)
    return vehicle & valid.all(axis=1) & (travel.max(axis=1) >= FOCAL_MIN_TRAVEL)


def track_categories(position: np.ndarray, valid: np.ndarray, focal: int) -> list[Any]:
    """AV2 ``TrackCategory`` of each of ``N`` tracks by the rules of the module docstring.

    Args:
        position: ``[N, T, 2]`` metres.
        valid: ``[N, T]`` bool.
        focal: index of the focal track.
    """
    category = schema.TrackCategory
    full = valid.all(axis=1)
    gap = np.linalg.norm(position - position[focal], axis=-1)  # [N, T]
    near = np.where(valid & valid[focal], gap, 0.0).max(axis=1) <= SCORED_RADIUS
    return [
        category.FOCAL_TRACK
        if i == focal
        else category.TRACK_FRAGMENT
        if not full[i]
        else category.SCORED_TRACK
        if near[i]
        else category.UNSCORED_TRACK
        for i in range(len(valid))
    ]


def scenario_frame(
    scenario: Scenario,
    scenario_id: str,
    categories: Sequence[Any],
    start: int,
    steps: int,
    map_id: int,
    slice_id: str,
) -> Any:
    """The ``pandas.DataFrame`` that av2's ``serialize_argoverse_scenario_parquet`` writes for
    the first ``steps`` steps of a town ``scenario``: a row per track and valid step, track by
    track, with av2's columns and dtypes (so the parquet bytes are av2's), built column-wise (av2
    builds a DataFrame per track: a 110-step scenario takes 85 ms to write that way, 6 ms so).
    The timestamps are float64 ns (av2's loader gives ``timestamps_ns`` as floats) and
    ``map_id`` is uint64, as in AV2's own parquets.

    Args:
        scenario: a town scenario on AV2's grid (110 steps).
        scenario_id: the AV2 scenario id.
        categories: ``TrackCategory`` of each of ``scenario.tracks``, one FOCAL_TRACK.
        start: recording step of the log at the scenario's first step (timestamps).
        steps: 110, or 50 to withhold the future; tracks with no valid step among them are left
            out.
        map_id / slice_id: AV2's bookkeeping fields (the town, the log).

    Raises:
        ValueError: if a track's type is none of av2's ``ObjectType`` values.
    """
    import pandas as pd  # av2's dependency: imported here, after av2, to keep its install hint

    tracks = scenario.tracks
    for track in tracks:
        if track.type not in OBJECT_TYPES:
            raise ValueError(
                f"scenario {scenario.id!r}: track {track.id!r}: type {track.type!r} is none of "
                f"av2's ObjectType values {sorted(OBJECT_TYPES)}"
            )
    row_track, timestep = np.nonzero(np.stack([t.valid[:steps] for t in tracks]))  # [R] each
    position = np.stack([t.position for t in tracks], dtype=np.float64)[row_track, timestep]
    heading = np.stack([t.heading for t in tracks], dtype=np.float64)[row_track, timestep]
    velocity = np.stack([t.velocity for t in tracks], dtype=np.float64)[row_track, timestep]
    focal = list(categories).index(schema.TrackCategory.FOCAL_TRACK)
    return pd.DataFrame(
        {
            "observed": timestep < OBSERVED_STEPS,
            "track_id": np.array([t.id for t in tracks], dtype=object)[row_track],
            "object_type": np.array([OBJECT_TYPES[t.type].value for t in tracks], dtype=object)[
                row_track
            ],
            "object_category": np.array([c.value for c in categories], dtype=np.int64)[row_track],
            "timestep": timestep.astype(np.int64),
            "position_x": position[:, 0],
            "position_y": position[:, 1],
            "heading": heading,
            "velocity_x": velocity[:, 0],
            "velocity_y": velocity[:, 1],
            "scenario_id": scenario_id,
            "start_timestamp": float(start * STEP_NS),
            "end_timestamp": float((start + steps - 1) * STEP_NS),
            "num_timestamps": steps,
            "focal_track_id": tracks[focal].id,
            "city": CITY_NAME,
            "map_id": np.uint64(map_id),
            "slice_id": slice_id,
        }
    )
