"""Learning curves per manoeuvre class of a sweep: ``python -m ptnet.tasks.class_curves
sweep_dir=<multirun dir> [ratio=[ptnet-1T,goalnet-1T]]`` (``conf/class_curves.yaml``; what it
measures: :mod:`ptnet.tools.class_curves`)."""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import DictConfig

from ptnet.runtime import hydra_entry, open_task
from ptnet.tools.class_curves import class_curves, markdown


def run(cfg: DictConfig) -> str:
    """Write ``class_curves.json`` and ``class_curves.md`` into ``<cfg.sweep_dir>/report/``,
    print the tables and return them.

    Raises:
        FileNotFoundError: no finished run (``test_metrics.json``) below ``cfg.sweep_dir``.
    """
    open_task(cfg)
    sweep_dir = Path(cfg.sweep_dir)
    curves = class_curves(sweep_dir)
    if not curves:
        raise FileNotFoundError(f"no finished run (test_metrics.json) below {sweep_dir}")
    out = sweep_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    (out / "class_curves.json").write_text(json.dumps(curves, indent=2))
    ratio = tuple(cfg.ratio) if all(variant in curves for variant in cfg.ratio) else None
    table = markdown(curves, ratio)
    (out / "class_curves.md").write_text(table)
    print(table)
    return table


if __name__ == "__main__":
    hydra_entry("class_curves", run)
