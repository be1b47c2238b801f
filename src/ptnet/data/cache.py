"""The sample cache: parallel, sharded and resumable preprocessing of a scenario source.

A source lists its records (files, logs, scenes: units that load independently). The records
are cut into shards of ``records_per_shard``; worker processes load and build one shard at a
time, and the main process writes each finished shard to its own file as it arrives, so an
interrupted build continues with the shards that are missing. ``index.json`` holds the shard
plan and, once every shard exists, ``complete: true``; ``summary.txt`` holds the summary of what
was kept and dropped and why.

Layout of a cache folder::

    <cache_dir>/<source name>-<hash>/index.json
                                    /shard-00000.pt ...
                                    /summary.txt
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import torch

from ptnet.data.samples.builder import SampleBuilder, build_shard
from ptnet.data.samples.store import SampleSet, SampleShard, stack_shards
from ptnet.data.scenario import Scenario
from ptnet.data.sources.base import ScenarioSource

log = logging.getLogger(__name__)


_worker: tuple[ScenarioSource, SampleBuilder] | None = None


def _init_worker(source: ScenarioSource, builder: SampleBuilder) -> None:
    global _worker
    _worker = (source, builder)


def _records_scenarios(
    source: ScenarioSource, records: list[str]
) -> Iterator[Scenario | tuple[str, str]]:
    """The scenarios of ``records``; a record whose loading raises becomes one skipped item
    (its scenarios yielded before the error are kept)."""
    for record in records:
        try:
            yield from source.load(record)
        except Exception as error:  # an unreadable record must not stop the build
            yield record, f"{type(error).__name__}: {error}"


def _build_shard(job: tuple[int, list[str]]) -> tuple[int, SampleShard]:
    index, records = job
    source, builder = _worker
    return index, build_shard(builder, _records_scenarios(source, records))


def _shard_path(directory: Path, index: int) -> Path:
    return directory / f"shard-{index:05d}.pt"


def save_atomically(value: object, path: Path) -> None:
    """``torch.save`` to a partial file, then rename: readers never see half a file."""
    partial = path.with_name(f"{path.name}.partial-{os.getpid()}")
    torch.save(value, partial)
    partial.replace(path)


def _write_index(directory: Path, plan: dict) -> None:
    partial = directory / f"index.json.partial-{os.getpid()}"
    partial.write_text(json.dumps(plan, indent=1))
    partial.replace(directory / "index.json")


def _why_no_worker_pool() -> str | None:
    """Why this process cannot start a pool of spawned workers, or None where it can."""
    if mp.current_process().daemon:
        return "a daemonic process cannot have children"
    method = mp.get_start_method(allow_none=True)
    if method not in (None, *mp.get_all_start_methods()):
        return f"this process starts its children with {method!r} (e.g. a joblib sweep job)"
    return None


def _load_shard(path: Path) -> SampleShard:
    return SampleShard(**torch.load(path, weights_only=False))


def build_cache(
    source: ScenarioSource,
    builder: SampleBuilder,
    directory: Path,
    records_per_shard: int = 32,
    workers: int = 0,
    progress: bool = True,
) -> None:
    """Build the missing shards of ``source`` into ``directory`` (no-op when complete).

    Args:
        source: the dataset.
        builder: sample building (config and time grid).
        directory: the cache folder of this source and config.
        records_per_shard: records per shard file (the unit of resumption).
        workers: processes building shards (0 or 1: in this process).
        progress: show a progress bar over records.

    Raises:
        ValueError: the source lists no record, or ``records_per_shard < 1``.
    """
    from tqdm.auto import tqdm

    if records_per_shard < 1:
        raise ValueError(f"records_per_shard must be >= 1, got {records_per_shard}")
    records = source.records()
    if not records:
        raise ValueError(f"data source {source.name!r} lists no record (is data.root right?)")
    plan = {
        "source": source.name,
        "records_per_shard": records_per_shard,
        "shards": [
            records[start : start + records_per_shard]
            for start in range(0, len(records), records_per_shard)
        ],
        "complete": False,
    }
    index_path = directory / "index.json"
    if index_path.exists():
        previous = json.loads(index_path.read_text())
        if previous.get("complete"):
            return
        if previous["shards"] != plan["shards"]:
            log.warning("cache plan in %s changed: rebuilding it from scratch", directory)
            shutil.rmtree(directory)
    directory.mkdir(parents=True, exist_ok=True)
    _write_index(directory, plan)
    pending = [
        (i, shard)
        for i, shard in enumerate(plan["shards"])
        if not _shard_path(directory, i).exists()
    ]
    done_records = len(records) - sum(len(shard) for _, shard in pending)
    if done_records:
        log.info(
            "resuming the cache in %s: %d of %d records already built",
            directory,
            done_records,
            len(records),
        )
    bar = tqdm(
        total=len(records),
        initial=done_records,
        desc=f"preprocessing {source.name}",
        unit="record",
        disable=not progress,
        mininterval=2.0,
    )
    no_pool = _why_no_worker_pool() if workers > 1 and len(pending) > 1 else None
    if no_pool:
        log.info("building the samples in this process, not in %d workers: %s", workers, no_pool)
    if workers > 1 and len(pending) > 1 and not no_pool:
        pool = mp.get_context("spawn").Pool(
            min(workers, len(pending)), _init_worker, (source, builder)
        )
        results = pool.imap_unordered(_build_shard, pending)
    else:
        pool = None
        _init_worker(source, builder)
        results = map(_build_shard, pending)
    try:
        for index, shard in results:
            save_atomically(vars(shard), _shard_path(directory, index))
            bar.update(len(plan["shards"][index]))
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
    plan["complete"] = True
    _write_index(directory, plan)


def load_cache(directory: Path) -> SampleSet:
    """The samples of a complete cache folder, shards in plan order; writes ``summary.txt``."""
    plan = json.loads((directory / "index.json").read_text())
    if not plan.get("complete"):
        raise RuntimeError(f"the sample cache in {directory} is incomplete: build it first")
    samples = stack_shards(
        [_load_shard(_shard_path(directory, i)) for i in range(len(plan["shards"]))]
    )
    (directory / "summary.txt").write_text("\n".join(samples.summary.lines()) + "\n")
    return samples
