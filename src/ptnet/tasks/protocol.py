"""The evaluation protocol of a run, recorded beside its figures.

A figure means little without how it was obtained: which data each split read, whether the
test split is the one that selected the checkpoint, the time grid, who was scored and how many
modes each benchmark key was over. :func:`protocol_record` collects these as the
``protocol/*`` entries of ``test_metrics.json``; :func:`protocol_lines` writes them, with the
test population's counts, into the run dir's ``summary.txt``.
"""

from __future__ import annotations

import logging

from ptnet.data.datamodule import TrajectoryDataModule
from ptnet.data.samples.population import primary_and_secondary
from ptnet.metrics.leaderboards import BenchmarkSuite

log = logging.getLogger(__name__)

POPULATION_RULES = {
    "moving": "every track of data.samples.actor_types observed now and not standing by its "
    "history (ptnet.data.samples.population.moving_exclusion)",
    "focal": "the focal track of every scenario (second population: focal + scored tracks)",
    "predict": "every actor the dataset marks to predict",
}
"""What each ``data.samples.population`` scores."""


def split_origin(datamodule: TrajectoryDataModule, split: str) -> str:
    """Where ``split`` comes from: its folder, its challenge split, or the seeded log split."""
    source = datamodule.source
    folders = getattr(source, "split_folders", None)
    if folders is not None:
        return f"{source.root / folders[split]}"
    challenge = getattr(source, "challenge_splits", None)
    if challenge is not None:
        return f"nuScenes challenge split {challenge[split]!r}"
    fraction = {
        "train": 1.0 - datamodule.val_fraction - datamodule.test_fraction,
        "val": datamodule.val_fraction,
        "test": datamodule.test_fraction,
    }[split]
    return f"seeded log split: {fraction:.0%} of the logs (data.split_seed={datamodule.split_seed})"


def split_logs(datamodule: TrajectoryDataModule, split: str) -> set[str]:
    """The log ids of ``split``'s scored samples."""
    datamodule.setup()
    tensors, rows = datamodule.sample_set.tensors, datamodule.split_indices[split]
    return {datamodule.sample_set.log_ids[int(s)] for s in tensors["scene"][rows].unique()}


def protocol_record(
    datamodule: TrajectoryDataModule,
    suite: BenchmarkSuite,
    selected_on_val: bool,
    world_forming: str | None = None,
) -> dict[str, float | str]:
    """The ``protocol/*`` entries of a tested run.

    Args:
        datamodule: the run's data (set up).
        suite: the benchmark suite of its top-k keys.
        selected_on_val: whether a checkpoint was selected on the val split in this run.
        world_forming: how marginal predictions become the multi-agent worlds (None where the
            run scores no worlds).

    Logs one warning where the test split shares logs with the split that selected the
    checkpoint: its figures are then not held-out ones.
    """
    record: dict[str, float | str] = {
        f"protocol/split/{split}": split_origin(datamodule, split)
        for split in ("train", "val", "test")
    }
    test_logs = split_logs(datamodule, "test")
    shared = test_logs & split_logs(datamodule, "val") if selected_on_val else set()
    record["protocol/checkpoint_selected_on"] = "val" if selected_on_val else "none"
    record["protocol/test_logs"] = float(len(test_logs))
    record["protocol/test_logs_in_selection_split"] = float(len(shared))
    record["protocol/test_is_selection_split"] = float(bool(shared))
    if shared:
        log.warning(
            "the test split shares %d of its %d logs with the val split that selected the "
            "checkpoint: its figures are not held-out ones",
            len(shared),
            len(test_logs),
        )
    population = datamodule.sample_config.population
    primary, secondary = primary_and_secondary(population)
    record |= {
        "protocol/history_steps": float(datamodule.history_steps),
        "protocol/future_steps": float(datamodule.future_steps),
        "protocol/dt": float(datamodule.dt),
        "protocol/population": population,
        "protocol/population_rule": POPULATION_RULES.get(population, population),
        "protocol/population_chosen_from": "the history alone",
        "protocol/suite": suite.name,
        "protocol/top_k": ",".join(str(k) for k in suite.top_k),
        "protocol/modes": float(suite.modes),
        "protocol/mode_separation": suite.mode_separation,
        "protocol/scored_keys": f"test/<key>: {primary}"
        + (f"; test/{secondary}/<key>: {primary} + {secondary}" if secondary else ""),
    }
    if world_forming is not None:
        record["protocol/world_forming"] = world_forming
    return record


def protocol_lines(metrics: dict[str, float | str]) -> list[str]:
    """The ``protocol/*`` and ``population/*`` entries of ``metrics`` as ``key: value`` lines
    (the run dir's ``summary.txt``)."""
    lines = ["Evaluation protocol"]
    for key, value in metrics.items():
        if key.startswith(("protocol/", "population/")):
            shown = f"{value:g}" if isinstance(value, float) else value
            lines.append(f"  {key}: {shown}")
    return lines
