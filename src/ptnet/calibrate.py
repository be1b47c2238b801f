"""Compare the synthetic town's driving with real recordings: ``python -m ptnet.calibrate``.

Measures the statistics of :mod:`ptnet.data.driving_stats` on

* the AV2 samples (``--av2``: both sensor logs and the motion scenario under
  ``sensor/val`` and ``motion_forecasting/val``, read with the project's converters), and
* the default synthetic town (:class:`SyntheticTownConfig` defaults, seed 0; ``--town-logs``
  fewer logs for speed), its true motion over whole logs,

using vehicles only (type ``"vehicle"``), every contiguous valid run of at least
:data:`~ptnet.data.driving_stats.SMOOTHING_WINDOW` steps that travels at least
:data:`MIN_TRAVEL` metres, and prints them side by side (optionally also as JSON). The town
records rear axles, AV2 box centres: town positions are moved :data:`CENTRE_AHEAD` metres forward
along the heading first, so both measure the same point of the vehicle.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ptnet.data.driving_stats import (
    SMOOTHING_WINDOW,
    DriveSamples,
    LaneMatcher,
    Summary,
    as_dict,
    driving_statistics,
    measure_drive,
)
from ptnet.data.scenario import VEHICLE, Track
from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.generate import simulate_town_logs

MIN_TRAVEL = 5.0
"""A run counts as moving when some step is this far (metres) from its first one."""

CENTRE_AHEAD = 1.4
"""Metres from the rear axle to the box centre of a town vehicle (mean wheelbase / 2 plus the
mean overhang difference, 0)."""

AV2_DT = 0.1
ALL_VAL = {"train": "val", "val": "val", "test": "val"}


def valid_runs(valid: np.ndarray) -> list[slice]:
    """Contiguous runs of True in ``valid`` ``[T]`` at least :data:`SMOOTHING_WINDOW` long."""
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [slice(a, b) for a, b in zip(starts, stops, strict=True) if b - a >= SMOOTHING_WINDOW]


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


def real_drives(root: Path) -> list[DriveSamples]:
    """Drives of the AV2 sensor logs and motion scenarios under ``root``."""
    from ptnet.data.sources.av2 import Av2MotionSource, Av2SensorSource

    drives: list[DriveSamples] = []
    sensor = Av2SensorSource(root / "sensor", 20, 60, AV2_DT, splits=ALL_VAL)
    for record in sensor.records():
        _, lanes, tracks, _ = sensor.log_tracks(record)
        drives += measure_tracks(vehicle_runs(tracks), AV2_DT, LaneMatcher(lanes))
    motion = Av2MotionSource(root / "motion_forecasting", splits=ALL_VAL)
    for record in motion.records():
        for scenario in motion.load(record):
            if isinstance(scenario, tuple):
                raise ValueError(f"{record}: {scenario[1]}")
            drives += measure_tracks(
                vehicle_runs(scenario.tracks), scenario.dt, LaneMatcher(scenario.lanes)
            )
    return drives


def town_drives(config: SyntheticTownConfig, seed: int = 0) -> list[DriveSamples]:
    """Drives of the driven vehicles of every simulated log of the town (true motion)."""
    towns, logs = simulate_town_logs(config, seed)
    matchers = {t: LaneMatcher(towns[t].lanes) for t in np.unique(logs.town_of_log)}
    forward = np.stack([np.cos(logs.heading), np.sin(logs.heading)], axis=-1)
    centre = logs.position + CENTRE_AHEAD * forward
    drives: list[DriveSamples] = []
    for log, town in enumerate(logs.town_of_log):
        runs = list(centre[log, ~logs.parked])
        drives += measure_tracks(runs, config.dt, matchers[town])
    return drives


def _cell(value: float, digits: int = 3) -> str:
    return "-" if not np.isfinite(value) else f"{value:.{digits}f}"


def format_table(columns: dict[str, dict[str, Summary]]) -> str:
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--av2",
        type=Path,
        default=Path(os.environ.get("PTNET_AV2_SAMPLES", "../shared/data/av2")),
        help="the AV2 samples folder (holding sensor/ and motion_forecasting/)",
    )
    parser.add_argument("--town-logs", type=int, default=SyntheticTownConfig.num_logs)
    parser.add_argument("--seed", type=int, default=0, help="seed of the town")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    real = driving_statistics(real_drives(args.av2))
    real_seconds = time.perf_counter() - start
    town = driving_statistics(
        town_drives(replace(SyntheticTownConfig(), num_logs=args.town_logs), args.seed)
    )
    print(format_table({"real": real, "town": town}))
    print(
        f"\nreal: AV2 samples in {args.av2} ({real_seconds:.0f} s); town: {args.town_logs} logs, "
        f"seed {args.seed} ({time.perf_counter() - start - real_seconds:.0f} s). Smoothing: "
        f"Savitzky-Golay, cubic, {SMOOTHING_WINDOW} steps, on both."
    )
    if args.json:
        args.json.write_text(json.dumps({"real": as_dict(real), "town": as_dict(town)}, indent=1))


if __name__ == "__main__":
    main()
