"""Learning curves per manoeuvre class, which ``python -m ptnet.tasks.class_curves sweep_dir=<dir>``
writes.

For every finished run of a sweep (e.g. ``multirun/sample_efficiency``), loads its best
checkpoint (the one in ``checkpoints/`` that is not ``last.ckpt``), predicts the test split of
the run's own data config and measures, per ground-truth manoeuvre class
(:mod:`ptnet.tools.diagnosis.manoeuvres`, the classes of ``python -m ptnet.tasks.diagnose``), the
actors' best-matching ADE (the lowest over the valid modes) and most-probable ADE, in metres. Then,
per model variant and training fraction, the mean and sample std over seeds, and the ratio of two
variants' best-matching ADE at each fraction (``ratio``, PTNet-1T over GoalNet-1T by
default). Writes ``class_curves.md`` and ``class_curves.json`` into ``<sweep dir>/report/`` and
prints the tables.
"""

from __future__ import annotations

import json
import logging
from collections import defaultdict
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from ptnet.checkpoint import load_checkpoint
from ptnet.data.batch import Batch
from ptnet.tools.diagnosis.floor_report import LABEL_GROUPS, label_groups
from ptnet.tools.diagnosis.manoeuvres import MANOEUVRES, classify_manoeuvres
from ptnet.tools.sweep_report import collect_runs, seed_spread

log = logging.getLogger(__name__)


def best_checkpoint(run_dir: Path) -> Path:
    """The run's best checkpoint: the one file in ``checkpoints/`` besides ``last.ckpt``."""
    found = sorted(p for p in (run_dir / "checkpoints").glob("*.ckpt") if p.name != "last.ckpt")
    if len(found) != 1:
        raise FileNotFoundError(
            f"{run_dir / 'checkpoints'}: expected one best checkpoint besides last.ckpt, "
            f"found {[p.name for p in found]}"
        )
    return found[0]


@torch.no_grad()
def run_class_errors(run_dir: Path, batch_size: int = 512) -> dict[str, dict[str, float]]:
    """Per manoeuvre class of the run's test split: ``actors``, mean best-matching ``min_ade``
    and most-probable ``ade`` (metres) of its best checkpoint."""
    module, _ = load_checkpoint(best_checkpoint(run_dir))
    data = OmegaConf.load(run_dir / ".hydra" / "config.yaml").data
    samples = instantiate(data).split_samples("test")
    sums: dict[str, list[float]] = {name: [0, 0.0, 0.0] for name in MANOEUVRES}
    for start in range(0, len(samples), batch_size):
        rows = slice(start, start + batch_size)
        batch = Batch.from_tensors(samples.tensors, rows)
        kept = batch.has_future
        if not bool(kept.any()):
            continue
        groups = label_groups(samples.tensors["label_kind"][rows].long())[kept]
        batch = batch.select(kept)
        classes = classify_manoeuvres(
            batch.future,
            batch.future_heading,
            batch.future_speed,
            batch.current_speed,
            groups == LABEL_GROUPS.index("map_free"),
        )
        prediction = module(batch.trim_goals())
        errors = torch.linalg.vector_norm(
            prediction.trajectories - batch.future[:, None].to(prediction.trajectories), dim=-1
        ).mean(-1)
        best = errors.masked_fill(~prediction.mode_mask, torch.inf).amin(-1)
        likely = prediction.log_probs.masked_fill(~prediction.mode_mask, -torch.inf).argmax(-1)
        most_probable = errors.gather(1, likely[:, None])[:, 0]
        for index, name in enumerate(MANOEUVRES):
            mine = classes == index
            sums[name][0] += int(mine.sum())
            sums[name][1] += float(best[mine].sum())
            sums[name][2] += float(most_probable[mine].sum())
    return {
        name: {
            "actors": count,
            "min_ade": total_best / count if count else float("nan"),
            "ade": total_likely / count if count else float("nan"),
        }
        for name, (count, total_best, total_likely) in sums.items()
    }


def class_curves(sweep_dir: Path) -> dict:
    """``{variant: {fraction: {class: {"actors", "min_ade", "ade": [per seed]}}}}`` of every
    finished run below ``sweep_dir``."""
    curves: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list))))
    for record in collect_runs(sweep_dir):
        log.info("%s", record.path)
        for name, values in run_class_errors(record.path).items():
            cell = curves[record.variant][record.train_fraction][name]
            for key, value in values.items():
                cell[key].append(value)
    return json.loads(json.dumps(curves))


def _header(title: str, columns: list[str]) -> list[str]:
    """A markdown table's title line, a blank line, its header and separator."""
    return [title, "", "| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]


def _percent(fractions: list[str]) -> list[str]:
    return [f"{float(f):.0%}" for f in fractions]


def markdown(curves: dict, ratio: tuple[str, str] | None = None) -> str:
    """The curves as one table per variant (rows: classes; columns: fractions; best-matching
    ADE mean ± std over seeds, actors in the first column) and, with ``ratio`` (two variants),
    the ratio of their mean best-matching ADE per class and fraction."""
    lines = []
    for variant in sorted(curves):
        fractions = sorted(curves[variant], key=float)
        title = f"**{variant}**, best-matching ADE [m] by training fraction (mean ± std over seeds)"
        lines += _header(title, ["class", "actors", *_percent(fractions)])
        for name in MANOEUVRES:
            actors = curves[variant][fractions[0]][name]["actors"][0]
            cells = [str(seed_spread(curves[variant][f][name]["min_ade"])) for f in fractions]
            lines.append(f"| {name} | {actors} | " + " | ".join(cells) + " |")
        lines.append("")
    if ratio is not None:
        numerator, denominator = (curves[variant] for variant in ratio)
        fractions = sorted(set(numerator) & set(denominator), key=float)
        title = f"**{ratio[0]} / {ratio[1]}**, ratio of the mean best-matching ADE"
        lines += _header(title, ["class", *_percent(fractions)])
        for name in MANOEUVRES:
            means = [
                [
                    sum(v) / len(v)
                    for v in (numerator[f][name]["min_ade"], denominator[f][name]["min_ade"])
                ]
                for f in fractions
            ]
            lines.append(f"| {name} | " + " | ".join(f"{a / b:.3f}" for a, b in means) + " |")
    return "\n".join(lines) + "\n"
