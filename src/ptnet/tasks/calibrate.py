"""Town calibration against the real AV2 recordings: ``python -m ptnet.tasks.calibrate [--av2
../shared/data/av2] [--town-logs 48] [--town KEY=VALUE ...] [--json FILE]`` (what it measures:
:mod:`ptnet.tools.calibration.calibrate`)."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.tools.calibration import calibrate
from ptnet.tools.calibration.calibrate import (
    SMOOTHING_WINDOW,
    format_stopped_table,
    format_table,
    measure_real,
    measure_town,
    town_config,
)
from ptnet.tools.calibration.driving_stats import as_dict, driving_statistics
from ptnet.tools.calibration.stopped_leaders import as_dict as stopped_as_dict
from ptnet.tools.calibration.stopped_leaders import stopped_statistics


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=calibrate.__doc__.splitlines()[0])
    parser.add_argument(
        "--av2",
        type=Path,
        default=Path(os.environ.get("PTNET_AV2_SAMPLES", "../shared/data/av2")),
        help="the AV2 samples folder (holding sensor/ and motion_forecasting/)",
    )
    parser.add_argument("--town-logs", type=int, default=SyntheticTownConfig.num_logs)
    parser.add_argument(
        "--town",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a SyntheticTownConfig field of the town (repeatable; ranges as 10,60)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the town")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args(argv)
    try:
        config = town_config(args.town, args.town_logs)
    except ValueError as error:
        parser.error(str(error))
    start = time.perf_counter()
    real_drives, real_measures = measure_real(args.av2)
    real_seconds = time.perf_counter() - start
    town_drives, town_measures = measure_town(config, args.seed)
    real, town = driving_statistics(real_drives), driving_statistics(town_drives)
    stopped = {source: stopped_statistics(m) for source, m in real_measures.items()}
    stopped["town"] = stopped_statistics(town_measures)
    print(format_table({"real": real, "town": town}))
    print("\n" + format_stopped_table(stopped))
    overrides = f", overrides {' '.join(args.town)}" if args.town else ""
    print(
        f"\nreal: AV2 samples in {args.av2} ({real_seconds:.0f} s); town: {config.num_logs} logs, "
        f"seed {args.seed}{overrides} ({time.perf_counter() - start - real_seconds:.0f} s). "
        f"Smoothing: Savitzky-Golay, cubic, {SMOOTHING_WINDOW} steps, on both."
    )
    if args.json:
        numbers = {"real": as_dict(real), "town": as_dict(town)}
        numbers["stopped"] = {source: stopped_as_dict(s) for source, s in stopped.items()}
        args.json.write_text(json.dumps(numbers, indent=1))


if __name__ == "__main__":
    main()
