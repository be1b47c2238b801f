"""The cache folder's layout: its format, file names and errors, and the writes and reads
every other part of the cache shares (atomic renames, checksums, ``.npy`` headers)."""

from __future__ import annotations

import hashlib
import json
import os
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np
import torch

CACHE_FORMAT = 19
"""Version of the cache layout and sample fields: bump it when either changes, so that caches
of another version are rebuilt (it is part of the cache folder's hash and of ``index.json``)."""


LANE_FILES = ("lane_points", "lane_sizes", "scene_lane_counts")
"""The scene lanes of a store: points ``[P, 2]`` (float32, world frame), points per lane
``[L]`` and lanes per scene ``[S]``."""


VERIFY_LEVELS = ("cheap", "full")
"""What a load checks: ``cheap`` the JSON files, the recorded sizes and the ``.npy`` headers
(a few bytes a file), ``full`` also every file's checksum (reads every byte)."""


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


def save_atomically(value: object, path: Path) -> None:
    """``torch.save`` to a partial file, then rename: readers never see half a file."""
    partial = path.with_name(f"{path.name}.partial-{os.getpid()}")
    torch.save(value, partial)
    partial.replace(path)


def write_json(path: Path, value: object) -> None:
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


def record_files(folder: Path, names: Sequence[str]) -> dict[str, dict]:
    """``{name: {"bytes", "blake2b"}}`` of the ``<name>.npy`` files in ``folder``."""
    files = {}
    for name in names:
        path = folder / f"{name}.npy"
        files[name] = {"bytes": path.stat().st_size, "blake2b": file_checksum(path)}
    return files


def npy_header(file: BinaryIO) -> tuple[tuple[int, ...], np.dtype]:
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


def shard_name(index: int) -> str:
    return f"{index:05d}"


def is_complete(directory: Path) -> bool:
    """Whether the cache's index says the store is merged."""
    try:
        return bool(json.loads((directory / "index.json").read_text()).get("complete"))
    except (OSError, ValueError):
        return False
