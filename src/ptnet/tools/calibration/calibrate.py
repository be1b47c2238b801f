"""Compare the synthetic town's driving with real recordings (``python -m ptnet.tasks.calibrate``).

Measures on

* the AV2 samples (``av2=``: both sensor logs and the motion scenario under
  ``sensor/val`` and ``motion_forecasting/val``, read with the project's converters), and
* the synthetic town of the data config (``data.source.config``, set as for training, e.g.
  ``data.source.config.num_logs=8`` for speed), its true motion over whole logs,

two tables side by side (optionally also as JSON):

* the driving statistics of :mod:`ptnet.tools.calibration.driving_stats`, using vehicles only (type
  ``"vehicle"``), every contiguous valid run of at least
  :data:`~ptnet.tools.calibration.driving_stats.SMOOTHING_WINDOW` steps that travels at least
  :data:`MIN_TRAVEL` metres; real: all AV2 samples together;
* stopped vehicles and their followers (:mod:`ptnet.tools.calibration.stopped_leaders`), every
  vehicle type, whole tracks, the recording vehicle a follower and a leader too; for the real
  sensor logs, the real motion scenario and the town apart.

The town records rear axles, AV2 box centres: town positions (and the AV2 sensor logs' ego
poses, also at the rear axle) are moved :data:`CENTRE_AHEAD` metres forward along the heading
first, so all measure the same point of the vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ptnet.data.scenario import VEHICLE, Lane, Track
from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.generate import simulate_town_logs
from ptnet.tools.calibration.driving_stats import (
    SMOOTHING_WINDOW,
    Distribution,
    DriveSamples,
    LaneMatcher,
    measure_drive,
)
from ptnet.tools.calibration.stopped_leaders import (
    LanePaths,
    Rate,
    RecordMeasures,
    Spread,
    VehicleTracks,
    contiguous_runs,
    measure_record,
)

MIN_TRAVEL = 5.0
"""A run counts as moving when some step is this far (metres) from its first one."""

CENTRE_AHEAD = 1.4
"""Metres from the rear axle to the box centre of a town vehicle (mean wheelbase / 2 plus the
mean overhang difference, 0); also applied to the AV2 sensor ego pose (rear axle too)."""

AV2_DT = 0.1
ALL_VAL = {"train": "val", "val": "val", "test": "val"}
MOTION_EGO_ID = "AV"
"""Track id of the recording vehicle in AV2 motion-forecasting scenarios."""


def valid_runs(valid: np.ndarray) -> list[slice]:
    """Contiguous runs of True in ``valid`` ``[T]`` at least :data:`SMOOTHING_WINDOW` long."""
    return [run for run in contiguous_runs(valid) if run.stop - run.start >= SMOOTHING_WINDOW]


def measure_tracks(
    positions: list[np.ndarray], dt: float, matcher: LaneMatcher
) -> list[DriveSamples]:
    """Measure the moving ones of runs of positions (each ``[T, 2]``, metres) on one map."""
    drives = []
    for position in positions:
        if np.linalg.norm(position - position[0], axis=1).max() >= MIN_TRAVEL:
            drives.append(measure_drive(position, dt, matcher))
    return drives


def vehicle_runs(tracks: list[Track]) -> list[np.ndarray]:
    """Positions ``[T, 2]`` of every long enough valid run of the vehicle tracks."""
    return [
        track.position[run]
        for track in tracks
        if track.type == VEHICLE
        for run in valid_runs(np.asarray(track.valid))
    ]


def box_centre(position: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Rear-axle positions ``[..., 2]`` with headings ``[...]`` moved :data:`CENTRE_AHEAD`
    forward."""
    return position + CENTRE_AHEAD * np.stack([np.cos(heading), np.sin(heading)], axis=-1)


@dataclass(frozen=True)
class Recording:
    """One real record: lanes, the converter's tracks, seconds per step, the recording
    vehicle's track id and, where it is not among the tracks, its track (at the box centre)."""

    lanes: dict[str, Lane]
    tracks: list[Track]
    dt: float
    ego_id: str
    ego: Track | None = None


def real_recordings(root: Path) -> dict[str, list[Recording]]:
    """The AV2 sensor logs and motion scenarios under ``root``, by source name."""
    from ptnet.data.sources.av2.motion import Av2MotionSource
    from ptnet.data.sources.av2.sensor import SENSOR_EGO_ID, Av2SensorSource

    sensor = Av2SensorSource(root / "sensor", 20, 60, AV2_DT, splits=ALL_VAL)
    sensor_logs = []
    for record in sensor.records():
        _, lanes, tracks, _ = sensor.log_tracks(record)
        ego = sensor.ego_track(record)
        ego = replace(ego, position=box_centre(ego.position, ego.heading))
        sensor_logs.append(Recording(lanes, tracks, AV2_DT, SENSOR_EGO_ID, ego))
    motion = Av2MotionSource(root / "motion_forecasting", splits=ALL_VAL)
    scenarios = []
    for record in motion.records():
        for scenario in motion.load(record):
            if isinstance(scenario, tuple):
                raise ValueError(f"{record}: {scenario[1]}")
            scenarios.append(Recording(scenario.lanes, scenario.tracks, scenario.dt, MOTION_EGO_ID))
    return {"real sensor": sensor_logs, "real motion": scenarios}


def measure_real(root: Path) -> tuple[list[DriveSamples], dict[str, list[RecordMeasures]]]:
    """Drives of all AV2 samples under ``root`` and the stopped-vehicle measures per source."""
    drives: list[DriveSamples] = []
    measures: dict[str, list[RecordMeasures]] = {}
    for source, recordings in real_recordings(root).items():
        measures[source] = []
        for recording in recordings:
            matcher = LaneMatcher(recording.lanes)
            drives += measure_tracks(vehicle_runs(recording.tracks), recording.dt, matcher)
            tracks = recording.tracks + ([recording.ego] if recording.ego else [])
            vehicles = VehicleTracks.from_tracks(tracks, recording.dt, recording.ego_id)
            measures[source].append(measure_record(vehicles, matcher, LanePaths(recording.lanes)))
    return drives, measures


def measure_town(
    config: SyntheticTownConfig, seed: int = 0
) -> tuple[list[DriveSamples], list[RecordMeasures]]:
    """Drives of the driven vehicles and the stopped-vehicle measures of all vehicles of every
    simulated log of the town (true motion, box centres)."""
    towns, logs = simulate_town_logs(config, seed)
    maps = {
        t: (LaneMatcher(dict(towns[t].lanes)), LanePaths(dict(towns[t].lanes)))
        for t in np.unique(logs.town_of_log)
    }
    centre = box_centre(logs.position, logs.heading)
    velocity = logs.speed[..., None] * np.stack([np.cos(logs.heading), np.sin(logs.heading)], -1)
    drives: list[DriveSamples] = []
    measures: list[RecordMeasures] = []
    for log, town in enumerate(logs.town_of_log):
        matcher, paths = maps[town]
        drives += measure_tracks(list(centre[log, ~logs.parked]), config.dt, matcher)
        vehicles = VehicleTracks(
            position=centre[log],
            heading=logs.heading[log],
            velocity=velocity[log],
            valid=np.ones(logs.heading.shape[1:], bool),
            ego=np.zeros(len(logs.parked), bool),
            dt=config.dt,
        )
        measures.append(measure_record(vehicles, matcher, paths))
    return drives, measures


def _cell(value: float, digits: int = 3) -> str:
    return "-" if not np.isfinite(value) else f"{value:.{digits}f}"


def format_table(columns: dict[str, dict[str, Distribution]]) -> str:
    """Markdown table: one row per statistic, mean / std / p10 / p90 / n for each column."""
    names = list(next(iter(columns.values())))
    header = "| statistic |" + "".join(f" {c} mean | std | p10 | p90 | n |" for c in columns)
    lines = [header, "|---|" + "---:|" * 5 * len(columns)]
    for name in names:
        cells = []
        for stats in columns.values():
            s = stats[name]
            cells += [_cell(s.mean), _cell(s.std), _cell(s.p10), _cell(s.p90), str(s.count)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _stopped_cell(row: Rate | Spread) -> str:
    if isinstance(row, Spread):
        if not row.count:
            return "-"
        return f"{row.median:.2f} [{row.p10:.2f}, {row.p90:.2f}] n={row.count}"
    details = [f"{row.hits}/{row.total}"]
    if row.leaders >= 0:
        details.append(f"{row.leaders} leaders")
    if row.censored:
        details.append(f"{row.censored} censored")
    return f"{_cell(row.share)} ({', '.join(details)})"


def format_stopped_table(columns: dict[str, dict[str, Rate | Spread]]) -> str:
    """Markdown table: one row per statistic, one column per source; rates as share (hits /
    total, distinct leaders, censored), spreads as median [p10, p90] n."""
    names = list(next(iter(columns.values())))
    lines = ["| stopped vehicles |" + "".join(f" {c} |" for c in columns)]
    lines.append("|---|" + "---:|" * len(columns))
    for name in names:
        cells = [_stopped_cell(stats[name]) for stats in columns.values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
