"""Run a Hydra multirun sweep of ``train.py`` and aggregate its runs into a report."""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
from pathlib import Path

from ptnet.report import write_report

log = logging.getLogger(__name__)

PROJECT_ROOT = Path(__file__).resolve().parents[3]
SWEEPS = sorted(p.stem for p in (PROJECT_ROOT / "conf" / "sweep").glob("*.yaml"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Run a sweep (conf/sweep/<name>.yaml) as a Hydra multirun of train.py, "
        "skipping runs that already finished, then write <sweep dir>/report/report.md.",
    )
    parser.add_argument("sweep", nargs="?", default="sample_efficiency_quick", choices=SWEEPS)
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="only aggregate the runs already in the sweep dir",
    )
    parser.add_argument(
        "overrides", nargs="*", help="extra Hydra overrides, e.g. hydra/launcher=slurm"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][sweep] %(message)s")
    root = Path(os.environ.get("PTNET_ROOT", os.getcwd()))
    sweep_dir = root / "multirun" / args.sweep
    status = 0
    if not args.report_only:
        command = [
            sys.executable,
            str(PROJECT_ROOT / "train.py"),
            f"sweep={args.sweep}",
            *args.overrides,
        ]
        log.info("running %s", " ".join(command))
        status = subprocess.run(command, cwd=root).returncode
        if status:
            log.error("the sweep exited with status %d; reporting the runs that finished", status)
    try:
        report = write_report(sweep_dir)
    except FileNotFoundError as error:
        log.error("no report: %s", error)
        return status or 1
    log.info("report written to %s", report)
    return status
