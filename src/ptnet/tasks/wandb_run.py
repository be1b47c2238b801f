"""wandb runs that follow their folder: a rerun in the same run dir continues the same run,
and a sweep's report is one more run of the sweep's group. Offline by default."""

from __future__ import annotations

import logging
import secrets
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ptnet.tools.sweep_report import Report

log = logging.getLogger(__name__)

WANDB_LOGGER = "lightning.pytorch.loggers.WandbLogger"
ID_FILE = "wandb_id.txt"


def run_id(directory: Path) -> str:
    """The wandb run id of ``directory``, kept in ``<directory>/wandb_id.txt`` (8 random hex
    digits, drawn and written on first use)."""
    path = directory / ID_FILE
    if path.exists():
        return path.read_text().strip()
    directory.mkdir(parents=True, exist_ok=True)
    new = secrets.token_hex(4)
    path.write_text(new + "\n")
    return new


def log_report(report: Report, project: str, group: str, directory: Path) -> str:
    """Log ``report``'s tables (``wandb.Table``) and figures (``wandb.Image``) as a
    ``job_type="report"`` run of ``group`` in ``project``, offline under ``directory``
    (resumed when the report is rewritten); returns the run id."""
    import wandb

    run = wandb.init(
        project=project,
        group=group,
        job_type="report",
        name=f"{group}-report",
        dir=directory,
        id=run_id(directory),
        resume="allow",
        mode="offline",
    )
    logged = {
        f"tables/{name}": wandb.Table(columns=table.header, data=table.rows)
        for name, table in report.tables.items()
    }
    logged |= {f"figures/{name}": wandb.Image(str(path)) for name, path in report.figures.items()}
    run.log(logged)
    run.finish()
    log.info("report logged to the offline wandb run %s (group %s) in %s", run.id, group, directory)
    return run.id
