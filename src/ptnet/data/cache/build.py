"""The build of a cache folder: the shards no other builder holds, built in spawned workers (or
in this process) and written each as a folder that appears by one rename, then the merge."""

from __future__ import annotations

import concurrent.futures as futures
import json
import logging
import multiprocessing as mp
import os
import shutil
import time
import uuid
from collections.abc import Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np

from ptnet.data.cache.claims import POLL_SECONDS, Claims
from ptnet.data.cache.folder import open_folder, shard_plan
from ptnet.data.cache.layout import is_complete, record_files, shard_name
from ptnet.data.cache.merge import merge_shards
from ptnet.data.samples.builder import SampleBuilder, build_shard
from ptnet.data.samples.store import SampleShard, stored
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


def _build_shard(records: list[str]) -> SampleShard:
    source, builder = _worker
    return build_shard(builder, _records_scenarios(source, records))


def _lane_arrays(scene_lanes: Sequence[Sequence[np.ndarray]]) -> dict[str, np.ndarray]:
    """The :data:`~.layout.LANE_FILES` arrays of per-scene lane polylines."""
    lanes = [lane for scene in scene_lanes for lane in scene]
    return {
        "lane_points": (
            np.concatenate(lanes).astype(np.float32) if lanes else np.zeros((0, 2), np.float32)
        ),
        "lane_sizes": np.array([len(lane) for lane in lanes], dtype=np.int64),
        "scene_lane_counts": np.array([len(scene) for scene in scene_lanes], dtype=np.int64),
    }


def write_shard(folder: Path, shard: SampleShard) -> bool:
    """Write ``shard`` as the folder ``folder`` (built aside, then renamed into place).

    Returns:
        False if another builder wrote ``folder`` first (ours is discarded).
    """
    partial = folder.with_name(f"{folder.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    partial.mkdir(parents=True)
    arrays = {key: stored(key, value) for key, value in (shard.arrays or {}).items()}
    arrays |= _lane_arrays(shard.scene_lanes)
    for name, values in arrays.items():
        np.save(partial / f"{name}.npy", values, allow_pickle=False)
    meta = {
        "samples": len(shard.track_ids),
        "fields": sorted(shard.arrays or {}),
        "scene_ids": shard.scene_ids,
        "log_ids": shard.log_ids,
        "track_ids": shard.track_ids,
        "summary": shard.summary.to_json(),
        "files": record_files(partial, list(arrays)),
    }
    (partial / "meta.json").write_text(json.dumps(meta))
    try:
        partial.rename(folder)
    except OSError:  # the folder exists: a builder that lost the race for this shard
        shutil.rmtree(partial)
        return False
    return True


def _why_no_worker_pool() -> str | None:
    """Why this process cannot start a pool of spawned workers, or None where it can."""
    if mp.current_process().daemon:
        return "a daemonic process cannot have children"
    method = mp.get_start_method(allow_none=True)
    if method not in (None, *mp.get_all_start_methods()):
        return f"this process starts its children with {method!r} (e.g. a joblib sweep job)"
    return None


def _missing_shards(directory: Path, count: int) -> list[int]:
    """Indices of the shards of ``directory``'s plan of ``count`` shards not written yet."""
    return [i for i in range(count) if not (directory / "shards" / shard_name(i)).is_dir()]


def build_cache(
    source: ScenarioSource,
    builder: SampleBuilder,
    directory: Path,
    records_per_shard: int = 32,
    workers: int = 0,
    progress: bool = True,
    merge: bool = True,
) -> bool:
    """Build the shards of ``source`` into ``directory`` that no other builder holds, wait for
    the others' shards, and merge them (no-op when the cache is complete and its files are
    unchanged).

    Args:
        source: the dataset.
        builder: sample building (config and time grid).
        directory: the cache folder of this source and config.
        records_per_shard: records per shard (the unit of resumption and of sharing).
        workers: processes building shards (0 or 1: in this process).
        progress: show a progress bar over records.
        merge: merge once every shard exists; False returns as soon as no shard is left to
            claim (an array task whose launcher merges).

    Returns:
        whether the cache is complete.

    Raises:
        ValueError: the source lists no record, or ``records_per_shard < 1``.
        RuntimeError: a worker process could not start or died (naming the shard).
    """
    plan = open_folder(source, directory, shard_plan(source, records_per_shard))
    if plan.get("complete"):
        return True
    claims = Claims(directory / "claims")
    try:
        while True:
            _build_missing(source, builder, directory, plan, claims, workers, progress, merge)
            if not merge:
                return False
            if merge_shards(directory, plan, claims):
                return True
    finally:
        claims.close()


def _claim_next(directory: Path, count: int, claims: Claims, skip: set[int]) -> int | None:
    """A missing shard of the plan's ``count`` that this process now holds the claim on (none
    of ``skip``), or None when every missing shard is claimed."""
    for index in _missing_shards(directory, count):
        if index in skip or not claims.take(shard_name(index)):
            continue
        if not (directory / "shards" / shard_name(index)).is_dir():
            return index
        claims.release(shard_name(index))  # written since we looked: its builder held the claim
    return None


def _worker_pool(
    source: ScenarioSource, builder: SampleBuilder, capacity: int
) -> tuple[futures.ProcessPoolExecutor | None, int]:
    """``capacity`` spawned workers that build shards and their number, or (None, 1) where this
    process builds them itself (one shard at a time, or no pool can start here: logged)."""
    no_pool = _why_no_worker_pool() if capacity > 1 else None
    if no_pool:
        log.info("building the samples in this process, not in %d workers: %s", capacity, no_pool)
    if capacity > 1 and not no_pool:
        pool = futures.ProcessPoolExecutor(
            capacity,
            mp_context=mp.get_context("spawn"),
            initializer=_init_worker,
            initargs=(source, builder),
        )
        return pool, capacity
    _init_worker(source, builder)
    return None, 1


def _build_missing(
    source: ScenarioSource,
    builder: SampleBuilder,
    directory: Path,
    plan: dict,
    claims: Claims,
    workers: int,
    progress: bool,
    wait: bool,
) -> None:
    """Build every missing shard this process can claim, in ``workers`` spawned processes (or
    in this one); with ``wait``, until no shard is missing (waiting on, or taking over, other
    builders' claims)."""
    from tqdm.auto import tqdm

    shards = plan["shards"]
    missing = _missing_shards(directory, len(shards))
    if not missing:
        return
    total = sum(len(records) for records in shards)
    done_records = total - sum(len(shards[i]) for i in missing)
    if done_records:
        log.info("resuming the cache in %s: %d of %d records built", directory, done_records, total)
    executor, capacity = _worker_pool(source, builder, min(workers, len(missing)))
    bar = tqdm(
        total=total,
        initial=done_records,
        desc=f"preprocessing {source.name}",
        unit="record",
        disable=not progress,
        mininterval=2.0,
    )

    def finish(index: int, shard: SampleShard, started: float) -> None:
        _write_built(directory, index, shards, shard, started)
        claims.release(shard_name(index))
        bar.update(len(shards[index]))

    running: dict[futures.Future, tuple[int, float]] = {}
    try:
        while not is_complete(directory):  # complete: another builder merged
            while len(running) < capacity:
                skip = {index for index, _ in running.values()}
                index = _claim_next(directory, len(shards), claims, skip)
                if index is None:
                    break
                if executor is None:
                    finish(index, _build_shard(shards[index]), time.perf_counter())
                else:
                    try:  # the pool breaks when a worker dies, also between two results
                        future = executor.submit(_build_shard, shards[index])
                    except BrokenProcessPool as error:
                        building = sorted(i for i, _ in running.values()) or [index]
                        raise _worker_failure(directory, shards, building, error) from error
                    running[future] = (index, time.perf_counter())
            if not running:
                missing = _missing_shards(directory, len(shards))
                if not missing or not wait:
                    return
                time.sleep(POLL_SECONDS)  # the rest is claimed by other builders
                bar.n = total - sum(len(shards[i]) for i in missing)
                bar.refresh()
                continue
            done, _ = futures.wait(running, POLL_SECONDS, futures.FIRST_COMPLETED)
            for future in done:
                index, started = running.pop(future)
                try:
                    shard = future.result()
                except BrokenProcessPool as error:
                    raise _worker_failure(directory, shards, [index], error) from error
                finish(index, shard, started)
    except BaseException:
        if executor is not None:  # workers still building must not outlive the build
            for process in list((executor._processes or {}).values()):
                process.terminate()
        raise
    finally:
        bar.close()
        if executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)


def _worker_failure(
    directory: Path, shards: list[list[str]], building: list[int], error: BaseException
) -> RuntimeError:
    """The build's error for a worker pool that broke while the shards ``building`` were in
    its workers (found at a result, or when the next shard was handed out)."""
    named = ", ".join(
        f"shard {index} (records {shards[index][0]} .. {shards[index][-1]})" for index in building
    )
    return RuntimeError(
        f"a preprocessing worker could not start or died while building {named} of "
        f"{directory}: {error}; its traceback, if any, is in the log above"
    )


def _write_built(
    directory: Path, index: int, shards: list[list[str]], shard: SampleShard, started: float
) -> None:
    written = write_shard(directory / "shards" / shard_name(index), shard)
    log.info(
        "built shard %d of %d (%d records, %d samples) in %.1f s%s",
        index,
        len(shards),
        len(shards[index]),
        len(shard.track_ids),
        time.perf_counter() - started,
        "" if written else "; another builder wrote it first",
    )
