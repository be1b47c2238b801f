"""The load of a complete cache's store: memory-mapped (or read into RAM), no pickle run, after
the checks of :mod:`.checks`."""

from __future__ import annotations

import logging
import math
import mmap
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from ptnet.data.cache.checks import (
    check_cache,
    check_files,
    record_full_check,
    this_boot,
    why_check_fully,
)
from ptnet.data.cache.layout import LANE_FILES, CacheDamaged, npy_header
from ptnet.data.samples.store import SampleSet
from ptnet.data.samples.summary import PreprocessSummary

log = logging.getLogger(__name__)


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


def load_cache(directory: Path, in_memory: bool = False, verify: str = "cheap") -> SampleSet:
    """The samples of a complete cache folder, memory-mapped (``in_memory``: read into RAM),
    after the checks of ``verify`` (:data:`~.layout.VERIFY_LEVELS`; a cheap load checks every
    checksum where :func:`~.checks.why_check_fully` says); logs the summary (``summary.txt``
    holds it).

    Raises:
        ValueError: ``verify`` is no level, or preprocessing kept no sample (the message holds
            the summary).
        RuntimeError: the cache is incomplete.
        CacheOutdated: the cache was written by another layout (the message says how).
        CacheDamaged: a file of the store fails its checks (the message names it).
    """
    plan, meta = check_cache(directory, verify)
    store = directory / "samples"
    why = why_check_fully(plan) if verify == "cheap" else None
    if why:
        log.info("checking every checksum of %s: %s", directory, why)
        check_files(store, meta, checksums=True)
    if why or (verify == "full" and plan.get("checked") != this_boot()):
        record_full_check(directory, plan)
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


def map_npy(path: Path) -> tuple[np.ndarray, mmap.mmap]:
    """A ``.npy`` file's array mapped read-only (pages read on demand; a write into it faults,
    so nothing can change a cached sample in place), and its mapping
    (:meth:`SampleSet.release_pages` drops the mapped pages).

    Raises:
        ValueError: the header is not a C-ordered array's, or the file is too short for it.
    """
    with path.open("rb") as file:
        shape, dtype = npy_header(file)
        offset = file.tell()
        size = os.fstat(file.fileno()).st_size
        count = math.prod(shape)
        if size < offset + count * dtype.itemsize:
            raise ValueError(f"{size} bytes hold fewer than the header's {shape} {dtype}")
        mapping = mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ)
    values = np.frombuffer(mapping, dtype=dtype, count=count, offset=offset).reshape(shape)
    return values, mapping
