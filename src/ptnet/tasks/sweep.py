"""Run a Hydra multirun sweep of the training task (``python -m ptnet.tasks.train``, what
``train.py`` runs) and aggregate its runs into a report, written to disk and logged to the sweep's
wandb group."""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
from pathlib import Path

from omegaconf import OmegaConf

from ptnet.runtime import config_dir
from ptnet.tasks.wandb_run import log_report
from ptnet.tools.sweep_report import write_report

log = logging.getLogger(__name__)

SWEEPS = sorted(p.stem for p in (config_dir() / "sweep").glob("*.yaml"))


def wandb_destination(sweep_dir: Path) -> tuple[str, str] | None:
    """The wandb project and group of the sweep's runs (``logger.wandb`` of the first finished
    run's Hydra config; the group defaults to the sweep folder's name), or None when its runs
    log no wandb."""
    first = min(sweep_dir.rglob("test_metrics.json"))
    config = OmegaConf.load(first.parent / ".hydra" / "config.yaml")
    wandb = (config.get("logger") or {}).get("wandb")
    if wandb is None:
        return None
    return str(wandb.project), str(wandb.get("group") or sweep_dir.name)


def sweep_name(sweep: str, quick: bool) -> str:
    """The name of ``sweep``'s runs (its folder under multirun/, its wandb group), ``<sweep>_quick``
    for its quick variant."""
    return f"{sweep}_quick" if quick else sweep


def sweep_overrides(sweep: str, quick: bool) -> list[str]:
    """The train.py overrides that select ``sweep`` or, with ``quick``, its quick variant
    (conf/sweep/variant/quick.yaml) under its own name."""
    if not quick:
        return [f"sweep={sweep}"]
    return [f"sweep={sweep}", "+sweep/variant=quick", f"sweep_name={sweep_name(sweep, quick)}"]


def argument_parser() -> argparse.ArgumentParser:
    """The command line's parser: ``<name> [--quick] [--report-only] [overrides]``."""
    parser = argparse.ArgumentParser(
        description="Run a sweep (conf/sweep/<name>.yaml) as a Hydra multirun of train.py, "
        "skipping runs that already finished, then write <sweep dir>/report/report.md and log "
        "its tables and figures to the sweep's wandb group (offline, <sweep dir>/report/wandb).",
    )
    parser.add_argument("sweep", choices=SWEEPS)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="its quick variant (the quick town, 8 epochs, fewer seeds) in multirun/<name>_quick",
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="only aggregate the runs already in the sweep dir",
    )
    parser.add_argument(
        "overrides", nargs="*", help="extra Hydra overrides, e.g. hydra/launcher=slurm"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = argument_parser().parse_intermixed_args(argv)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][sweep] %(message)s")
    root = Path(os.environ.get("PTNET_ROOT", os.getcwd()))
    root.mkdir(parents=True, exist_ok=True)  # the runs and the report go below it
    sweep_dir = root / "multirun" / sweep_name(args.sweep, args.quick)
    status = 0
    if not args.report_only:
        command = [
            sys.executable,
            "-m",
            "ptnet.tasks.train",
            *sweep_overrides(args.sweep, args.quick),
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
    log.info("report written to %s", report.path)
    destination = wandb_destination(sweep_dir)
    if destination is None:
        log.info("the sweep's runs log no wandb: the report is not logged to wandb")
    else:
        log_report(report, *destination, report.path.parent)
    return status
