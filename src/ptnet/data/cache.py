"""The sample cache: sharded, resumable preprocessing that concurrent builders share, and a
memory-mapped store that loads without unpickling.

A source lists its records (files, logs, scenes: units that load independently). The records
are cut into shards of ``records_per_shard``. A builder claims a shard (an exclusive-create
claim file, kept fresh by a heartbeat), builds it in a worker process and writes it as a folder
that appears by one rename; so builders started together (sweep jobs, DDP ranks, array tasks,
``python -m ptnet.tasks.preprocess``) split the shards, an interrupted build resumes with the
missing ones, and the claim of a builder that stopped (its process is gone, or its heartbeat is
older than :data:`STALE_SECONDS`) is taken over. Correctness never rests on the claims: shards are
deterministic and written atomically, so a shard built twice (a lost race) is only work
repeated. When every shard exists, one builder (holding the ``merge`` claim) concatenates them
into one ``.npy`` file per field, float64 fields in float32 except
:data:`~ptnet.data.samples.store.FLOAT64_KEYS`, and the shards are deleted.

The merged store is read with ``np.load(mmap_mode=...)`` and JSON: no pickle runs, the samples
stay on disk and in the page cache (shared by every process that reads them), and a split or a
training fraction touches only its own rows. Every file's size and BLAKE2 checksum are recorded
at writing. Verification (:data:`VERIFY_LEVELS`): every load makes the cheap checks (the JSON
files parse, every recorded file exists with its recorded size, each ``.npy`` header parses and
its shape and dtype fill exactly the file, the rows agree with ``meta.json``); every checksum is
checked where it matters: by the merge (it reads back what it wrote, before the cache is marked
complete), at the first load after this machine restarted (every file appears by rename, so a
process that crashed leaves no half file; a machine that crashed may have lost written pages
that the rename made visible), and on request (``verify="full"``, ``data.cache_verify``). A file
that fails raises :class:`CacheDamaged` naming it; a cache written by another layout (format or
sample fields) raises :class:`CacheOutdated`; the DataModule rebuilds either with one warning.

Layout of a cache folder::

    <cache_dir>/<source name>-<hash>/index.json      format, source, shard plan, complete
                                    /listing.json    size and mtime of every dataset file
                                    /claims/00000    who builds shard 0 (JSON), heartbeat mtime
                                    /shards/00000/   a built shard: <field>.npy, meta.json
                                    /samples/        the merged store: <field>.npy, meta.json
                                    /summary.txt
"""

from __future__ import annotations

import concurrent.futures as futures
import hashlib
import io
import json
import logging
import math
import mmap
import multiprocessing as mp
import os
import shutil
import socket
import threading
import time
import uuid
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import BinaryIO

import numpy as np
import torch

from ptnet.data.samples.builder import SampleBuilder, build_shard
from ptnet.data.samples.store import SAMPLE_FIELDS, SampleSet, SampleShard, stored
from ptnet.data.samples.summary import PreprocessSummary
from ptnet.data.scenario import Scenario
from ptnet.data.sources.base import ScenarioSource

log = logging.getLogger(__name__)

CACHE_FORMAT = 15
"""Version of the cache layout and sample fields: bump it when either changes, so that caches
of another version are rebuilt (it is part of the cache folder's hash and of ``index.json``)."""
HEARTBEAT_SECONDS = 10.0
"""How often a builder refreshes the mtime of its claims."""
STALE_SECONDS = 120.0
"""A claim whose heartbeat is older than this is taken over (its builder stopped)."""
POLL_SECONDS = 1.0
"""How often a builder waiting for shards (or the merge) of other builders looks again."""
LANE_FILES = ("lane_points", "lane_sizes", "scene_lane_counts")
"""The scene lanes of a store: points ``[P, 2]`` (float32, world frame), points per lane
``[L]`` and lanes per scene ``[S]``."""


VERIFY_LEVELS = ("cheap", "full")
"""What a load checks: ``cheap`` the JSON files, the recorded sizes and the ``.npy`` headers
(a few bytes a file), ``full`` also every file's checksum (reads every byte)."""
BOOT_ID_FILE = Path("/proc/sys/kernel/random/boot_id")
"""Linux's id of the running boot: a full check is recorded with it."""


class CacheUnusable(Exception):
    """A cache folder that cannot be read as it is (the DataModule rebuilds it)."""

    what = "unusable"


class CacheDamaged(CacheUnusable):
    """A cache file is missing, truncated or altered; the message names it."""

    what = "damaged"


class CacheOutdated(CacheUnusable):
    """A cache written by another layout (format or sample fields); the message names the file
    and how it differs."""

    what = "of another layout"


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


def save_atomically(value: object, path: Path) -> None:
    """``torch.save`` to a partial file, then rename: readers never see half a file."""
    partial = path.with_name(f"{path.name}.partial-{os.getpid()}")
    torch.save(value, partial)
    partial.replace(path)


def _write_json(path: Path, value: object) -> None:
    """Write JSON to a partial file, then rename."""
    partial = path.with_name(f"{path.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    partial.write_text(json.dumps(value, indent=1))
    partial.replace(path)


def file_checksum(path: Path) -> str:
    """BLAKE2b (16 bytes, hex) of a file's bytes, read in 16 MiB blocks."""
    digest = hashlib.blake2b(digest_size=16)
    with path.open("rb") as file:
        while block := file.read(1 << 24):
            digest.update(block)
    return digest.hexdigest()


def _record_files(folder: Path, names: Sequence[str]) -> dict[str, dict]:
    """``{name: {"bytes", "blake2b"}}`` of the ``<name>.npy`` files in ``folder``."""
    files = {}
    for name in names:
        path = folder / f"{name}.npy"
        files[name] = {"bytes": path.stat().st_size, "blake2b": file_checksum(path)}
    return files


def _boot_id() -> str | None:
    """The id of this machine's running boot, or None where the system gives none."""
    try:
        return BOOT_ID_FILE.read_text().strip()
    except OSError:
        return None


def _this_boot() -> dict:
    """The record of a full check made now: ``{"host", "boot"}``."""
    return {"host": socket.gethostname(), "boot": _boot_id()}


def _check_file(path: Path, expected: dict, checksum: bool) -> tuple[int, ...]:
    """The shape of the ``.npy`` file ``path`` that has its recorded size (``expected``:
    ``{"bytes", "blake2b"}``) and a header whose shape and dtype fill the file exactly; with
    ``checksum``, its recorded checksum too.

    Raises:
        CacheDamaged: naming the file and the check it fails.
    """
    if not path.is_file():
        raise CacheDamaged(f"{path}: missing")
    size = path.stat().st_size
    if size != expected["bytes"]:
        raise CacheDamaged(f"{path}: {size} bytes, written with {expected['bytes']}")
    try:
        with path.open("rb") as file:
            shape, dtype = _npy_header(file)
            data_bytes = size - file.tell()
    except ValueError as error:
        raise CacheDamaged(f"{path}: .npy header unreadable ({error})") from None
    if data_bytes != math.prod(shape) * dtype.itemsize:
        raise CacheDamaged(
            f"{path}: its header's {shape} {dtype} needs {math.prod(shape) * dtype.itemsize} "
            f"bytes of data, the file holds {data_bytes}"
        )
    if checksum and file_checksum(path) != expected["blake2b"]:
        raise CacheDamaged(f"{path}: checksum differs from the one written")
    return shape


def _parse_meta(folder: Path) -> dict:
    """The ``meta.json`` of a shard or store folder, its entries read.

    Raises:
        CacheDamaged: it is missing, unreadable or lacks an entry.
    """
    meta_path = folder / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
        samples, files = meta["samples"], meta["files"]
        if len(meta["track_ids"]) != samples:
            raise ValueError(f"{len(meta['track_ids'])} track ids for {samples} samples")
        if len(meta["scene_ids"]) != len(meta["log_ids"]) or not isinstance(meta["fields"], list):
            raise ValueError("as many log ids as scene ids and a list of fields expected")
        if not all({"bytes", "blake2b"} <= record.keys() for record in files.values()):
            raise ValueError("every file record needs its bytes and blake2b")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise CacheDamaged(f"{meta_path}: unreadable ({type(error).__name__}: {error})") from None
    return meta


def _check_files(folder: Path, meta: dict, checksums: bool) -> None:
    """Check the files ``meta`` (a :func:`_parse_meta`) records in ``folder``
    (:func:`_check_file`; ``checksums``: the full check) and that their rows agree with it.

    Raises:
        CacheDamaged: naming the file that is missing, of the wrong size, header, row count or
            checksum.
    """
    meta_path = folder / "meta.json"
    rows = {name: meta["samples"] for name in meta["fields"]}
    rows["scene_lane_counts"] = len(meta["scene_ids"])
    for name, expected in meta["files"].items():
        path = folder / f"{name}.npy"
        shape = _check_file(path, expected, checksums)
        if name in rows and shape[:1] != (rows[name],):
            raise CacheDamaged(f"{path}: {shape[:1]} rows, {meta_path} counts {rows[name]}")
    unrecorded = sorted(set(rows) - set(meta["files"])) if meta["samples"] else []
    if unrecorded:
        raise CacheDamaged(f"{meta_path}: records no file of {unrecorded}")


def _read_meta(folder: Path, checksums: bool) -> dict:
    """The ``meta.json`` of a shard or store folder whose files pass their checks."""
    meta = _parse_meta(folder)
    _check_files(folder, meta, checksums)
    return meta


def _lane_arrays(scene_lanes: Sequence[Sequence[np.ndarray]]) -> dict[str, np.ndarray]:
    """The :data:`LANE_FILES` arrays of per-scene lane polylines."""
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
        "files": _record_files(partial, list(arrays)),
    }
    (partial / "meta.json").write_text(json.dumps(meta))
    try:
        partial.rename(folder)
    except OSError:  # the folder exists: a builder that lost the race for this shard
        shutil.rmtree(partial)
        return False
    return True


class _Claims:
    """This process's claims on the builds of a cache folder (files under ``claims/``), their
    heartbeat kept by a thread.

    A claim file holds ``{"host", "pid", "token"}``; it is taken with an exclusive create, and
    taken over (renamed aside first, so that only one taker wins) when it is stale: its builder
    ran on this host and its process is gone, or its mtime is older than
    :data:`STALE_SECONDS`.
    """

    def __init__(self, folder: Path):
        self.folder = folder
        self.folder.mkdir(parents=True, exist_ok=True)
        self.token = uuid.uuid4().hex
        self.held: set[Path] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True, name="cache-claims")
        self._thread.start()

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_SECONDS):
            with self._lock:
                for path in list(self.held):
                    try:
                        os.utime(path)
                    except FileNotFoundError:  # taken over as stale: our build still counts
                        self.held.discard(path)

    def is_stale(self, path: Path) -> bool:
        try:
            age = time.time() - path.stat().st_mtime
            owner = json.loads(path.read_text())
        except FileNotFoundError:
            return False
        except ValueError:  # being written (or written by a builder that died right then)
            return age > STALE_SECONDS
        if owner.get("host") == socket.gethostname() and not _process_alive(owner.get("pid")):
            return True
        return age > STALE_SECONDS

    def take(self, name: str) -> bool:
        """Claim ``name``; False if a live builder holds it."""
        path = self.folder / name
        for _ in range(2):
            try:
                descriptor = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                if not self.is_stale(path):
                    return False
                aside = path.with_name(f"{name}.stale-{self.token}")
                try:
                    path.rename(aside)
                except FileNotFoundError:
                    return False
                log.warning("%s: its builder stopped; taking its claim over", path)
                aside.unlink(missing_ok=True)
                continue
            owner = {"host": socket.gethostname(), "pid": os.getpid(), "token": self.token}
            with os.fdopen(descriptor, "w") as file:
                json.dump(owner, file)
            with self._lock:
                self.held.add(path)
            return True
        return False

    def release(self, name: str) -> None:
        path = self.folder / name
        with self._lock:
            self.held.discard(path)
        try:
            if json.loads(path.read_text()).get("token") == self.token:
                path.unlink()
        except (FileNotFoundError, ValueError):
            pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        for path in list(self.held):
            self.release(path.name)


def _process_alive(pid: object) -> bool:
    if not isinstance(pid, int):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _why_no_worker_pool() -> str | None:
    """Why this process cannot start a pool of spawned workers, or None where it can."""
    if mp.current_process().daemon:
        return "a daemonic process cannot have children"
    method = mp.get_start_method(allow_none=True)
    if method not in (None, *mp.get_all_start_methods()):
        return f"this process starts its children with {method!r} (e.g. a joblib sweep job)"
    return None


def _shard_name(index: int) -> str:
    return f"{index:05d}"


def _plan(source: ScenarioSource, records_per_shard: int) -> dict:
    if records_per_shard < 1:
        raise ValueError(f"records_per_shard must be >= 1, got {records_per_shard}")
    records = source.records()
    if not records:
        raise ValueError(f"data source {source.name!r} lists no record (is data.root right?)")
    return {
        "format": CACHE_FORMAT,
        "source": source.name,
        "records_per_shard": records_per_shard,
        "shards": [
            records[start : start + records_per_shard]
            for start in range(0, len(records), records_per_shard)
        ],
        "complete": False,
    }


def file_listing(source: ScenarioSource) -> dict[str, list[int]]:
    """``{path: [size, mtime_ns]}`` of every file the source's records read (one stat each)."""
    listing = {}
    for path in source.files():
        try:
            stat = path.stat()
        except FileNotFoundError:
            listing[str(path)] = [-1, -1]
        else:
            listing[str(path)] = [stat.st_size, stat.st_mtime_ns]
    return listing


def _listing_change(stored: dict[str, list[int]], current: dict[str, list[int]]) -> str | None:
    """What changed between two listings, in words, or None."""
    added = sorted(set(current) - set(stored))
    removed = sorted(set(stored) - set(current))
    changed = sorted(p for p in set(stored) & set(current) if stored[p] != current[p])
    if not (added or removed or changed):
        return None
    parts = [
        f"{len(names)} {what} (e.g. {names[0]})"
        for names, what in ((added, "added"), (removed, "removed"), (changed, "changed"))
        if names
    ]
    return "dataset files " + ", ".join(parts)


def _open_folder(source: ScenarioSource, directory: Path, plan: dict) -> dict:
    """The cache folder's index, made fresh where it is missing, of another format, of another
    shard plan, or built from files that have changed since (each said in a warning)."""
    index_path = directory / "index.json"
    if index_path.exists():
        try:
            previous = json.loads(index_path.read_text())
        except ValueError:
            previous = None
        if not isinstance(previous, dict):
            previous, problem = None, f"{index_path} is unreadable"
        elif previous.get("format") != CACHE_FORMAT:
            problem = f"it has format {previous.get('format')}, this code reads {CACHE_FORMAT}"
        elif previous.get("shards") != plan["shards"]:
            problem = "the dataset's records changed"
        else:
            try:
                stored = json.loads((directory / "listing.json").read_text())
            except (OSError, ValueError):
                stored = None
            change = (
                "listing.json is missing"
                if stored is None
                else _listing_change(stored, file_listing(source))
            )
            if change is None:
                return previous
            problem = change
        log.warning("rebuilding the sample cache in %s: %s", directory, problem)
        shutil.rmtree(directory, ignore_errors=True)
    else:
        _note_older_caches(directory)
    directory.mkdir(parents=True, exist_ok=True)
    _write_json(directory / "listing.json", file_listing(source))
    _write_json(index_path, plan)
    return plan


def _note_older_caches(directory: Path) -> None:
    """Say in one warning where caches of this source in another format lie beside
    ``directory``: never read (the format is part of the folder's hash), left in place."""
    others = []
    for sibling in sorted(directory.parent.glob(f"{directory.name.rsplit('-', 1)[0]}-*")):
        try:
            found = json.loads((sibling / "index.json").read_text()).get("format")
        except (OSError, ValueError, AttributeError):
            continue
        if found != CACHE_FORMAT:
            size = sum(f.stat().st_size for f in sibling.rglob("*") if f.is_file())
            others.append(f"{sibling} (format {found}, {size / 1e9:.2f} GB)")
    if others:
        log.warning(
            "%d sample cache(s) of this source in another format are not read: %s; this code "
            "writes format %d, so it builds a new cache in %s and leaves them in place "
            "(delete them with `rm -r` to free the space)",
            len(others),
            ", ".join(others),
            CACHE_FORMAT,
            directory,
        )


def _missing_shards(directory: Path, count: int) -> list[int]:
    """Indices of the shards of ``directory``'s plan of ``count`` shards not written yet."""
    return [i for i in range(count) if not (directory / "shards" / _shard_name(i)).is_dir()]


def is_complete(directory: Path) -> bool:
    """Whether the cache's index says the store is merged."""
    try:
        return bool(json.loads((directory / "index.json").read_text()).get("complete"))
    except (OSError, ValueError):
        return False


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
    plan = _open_folder(source, directory, _plan(source, records_per_shard))
    if plan.get("complete"):
        return True
    claims = _Claims(directory / "claims")
    try:
        while True:
            _build_missing(source, builder, directory, plan, claims, workers, progress, merge)
            if not merge:
                return False
            if _merge(directory, plan, claims):
                return True
    finally:
        claims.close()


def _claim_next(directory: Path, count: int, claims: _Claims, skip: set[int]) -> int | None:
    """A missing shard of the plan's ``count`` that this process now holds the claim on (none
    of ``skip``), or None when every missing shard is claimed."""
    for index in _missing_shards(directory, count):
        if index in skip or not claims.take(_shard_name(index)):
            continue
        if not (directory / "shards" / _shard_name(index)).is_dir():
            return index
        claims.release(_shard_name(index))  # written since we looked: its builder held the claim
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
    claims: _Claims,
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
        claims.release(_shard_name(index))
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
    written = write_shard(directory / "shards" / _shard_name(index), shard)
    log.info(
        "built shard %d of %d (%d records, %d samples) in %.1f s%s",
        index,
        len(shards),
        len(shards[index]),
        len(shard.track_ids),
        time.perf_counter() - started,
        "" if written else "; another builder wrote it first",
    )


def _merge(directory: Path, plan: dict, claims: _Claims) -> bool:
    """Merge the shards into ``samples/`` if this process holds the merge claim; wait while
    another builder merges. False if a shard was found damaged (it is deleted, to be built
    again)."""
    index_path = directory / "index.json"
    while not claims.take("merge"):
        time.sleep(POLL_SECONDS)
        if is_complete(directory):
            return True
    try:
        if is_complete(directory):
            return True
        metas = []
        for i in range(len(plan["shards"])):
            folder = directory / "shards" / _shard_name(i)
            try:
                metas.append(_read_meta(folder, checksums=True))
            except CacheDamaged as error:
                log.warning("%s: building shard %d again", error, i)
                shutil.rmtree(folder, ignore_errors=True)
                return False
        _write_store(directory, metas)
        plan["complete"] = True
        plan["checked"] = _this_boot()
        _write_json(index_path, plan)
        shutil.rmtree(directory / "shards", ignore_errors=True)
    finally:
        claims.release("merge")
    return True


def _write_store(directory: Path, metas: list[dict]) -> None:
    """Concatenate the shards (in plan order) into ``<directory>/samples/``, field by field,
    each file checked by reading it back (:func:`_write_concatenated`)."""
    shards = directory / "shards"
    summary = PreprocessSummary()
    for meta in metas:
        summary.merge(PreprocessSummary.from_json(meta["summary"]))
    kept = [(i, meta) for i, meta in enumerate(metas) if meta["samples"]]
    partial = directory / f"samples.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    partial.mkdir()
    names = [*kept[0][1]["fields"], *LANE_FILES] if kept else []
    scene_counts = [len(meta["scene_ids"]) for _, meta in kept]
    files = {
        name: _write_concatenated(
            [shards / _shard_name(i) / f"{name}.npy" for i, _ in kept],
            scene_counts if name == "scene" else None,
            partial / f"{name}.npy",
        )
        for name in names
    }
    meta = {
        "format": CACHE_FORMAT,
        "samples": sum(meta["samples"] for _, meta in kept),
        "fields": kept[0][1]["fields"] if kept else [],
        "scene_ids": [i for _, meta in kept for i in meta["scene_ids"]],
        "log_ids": [i for _, meta in kept for i in meta["log_ids"]],
        "track_ids": [i for _, meta in kept for i in meta["track_ids"]],
        "summary": summary.to_json(),
        "files": files,
    }
    (partial / "meta.json").write_text(json.dumps(meta))
    shutil.rmtree(directory / "samples", ignore_errors=True)
    partial.rename(directory / "samples")
    (directory / "summary.txt").write_text("\n".join(summary.lines()) + "\n")


def _write_concatenated(parts: list[Path], scene_counts: list[int] | None, path: Path) -> dict:
    """Write the ``.npy`` files ``parts`` (one shard's in memory at a time) as one file
    ``path``, their scene indices offset by the ``scene_counts`` of the shards before where
    given; then read it back against the checksum of the bytes handed to it.

    Returns:
        its record ``{"bytes", "blake2b"}``.

    Raises:
        CacheDamaged: the file reads back other bytes than were written.
    """
    shapes = []
    for part_path in parts:
        with part_path.open("rb") as file:
            part_shape, dtype = _npy_header(file)
        shapes.append(part_shape)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header,
        {
            "descr": np.lib.format.dtype_to_descr(dtype),
            "fortran_order": False,
            "shape": (sum(shape[0] for shape in shapes), *shapes[0][1:]),
        },
    )
    digest = hashlib.blake2b(header.getvalue(), digest_size=16)
    scene_offsets = np.cumsum([0, *scene_counts]) if scene_counts is not None else None
    with path.open("wb") as out:
        out.write(header.getvalue())
        for i, part_path in enumerate(parts):
            part = np.load(part_path, allow_pickle=False)
            if scene_offsets is not None:
                part = part + int(scene_offsets[i])
            data = np.ascontiguousarray(part, dtype=dtype).reshape(-1).view(np.uint8)
            out.write(data)
            digest.update(data)
    if file_checksum(path) != digest.hexdigest():
        raise CacheDamaged(f"{path}: reads back other bytes than were written (disk failing?)")
    return {"bytes": path.stat().st_size, "blake2b": digest.hexdigest()}


class SceneLanes(Sequence):
    """Per scene, its lane centerlines ``[P, 2]`` (world frame), read from the store's lane
    arrays on demand."""

    def __init__(self, points: np.ndarray, sizes: np.ndarray, counts: np.ndarray):
        self.points = points
        self.lane_starts = np.concatenate([[0], np.cumsum(sizes)])
        self.scene_starts = np.concatenate([[0], np.cumsum(counts)])

    def __len__(self) -> int:
        return len(self.scene_starts) - 1

    def __getitem__(self, scene: int) -> list[np.ndarray]:
        if not -len(self) <= scene < len(self):
            raise IndexError(f"scene {scene} of {len(self)}")
        scene %= len(self)
        first, last = self.scene_starts[scene], self.scene_starts[scene + 1]
        return [
            np.array(self.points[self.lane_starts[i] : self.lane_starts[i + 1]])
            for i in range(first, last)
        ]


def check_cache(directory: Path, verify: str = "cheap") -> tuple[dict, dict]:
    """The index and store meta of the complete cache folder ``directory``, written by this
    code's layout, whose files pass the checks of ``verify`` (:data:`VERIFY_LEVELS`).

    Raises:
        ValueError: ``verify`` is not one of :data:`VERIFY_LEVELS`.
        RuntimeError: the cache is incomplete.
        CacheOutdated: its ``index.json`` or ``meta.json`` has another format, or its samples
            other fields than :data:`~ptnet.data.samples.store.SAMPLE_FIELDS`.
        CacheDamaged: a file fails its checks (the message names it).
    """
    if verify not in VERIFY_LEVELS:
        raise ValueError(f"verify must be one of {list(VERIFY_LEVELS)}, got {verify!r}")
    index_path = directory / "index.json"
    try:
        plan = json.loads(index_path.read_text())
        found = plan.get("format")
    except (OSError, ValueError, AttributeError) as error:
        raise CacheDamaged(f"{index_path}: unreadable ({error})") from None
    if found != CACHE_FORMAT:
        raise CacheOutdated(f"{index_path}: format {found}, this code reads format {CACHE_FORMAT}")
    if not plan.get("complete"):
        raise RuntimeError(f"the sample cache in {directory} is incomplete: build it first")
    store = directory / "samples"
    meta = _parse_meta(store)
    if meta.get("format") != CACHE_FORMAT:
        raise CacheOutdated(
            f"{store / 'meta.json'}: format {meta.get('format')}, this code reads format "
            f"{CACHE_FORMAT}"
        )
    missing = sorted(set(SAMPLE_FIELDS) - set(meta["fields"]))
    unknown = sorted(set(meta["fields"]) - set(SAMPLE_FIELDS))
    if meta["samples"] and (missing or unknown):
        raise CacheOutdated(
            f"{store / 'meta.json'}: the samples lack the fields {missing} and hold {unknown} "
            f"that this code does not read (written by other code of format {CACHE_FORMAT}?)"
        )
    _check_files(store, meta, checksums=verify == "full")
    return plan, meta


def _why_check_fully(plan: dict) -> str | None:
    """Why a cheap load of the cache whose index is ``plan`` checks every checksum, or None:
    no full check is recorded, or this machine restarted since its last one (a machine that
    crashed may have lost written pages that a rename made visible)."""
    checked = plan.get("checked")
    if not isinstance(checked, dict):
        return "no full check of it is recorded"
    if checked.get("host") == socket.gethostname() and checked.get("boot") != _boot_id():
        return "this machine restarted since its last full check (a crash may lose written pages)"
    return None


def _record_full_check(directory: Path, plan: dict) -> None:
    """Record in ``index.json`` that the cache ``plan`` passed a full check now (unless the
    index changed since it was read: a builder took the folder over)."""
    index_path = directory / "index.json"
    try:
        if json.loads(index_path.read_text()) == plan:
            _write_json(index_path, plan | {"checked": _this_boot()})
    except (OSError, ValueError) as error:  # e.g. a read-only cache folder: checked again later
        log.info("cannot record the full check of %s: %s", directory, error)


def load_cache(directory: Path, in_memory: bool = False, verify: str = "cheap") -> SampleSet:
    """The samples of a complete cache folder, memory-mapped (``in_memory``: read into RAM),
    after the checks of ``verify`` (:data:`VERIFY_LEVELS`; a cheap load checks every checksum
    where :func:`_why_check_fully` says); logs the summary (``summary.txt`` holds it).

    Raises:
        ValueError: ``verify`` is no level, or preprocessing kept no sample (the message holds
            the summary).
        RuntimeError: the cache is incomplete.
        CacheOutdated: the cache was written by another layout (the message says how).
        CacheDamaged: a file of the store fails its checks (the message names it).
    """
    plan, meta = check_cache(directory, verify)
    store = directory / "samples"
    why = _why_check_fully(plan) if verify == "cheap" else None
    if why:
        log.info("checking every checksum of %s: %s", directory, why)
        _check_files(store, meta, checksums=True)
    if why or (verify == "full" and plan.get("checked") != _this_boot()):
        _record_full_check(directory, plan)
    try:
        summary = PreprocessSummary.from_json(meta["summary"])
    except (ValueError, TypeError, KeyError) as error:
        raise CacheDamaged(f"{store / 'meta.json'}: summary unreadable ({error})") from None
    summary.log()
    if not meta["samples"]:
        raise ValueError("preprocessing kept no sample: " + "; ".join(summary.lines()))
    maps: list[mmap.mmap] = []

    def read(name: str) -> np.ndarray:
        path = store / f"{name}.npy"
        try:
            if in_memory:
                return np.load(path, allow_pickle=False)
            values, mapping = map_npy(path)
        except ValueError as error:
            raise CacheDamaged(f"{path}: {error}") from None
        maps.append(mapping)
        return values

    with warnings.catch_warnings():  # read-only on purpose: see map_npy
        warnings.filterwarnings("ignore", "The given NumPy array is not writable")
        tensors = {name: torch.from_numpy(read(name)) for name in meta["fields"]}
    lanes = SceneLanes(*(read(name) for name in LANE_FILES))
    _check_lanes(store, lanes)
    return SampleSet(
        tensors, meta["scene_ids"], meta["log_ids"], lanes, summary, meta["track_ids"], maps
    )


def _check_lanes(store: Path, lanes: SceneLanes) -> None:
    """Check that the lane sizes fill the lane points and the per-scene counts the sizes.

    Raises:
        CacheDamaged: naming the file whose sums disagree.
    """
    points, sizes = len(lanes.points), len(lanes.lane_starts) - 1
    if lanes.lane_starts[-1] != points:
        raise CacheDamaged(
            f"{store / 'lane_sizes.npy'}: sums to {lanes.lane_starts[-1]} points, "
            f"lane_points.npy holds {points}"
        )
    if lanes.scene_starts[-1] != sizes:
        raise CacheDamaged(
            f"{store / 'scene_lane_counts.npy'}: sums to {lanes.scene_starts[-1]} lanes, "
            f"lane_sizes.npy holds {sizes}"
        )


def _npy_header(file: BinaryIO) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of the ``.npy`` file open at its start; leaves it at the data.

    Raises:
        ValueError: not a ``.npy`` header of a C-ordered array of plain values.
    """
    version = np.lib.format.read_magic(file)
    read_header = {
        (1, 0): np.lib.format.read_array_header_1_0,
        (2, 0): np.lib.format.read_array_header_2_0,
    }.get(version)
    if read_header is None:
        raise ValueError(f"npy format version {version} is not read here")
    shape, fortran_order, dtype = read_header(file)
    if fortran_order or dtype.hasobject:
        raise ValueError("not a C-ordered array of plain values")
    return shape, dtype


def map_npy(path: Path) -> tuple[np.ndarray, mmap.mmap]:
    """A ``.npy`` file's array mapped read-only (pages read on demand; a write into it faults,
    so nothing can change a cached sample in place), and its mapping
    (:meth:`SampleSet.release_pages` drops the mapped pages).

    Raises:
        ValueError: the header is not a C-ordered array's, or the file is too short for it.
    """
    with path.open("rb") as file:
        shape, dtype = _npy_header(file)
        offset = file.tell()
        size = os.fstat(file.fileno()).st_size
        count = math.prod(shape)
        if size < offset + count * dtype.itemsize:
            raise ValueError(f"{size} bytes hold fewer than the header's {shape} {dtype}")
        mapping = mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ)
    values = np.frombuffer(mapping, dtype=dtype, count=count, offset=offset).reshape(shape)
    return values, mapping
