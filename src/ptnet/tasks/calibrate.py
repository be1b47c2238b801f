"""Town calibration against the real AV2 recordings: ``python -m ptnet.tasks.calibrate
[av2=../shared/data/av2] [json=FILE] [+data.source.config.<field>=<value>]``
(``conf/calibrate.yaml``; what it measures: :mod:`ptnet.tools.calibration.calibrate`)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig

from ptnet.runtime import hydra_entry, open_task
from ptnet.tools.calibration.calibrate import (
    SMOOTHING_WINDOW,
    format_stopped_table,
    format_table,
    measure_real,
    measure_town,
)
from ptnet.tools.calibration.driving_stats import as_dict, driving_statistics
from ptnet.tools.calibration.stopped_leaders import as_dict as stopped_as_dict
from ptnet.tools.calibration.stopped_leaders import stopped_statistics


def run(cfg: DictConfig) -> dict:
    """Measure the real recordings in ``cfg.av2`` and the town of ``cfg.data``, print both
    tables side by side and return (with ``cfg.json``: also write) the numbers."""
    open_task(cfg)
    town = instantiate(cfg.data.source.config)
    av2 = Path(cfg.av2)
    start = time.perf_counter()
    real_drives, real_measures = measure_real(av2)
    real_seconds = time.perf_counter() - start
    town_drives, town_measures = measure_town(town, cfg.data.source.seed)
    real, simulated = driving_statistics(real_drives), driving_statistics(town_drives)
    stopped = {source: stopped_statistics(m) for source, m in real_measures.items()}
    stopped["town"] = stopped_statistics(town_measures)
    print(format_table({"real": real, "town": simulated}))
    print("\n" + format_stopped_table(stopped))
    print(
        f"\nreal: AV2 samples in {av2} ({real_seconds:.0f} s); town: {town.num_logs} logs, "
        f"seed {cfg.data.source.seed} ({time.perf_counter() - start - real_seconds:.0f} s). "
        f"Smoothing: Savitzky-Golay, cubic, {SMOOTHING_WINDOW} steps, on both."
    )
    numbers = {"real": as_dict(real), "town": as_dict(simulated)}
    numbers["stopped"] = {source: stopped_as_dict(s) for source, s in stopped.items()}
    if cfg.json:
        Path(cfg.json).write_text(json.dumps(numbers, indent=1))
    return numbers


if __name__ == "__main__":
    hydra_entry("calibrate", run)
