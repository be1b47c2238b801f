"""Aggregate a sweep's runs into tables, figures and a markdown report.

Reads each run's own ``test_metrics.json`` and its Hydra config (``.hydra/config.yaml``), so the
report needs nothing but the sweep folder; :func:`ptnet.tasks.wandb_run.log_report` logs the
tables and figures to wandb as well.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

log = logging.getLogger(__name__)

GOAL_MODELS = ("ptnet", "ptnet_plus", "goalnet")
"""Models with temporal modes: their variants are named ``<model>-<N>T``."""

INTERACTION_SUFFIX = "+interaction"
LEADER_CAP_SUFFIX = "+leader_cap"
INTERACTION_METRICS = (
    ("Best ATE 3 s [m]", "test/best_ate_3s", 1.0),
    ("Best ATE 6 s [m]", "test/best_ate_6s", 1.0),
    ("ADE [m]", "test/ade", 1.0),
    ("Curvature [%]", "test/viol_curvature", 100.0),
    ("Min traversal [%]", "test/viol_traversal_accel_min", 100.0),
    ("Max traversal [%]", "test/viol_traversal_accel_max", 100.0),
)
"""What the interaction table reports per variant: (column, metric key, factor)."""

TABLE1_METRICS = (("ATE", "test/ate"), ("CTE", "test/cte"), ("DE", "test/ade"))
DIAGNOSTIC_METRICS = (
    ("Goal accuracy", "test/goal_accuracy"),
    ("Oracle-goal ADE [m]", "test/oracle_goal_ade"),
    ("Oracle-goal FDE [m]", "test/oracle_goal_fde"),
    ("Jerk [m/s³]", "test/jerk"),
    ("Jerk over limit", "test/jerk_over_limit"),
    ("GT jerk [m/s³]", "gt/jerk"),
    ("GT jerk over limit", "gt/jerk_over_limit"),
)
"""Goal classification, oracle-goal errors and comfort (docs/metrics.md), per variant."""

SPEED_PREFIX = "test/by_speed/"
SPEED_METRICS = (
    ("ADE [m]", "ade"),
    ("CTE [m]", "cte"),
    ("Oracle-goal ADE [m]", "oracle_goal_ade"),
    ("brier-minFDE6 [m]", "brier_min_fde_k6"),
)
"""The by-speed table's columns per variant and band (``test/by_speed/<band>/<key>``)."""

VIOLATION_METRICS = (
    ("Curvature", "viol_curvature"),
    ("Lateral speed", "viol_lateral_speed"),
    ("Centripetal accel", "viol_centripetal_accel"),
    ("Min traversal accel", "viol_traversal_accel_min"),
    ("Max traversal accel", "viol_traversal_accel_max"),
)

PAPER_TABLE1_NUSCENES = {
    "ptnet-1T": (1.82, 0.51, 2.04),
    "goalnet-1T": (1.84, 0.48, 2.05),
    "mtp": (2.44, 0.77, 2.77),
    "multipath": (3.62, 0.90, 4.01),
    "covernet": (4.07, 1.14, 4.57),
}
"""The paper's Table 1 (nuScenes): avg ATE, CTE, DE of the most probable mode, metres."""

PAPER_TABLE2_NUSCENES = {
    "goalnet-1T": (65.16, 0.43, 16.64, 0.06, 0.76),
    "goalnet-2T": (68.80, 4.41, 22.34, 1.90, 3.23),
    "goalnet-3T": (69.02, 6.71, 25.86, 3.60, 5.64),
    "ptnet-1T": (0.0, 0.27, 9.49, 0.0, 0.0),
    "ptnet-2T": (0.0, 0.27, 9.21, 0.0, 0.0),
    "ptnet-3T": (0.0, 0.27, 7.90, 0.0, 0.0),
    "ground truth": (0.0, 0.0, 0.0, 0.0, 0.0),
}
"""The paper's Table 2 (nuScenes): violation rates in percent."""


@dataclass(frozen=True)
class RunRecord:
    """One finished run of a sweep."""

    path: Path
    variant: str
    model: str
    temporal_modes: int | None
    train_fraction: float
    seed: int
    interaction: bool
    """Whether the run's samples carried the interaction features (``data.samples.interaction``)."""
    metrics: dict[str, float]
    metric_suite: str
    """The benchmark suite the run's top-k keys follow (``unrecorded`` for runs before it was
    written)."""


def variant_name(
    model: str, temporal_modes: int | None, interaction: bool = False, leader_cap: bool = False
) -> str:
    """``ptnet-2T`` for goal models, the model name otherwise; ``+interaction`` appended for
    runs with the interaction features and then ``+leader_cap`` for PTNet runs with
    ``model.leader_cap.enabled``."""
    name = f"{model}-{temporal_modes}T" if model in GOAL_MODELS and temporal_modes else model
    name = f"{name}{INTERACTION_SUFFIX}" if interaction else name
    return f"{name}{LEADER_CAP_SUFFIX}" if leader_cap else name


def collect_runs(sweep_dir: Path) -> list[RunRecord]:
    """Every run below ``sweep_dir`` that wrote ``test_metrics.json``, sorted by path."""
    records = []
    for metrics_path in sorted(Path(sweep_dir).rglob("test_metrics.json")):
        config_path = metrics_path.parent / ".hydra" / "config.yaml"
        if not config_path.exists():
            raise FileNotFoundError(f"{metrics_path} has no Hydra config at {config_path}")
        cfg = OmegaConf.load(config_path)
        model = str(cfg.model.name)
        modes = cfg.model.get("temporal_modes")
        interaction = bool(cfg.data.get("samples", {}).get("interaction", False))
        leader_cap = bool((cfg.model.get("leader_cap") or {}).get("enabled", False))
        written = json.loads(metrics_path.read_text())
        suite = str(written.pop("metric_suite", "unrecorded"))
        if "test_split" in written:
            log.warning("%s: left out, %s", metrics_path, written["test_split"])
            continue
        records.append(
            RunRecord(
                path=metrics_path.parent,
                variant=variant_name(
                    model, None if modes is None else int(modes), interaction, leader_cap
                ),
                model=model,
                temporal_modes=None if modes is None else int(modes),
                train_fraction=float(cfg.data.train_fraction),
                seed=int(cfg.seed),
                interaction=interaction,
                metrics={k: float(v) for k, v in written.items() if not isinstance(v, str)},
                metric_suite=suite,
            )
        )
    return records


@dataclass(frozen=True)
class SeedSpread:
    """Mean and sample standard deviation (0 for one run) of a metric over ``count`` runs."""

    mean: float
    std: float
    count: int

    def __str__(self) -> str:
        if math.isnan(self.mean):
            return "n/a"
        return f"{self.mean:.3f} ± {self.std:.3f}" if self.count > 1 else f"{self.mean:.3f}"


def seed_spread(values: Iterable[float]) -> SeedSpread:
    values = np.asarray([v for v in values if v is not None and not math.isnan(v)], float)
    if len(values) == 0:
        return SeedSpread(math.nan, math.nan, 0)
    std = float(values.std(ddof=1)) if len(values) > 1 else 0.0
    return SeedSpread(float(values.mean()), std, len(values))


def group_runs(records: list[RunRecord], key) -> dict:
    """Records grouped by ``key(record)``, groups in first-seen order."""
    groups: dict = {}
    for record in records:
        groups.setdefault(key(record), []).append(record)
    return groups


@dataclass(frozen=True)
class Table:
    """A report table: column names and rows of formatted cells."""

    header: list[str]
    rows: list[list[str]]

    def markdown(self) -> str:
        lines = ["| " + " | ".join(self.header) + " |", "|" + "---|" * len(self.header)]
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        return "\n".join(lines)


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote: ``report.md`` at ``path``, its tables by name and its
    figures (name -> file)."""

    path: Path
    tables: dict[str, Table]
    figures: dict[str, Path]


def table1(records: list[RunRecord]) -> Table:
    """Most-probable-mode ATE, CTE, DE per variant (full training data), mean ± std over
    seeds, beside the paper's nuScenes numbers."""
    full = [r for r in records if r.train_fraction == 1.0] or records
    rows = []
    for variant, runs in group_runs(full, lambda r: r.variant).items():
        paper = PAPER_TABLE1_NUSCENES.get(variant)
        rows.append(
            [variant, str(len(runs))]
            + [str(seed_spread(r.metrics.get(key) for r in runs)) for _, key in TABLE1_METRICS]
            + ([f"{v:.2f}" for v in paper] if paper else ["—"] * 3)
        )
    header = (
        ["Model", "Runs"]
        + [f"avg {name} [m]" for name, _ in TABLE1_METRICS]
        + [f"paper {name} (nuScenes)" for name, _ in TABLE1_METRICS]
    )
    return Table(header, rows)


def table2(records: list[RunRecord]) -> Table:
    """Violation rates (percent of predicted trajectories) per variant, plus the ground truth,
    beside the paper's nuScenes numbers."""
    full = [r for r in records if r.train_fraction == 1.0] or records
    rows = []
    groups = group_runs(full, lambda r: r.variant)
    for variant, runs in groups.items():
        rows.append(_violation_row(variant, runs, "test/"))
    rows.append(_violation_row("ground truth", full, "gt/"))
    header = ["Model"] + [f"{name} [%]" for name, _ in VIOLATION_METRICS] + ["paper (nuScenes) [%]"]
    return Table(header, rows)


def _violation_row(variant: str, runs: list[RunRecord], prefix: str) -> list[str]:
    cells = []
    for _, key in VIOLATION_METRICS:
        summary = seed_spread(
            100 * r.metrics[prefix + key] for r in runs if prefix + key in r.metrics
        )
        cells.append(str(summary))
    paper = PAPER_TABLE2_NUSCENES.get(variant)
    return [variant, *cells, " / ".join(f"{v:g}" for v in paper) if paper else "—"]


def diagnostics_table(records: list[RunRecord]) -> Table:
    """Goal accuracy, oracle-goal errors and jerk per variant (full training data); ``n/a``
    where a run did not write a metric."""
    full = [r for r in records if r.train_fraction == 1.0] or records
    rows = [
        [variant, str(len(runs))]
        + [str(seed_spread(r.metrics.get(key) for r in runs)) for _, key in DIAGNOSTIC_METRICS]
        for variant, runs in group_runs(full, lambda r: r.variant).items()
    ]
    return Table(["Model", "Runs"] + [name for name, _ in DIAGNOSTIC_METRICS], rows)


def speed_table(records: list[RunRecord]) -> Table | None:
    """Per variant and current-speed band (full training data): its actors (the first run's)
    and the :data:`SPEED_METRICS`, mean ± std over seeds, for the variants whose runs wrote the
    bands and the bands with actors; None when no run wrote them."""
    full = [r for r in records if r.train_fraction == 1.0] or records
    bands = {k.split("/")[2]: None for r in full for k in r.metrics if k.startswith(SPEED_PREFIX)}
    if not bands:
        return None
    rows = []
    for variant, runs in group_runs(full, lambda r: r.variant).items():
        if not any(k.startswith(SPEED_PREFIX) for r in runs for k in r.metrics):
            continue
        for band in sorted(bands, key=lambda band: float(band.split("-")[0])):
            key = f"{SPEED_PREFIX}{band}/"
            actors = runs[0].metrics.get(key + "actors", math.nan)
            if actors == 0:
                continue
            rows.append(
                [variant, band, "n/a" if math.isnan(actors) else f"{actors:.0f}"]
                + [str(seed_spread(r.metrics.get(key + k) for r in runs)) for _, k in SPEED_METRICS]
            )
    header = ["Model", "Speed [m/s]", "Actors"] + [name for name, _ in SPEED_METRICS]
    return Table(header, rows)


def horizon_seconds(records: list[RunRecord]) -> list[int]:
    """The horizon seconds with a ``test/best_ate_{s}s`` key in any run, ascending."""
    return sorted(
        {
            int(k.split("_")[-1][:-1])
            for r in records
            for k in r.metrics
            if k.startswith("test/best_ate_")
        }
    )


def horizon_table(
    records: list[RunRecord], ours: str = "ptnet-1T", reference: str = "goalnet-1T"
) -> tuple[Table | None, str]:
    """Best-matching ATE and CTE per horizon second of ``ours`` and ``reference`` (full data,
    mean ± std over seeds), and a sentence naming the seconds where ``ours``' mean ATE exceeds
    the reference's and the first second from which its mean CTE stays below it (the CTE
    crossover). ``(None, "")`` when either variant is missing."""
    full = [r for r in records if r.train_fraction == 1.0]
    groups = group_runs([r for r in full if r.variant in (ours, reference)], lambda r: r.variant)
    seconds = horizon_seconds(full)
    if ours not in groups or reference not in groups or not seconds:
        return None, ""
    stats = {
        (variant, error, s): seed_spread(r.metrics.get(f"test/best_{error}_{s}s") for r in runs)
        for variant, runs in groups.items()
        for error in ("ate", "cte")
        for s in seconds
    }
    rows = [
        [f"{error.upper()} {variant}"] + [str(stats[variant, error, s]) for s in seconds]
        for error in ("ate", "cte")
        for variant in (ours, reference)
    ]
    table = Table(["best-matching [m]"] + [f"{s} s" for s in seconds], rows)
    worse_ate = [s for s in seconds if stats[ours, "ate", s].mean > stats[reference, "ate", s].mean]
    ate = (
        f"{ours}'s mean ATE is at most {reference}'s at every horizon second"
        if not worse_ate
        else f"{ours}'s mean ATE exceeds {reference}'s at {', '.join(f'{s} s' for s in worse_ate)}"
    )
    below = [stats[ours, "cte", s].mean < stats[reference, "cte", s].mean for s in seconds]
    crossover = next((s for i, s in enumerate(seconds) if all(below[i:])), None)
    cte = (
        f"its mean CTE is below {reference}'s from {crossover} s on"
        if crossover is not None
        else f"its mean CTE is not below {reference}'s at the last horizon second"
    )
    return table, f"{ate}; {cte}."


def horizon_figure(
    records: list[RunRecord], path: Path, variants: tuple[str, ...] = ("ptnet-1T", "goalnet-1T")
) -> Path | None:
    """Best-matching ATE and CTE against the horizon (mean ± std over seeds, full data)."""
    full = [r for r in records if r.train_fraction == 1.0 and r.variant in variants]
    if not full:
        return None
    seconds = horizon_seconds(full)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, error in zip(axes, ("ate", "cte"), strict=True):
        for variant, runs in group_runs(full, lambda r: r.variant).items():
            stats = [
                seed_spread(r.metrics.get(f"test/best_{error}_{s}s") for r in runs) for s in seconds
            ]
            mean = np.array([s.mean for s in stats])
            std = np.array([s.std for s in stats])
            ax.plot(seconds, mean, marker="o", label=variant)
            ax.fill_between(seconds, mean - std, mean + std, alpha=0.2)
        ax.set_xlabel("horizon [s]")
        ax.set_ylabel(f"best-matching {error.upper()} [m]")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def matching_fraction(fractions: np.ndarray, errors: np.ndarray, target: float) -> float | None:
    """The smallest training fraction at which the error curve (linear between measured
    fractions) reaches ``target``; None if it never does."""
    order = np.argsort(fractions)
    fractions, errors = fractions[order], errors[order]
    if errors[0] <= target:
        return float(fractions[0])
    for (f0, e0), (f1, e1) in zip(
        zip(fractions[:-1], errors[:-1], strict=True),
        zip(fractions[1:], errors[1:], strict=True),
        strict=True,
    ):
        if e1 <= target:
            return float(f0 + (e0 - target) / (e0 - e1) * (f1 - f0))
    return None


def sample_efficiency(
    records: list[RunRecord], path: Path, ours: str = "ptnet-1T", reference: str = "goalnet-1T"
) -> tuple[Path | None, str]:
    """Best-matching ADE against the fraction of training logs (mean and spread over seeds),
    and a sentence on the fraction at which ``ours`` matches ``reference`` at full data."""
    groups = group_runs([r for r in records if r.variant in (ours, reference)], lambda r: r.variant)
    if not groups:
        return None, ""
    curves = {}
    fig, ax = plt.subplots(figsize=(6, 4))
    for variant, runs in groups.items():
        by_fraction = group_runs(runs, lambda r: r.train_fraction)
        fractions = np.array(sorted(by_fraction))
        stats = [
            seed_spread(r.metrics.get("test/min_ade") for r in by_fraction[f]) for f in fractions
        ]
        mean = np.array([s.mean for s in stats])
        std = np.array([s.std for s in stats])
        curves[variant] = (fractions, mean)
        ax.errorbar(100 * fractions, mean, yerr=std, marker="o", capsize=3, label=variant)
    ax.set_xlabel("training logs [%]")
    ax.set_ylabel("best-matching ADE [m]")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    if ours not in curves or reference not in curves or 1.0 not in curves[reference][0]:
        return path, ""
    ref_fractions, ref_mean = curves[reference]
    target = float(ref_mean[list(ref_fractions).index(1.0)])
    fraction = matching_fraction(*curves[ours], target)
    if fraction is None:
        sentence = (
            f"{ours} does not reach {reference}'s full-data best-matching ADE "
            f"({target:.3f} m) at any measured fraction."
        )
    else:
        sentence = (
            f"{ours} reaches {reference}'s full-data best-matching ADE "
            f"({target:.3f} m) at {100 * fraction:.0f} % of the training logs "
            f"(linear interpolation between measured fractions)."
        )
    return path, sentence


def _metric(record: RunRecord, key: str) -> float:
    return record.metrics.get(key, math.nan)


def interaction_table(records: list[RunRecord]) -> tuple[Table | None, str]:
    """Each variant without and with the interaction features, and with the leader cap on top
    (full training data): the :data:`INTERACTION_METRICS`, then the gains (without minus with,
    paired by seed: positive means the features, or the cap, help) of the errors. ``(None,
    "")`` when no run has the features."""
    full = [r for r in records if r.train_fraction == 1.0]
    if not any(r.interaction for r in full):
        return None, ""
    groups = dict(sorted(group_runs(full, lambda r: r.variant).items()))
    rows, sentences = [], []
    for variant, runs in groups.items():
        rows.append(
            [variant, str(len(runs))]
            + [str(seed_spread(f * _metric(r, k) for r in runs)) for _, k, f in INTERACTION_METRICS]
        )
    for variant, runs in groups.items():
        for suffix, what in ((INTERACTION_SUFFIX, "the features"), (LEADER_CAP_SUFFIX, "the cap")):
            added = groups.get(variant + suffix)
            if added:
                gains = _paired_gains(runs, added)
                sentences.append(f"{variant + suffix}, gain of {what} {gains}.")
    return Table(["Model", "Runs"] + [name for name, _, _ in INTERACTION_METRICS], rows), " ".join(
        sentences
    )


def _paired_gains(runs: list[RunRecord], added: list[RunRecord]) -> str:
    """The error gains (``runs`` minus ``added``, paired by seed; positive: ``added`` is better)
    of the :data:`INTERACTION_METRICS` in metres."""
    by_seed = {r.seed: r for r in added}
    pairs = [(r, by_seed[r.seed]) for r in runs if r.seed in by_seed]
    gains = [
        f"{name.split(' [')[0]} {seed_spread(_metric(a, k) - _metric(b, k) for a, b in pairs)} m"
        for name, k, factor in INTERACTION_METRICS
        if factor == 1.0
    ]
    return f"over {len(pairs)} seeds: " + ", ".join(gains)


def write_csv(records: list[RunRecord], path: Path) -> Path:
    keys = sorted({k for r in records for k in r.metrics})
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "run",
                "variant",
                "model",
                "temporal_modes",
                "train_fraction",
                "seed",
                "metric_suite",
                "interaction",
                *keys,
            ]
        )
        for r in records:
            writer.writerow(
                [
                    str(r.path),
                    r.variant,
                    r.model,
                    r.temporal_modes,
                    r.train_fraction,
                    r.seed,
                    r.metric_suite,
                    r.interaction,
                    *(r.metrics.get(k, "") for k in keys),
                ]
            )
    return path


def suite_sentence(records: list[RunRecord]) -> str:
    """Which benchmark suite the runs' top-k metrics follow, and a warning where they mix."""
    suites = sorted({r.metric_suite for r in records})
    if len(suites) == 1:
        return (
            f"Top-k metrics (`*_k<k>`) follow the **{suites[0]}** suite's rules "
            f"(docs/metrics.md); numbers from different suites are not comparable."
        )
    counts = ", ".join(
        f"{suite} ({sum(r.metric_suite == suite for r in records)} runs)" for suite in suites
    )
    return (
        f"**The runs mix metric suites: {counts}.** Their top-k metrics (`*_k<k>`) follow "
        f"different rules and are not comparable; `runs.csv` names each run's suite."
    )


def write_report(sweep_dir: Path, out_dir: Path | None = None) -> Report:
    """Aggregate the runs of ``sweep_dir`` into ``<out_dir>/report.md`` (default: the sweep
    dir's ``report/``), with ``runs.csv`` and the figures beside it."""
    records = collect_runs(sweep_dir)
    if not records:
        raise FileNotFoundError(f"no finished run (test_metrics.json) below {sweep_dir}")
    out_dir = Path(out_dir or Path(sweep_dir) / "report")
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(records, out_dir / "runs.csv")
    tables = {
        "table1": table1(records),
        "table2": table2(records),
        "diagnostics": diagnostics_table(records),
    }
    figures = {}
    sections = [
        f"# Sweep report: {Path(sweep_dir).name}",
        f"{len(records)} finished runs, read from their own `test_metrics.json` "
        f"(all runs: `runs.csv`). Numbers are mean ± sample std over seeds. The paper's "
        f"columns are its published nuScenes results, a **different dataset**, for reference "
        f"only.",
        suite_sentence(records),
        "## Table 1: most-probable-mode trajectory errors (full training data)",
        tables["table1"].markdown(),
        "## Table 2: feasibility violation rates (full training data)",
        "Percent of predicted trajectories (every mode counted) with at least one violating "
        "point; the paper's column lists curvature / lateral speed / centripetal / min "
        "traversal / max traversal.",
        tables["table2"].markdown(),
        "## Diagnostics: goal classification, oracle-goal errors, jerk (full training data)",
        "Goal accuracy: share of actors whose most probable mode belongs to a labelled goal. "
        "Oracle-goal: the most probable mode among the labelled goals' modes (a perfect goal "
        "classifier). Jerk: mean absolute longitudinal jerk of the most probable mode and the "
        "share of trajectories above the comfort limit (docs/metrics.md).",
        tables["diagnostics"].markdown(),
    ]
    speeds = speed_table(records)
    if speeds:
        tables["by_speed"] = speeds
        sections += [
            "## By current speed (full training data)",
            "The test actors split by their speed at the current step "
            "(`model.module.speed_bands`); each band's keys are means over its own actors.",
            speeds.markdown(),
        ]
    horizon = horizon_figure(records, out_dir / "horizon.png")
    if horizon:
        figures["horizon"] = horizon
        sections += ["## Error versus horizon (best-matching mode)", f"![horizon]({horizon.name})"]
        table, sentence = horizon_table(records)
        if table:
            tables["horizon"] = table
            sections += [table.markdown(), sentence]
    table, sentence = interaction_table(records)
    if table:
        tables["interaction"] = table
        sections += [
            "## Interaction features (the actor ahead and the junction conflict on each goal path)",
            "Without and with `data.samples.interaction` (`+leader_cap`: PTNet with "
            "`model.leader_cap.enabled` too); best-matching ATE, most-probable ADE and violation "
            "rates, mean ± std over seeds.",
            table.markdown(),
            sentence,
        ]
    efficiency, sentence = sample_efficiency(records, out_dir / "sample_efficiency.png")
    if efficiency and len({r.train_fraction for r in records}) > 1:
        figures["sample_efficiency"] = efficiency
        sections += ["## Sample efficiency", f"![sample efficiency]({efficiency.name})", sentence]
    path = out_dir / "report.md"
    path.write_text("\n\n".join(sections) + "\n")
    return Report(path, tables, figures)
