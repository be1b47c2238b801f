"""Verification of a cache folder: what a load checks (:data:`~.layout.VERIFY_LEVELS`), and
when a cheap load checks every checksum (no full check recorded, or the machine restarted since
the last one)."""

from __future__ import annotations

import json
import logging
import math
import socket
from pathlib import Path

from ptnet.data.batch import SCENE_FIELDS
from ptnet.data.cache.layout import (
    CACHE_FORMAT,
    VERIFY_LEVELS,
    CacheDamaged,
    CacheOutdated,
    file_checksum,
    npy_header,
    write_json,
)
from ptnet.data.samples.store import SAMPLE_FIELDS

log = logging.getLogger(__name__)

BOOT_ID_FILE = Path("/proc/sys/kernel/random/boot_id")
"""Linux's id of the running boot: a full check is recorded with it."""


def boot_id() -> str | None:
    """The id of this machine's running boot, or None where the system gives none."""
    try:
        return BOOT_ID_FILE.read_text().strip()
    except OSError:
        return None


def this_boot() -> dict:
    """The record of a full check made now: ``{"host", "boot"}``."""
    return {"host": socket.gethostname(), "boot": boot_id()}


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
            shape, dtype = npy_header(file)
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


def check_files(folder: Path, meta: dict, checksums: bool) -> None:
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


def read_meta(folder: Path, checksums: bool) -> dict:
    """The ``meta.json`` of a shard or store folder whose files pass their checks."""
    meta = _parse_meta(folder)
    check_files(folder, meta, checksums)
    return meta


def check_cache(directory: Path, verify: str = "cheap") -> tuple[dict, dict]:
    """The index and store meta of the complete cache folder ``directory``, written by this
    code's layout, whose files pass the checks of ``verify`` (:data:`VERIFY_LEVELS`).

    Raises:
        ValueError: ``verify`` is not one of :data:`VERIFY_LEVELS`.
        RuntimeError: the cache is incomplete.
        CacheOutdated: its ``index.json`` or ``meta.json`` has another format, or its samples
            other fields than :data:`~ptnet.data.samples.store.SAMPLE_FIELDS` (and the optional
            :data:`~ptnet.data.batch.SCENE_FIELDS`).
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
    unknown = sorted(set(meta["fields"]) - set(SAMPLE_FIELDS) - set(SCENE_FIELDS))
    if meta["samples"] and (missing or unknown):
        raise CacheOutdated(
            f"{store / 'meta.json'}: the samples lack the fields {missing} and hold {unknown} "
            f"that this code does not read (written by other code of format {CACHE_FORMAT}?)"
        )
    check_files(store, meta, checksums=verify == "full")
    return plan, meta


def why_check_fully(plan: dict) -> str | None:
    """Why a cheap load of the cache whose index is ``plan`` checks every checksum, or None:
    no full check is recorded, or this machine restarted since its last one (a machine that
    crashed may have lost written pages that a rename made visible)."""
    checked = plan.get("checked")
    if not isinstance(checked, dict):
        return "no full check of it is recorded"
    if checked.get("host") == socket.gethostname() and checked.get("boot") != boot_id():
        return "this machine restarted since its last full check (a crash may lose written pages)"
    return None


def record_full_check(directory: Path, plan: dict) -> None:
    """Record in ``index.json`` that the cache ``plan`` passed a full check now (unless the
    index changed since it was read: a builder took the folder over)."""
    index_path = directory / "index.json"
    try:
        if json.loads(index_path.read_text()) == plan:
            write_json(index_path, plan | {"checked": this_boot()})
    except (OSError, ValueError) as error:  # e.g. a read-only cache folder: checked again later
        log.info("cannot record the full check of %s: %s", directory, error)
