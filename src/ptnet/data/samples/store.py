"""Built samples held as arrays: a cache shard (:class:`SampleShard`, numpy) and a dataset
(:class:`SampleSet`, stacked tensors)."""

from __future__ import annotations

import mmap
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
import torch

from ptnet.data.batch import SCENE_FIELDS, Batch
from ptnet.data.samples.summary import PreprocessSummary


@dataclass
class SampleShard:
    """The samples of some scenes as numpy arrays (first dim = sample), and how they went.

    Attributes:
        scene_ids / log_ids / scene_lanes: per scene that kept at least one sample.
        track_ids: per sample, the track id of its actor.
        arrays: name -> ``[N, ...]``, or None when no scene kept a sample.
        summary: what was read, kept and dropped.
    """

    scene_ids: list[str] = field(default_factory=list)
    log_ids: list[str] = field(default_factory=list)
    scene_lanes: list[list[np.ndarray]] = field(default_factory=list)
    track_ids: list[str] = field(default_factory=list)
    arrays: dict[str, np.ndarray] | None = None
    summary: PreprocessSummary = field(default_factory=PreprocessSummary)


SAMPLE_FIELDS = (
    *(f.name for f in fields(Batch) if f.name not in SCENE_FIELDS),
    "trainable",
    "category",
    "label_kind",
    "goal_is_lane_change",
)
"""The fields a built sample holds (every :class:`~ptnet.data.batch.Batch` field and those the
DataModule and the tools read; the scene fields only with ``data.samples.scene.enabled``): a
cache whose samples hold others is of another layout. Change
it with the sample builder's output, and bump :data:`ptnet.data.cache.layout.CACHE_FORMAT`."""

FLOAT64_KEYS = ("origin", "yaw", "future_exact")
"""Fields kept in float64: the world pose (city frames reach 10 km, where float32 rounds to a
millimetre) and the scored ground truth (the benchmarks' official code scores in float64)."""


def stored(key: str, values: np.ndarray) -> np.ndarray:
    """``values`` of field ``key`` as datasets hold them: float64 in float32, except
    :data:`FLOAT64_KEYS`."""
    if values.dtype == np.float64 and key not in FLOAT64_KEYS:
        return values.astype(np.float32)
    return values


def stack_shards(shards: list[SampleShard]) -> SampleSet:
    """One :class:`SampleSet` from shards (in order); float64 arrays become float32, except
    :data:`FLOAT64_KEYS`.

    Raises:
        ValueError: no shard kept a sample (the message holds the summary).
    """
    summary = PreprocessSummary()
    for shard in shards:
        summary.merge(shard.summary)
    summary.log()
    kept = [shard for shard in shards if shard.arrays is not None]
    if not kept:
        raise ValueError("preprocessing kept no sample: " + "; ".join(summary.lines()))
    offsets = np.cumsum([0] + [len(shard.scene_ids) for shard in kept])
    tensors = {}
    for key in kept[0].arrays:
        parts = [shard.arrays[key] for shard in kept]
        if key == "scene":
            parts = [part + offset for part, offset in zip(parts, offsets, strict=False)]
        tensors[key] = torch.from_numpy(stored(key, np.concatenate(parts)))
    return SampleSet(
        tensors,
        [i for shard in kept for i in shard.scene_ids],
        [i for shard in kept for i in shard.log_ids],
        [lanes for shard in kept for lanes in shard.scene_lanes],
        summary,
        [track for shard in kept for track in shard.track_ids],
    )


@dataclass
class SampleSet:
    """All samples of a dataset as stacked tensors (first dim = sample), plus per-scene data.

    Attributes:
        tensors: name -> tensor ``[N, ...]`` (see :class:`ptnet.data.batch.Batch` for fields).
        scene_ids / log_ids: per scene; ``tensors["scene"]`` indexes them.
        scene_lanes: per scene, lane centerlines near its actors (world frame) for plots (read
            on demand from a memory-mapped cache).
        summary: how preprocessing went.
        track_ids: per sample, the track id of its actor.
        mappings: the memory mappings the tensors and lanes read (empty in RAM).
    """

    tensors: dict[str, torch.Tensor]
    scene_ids: list[str]
    log_ids: list[str]
    scene_lanes: Sequence[list[np.ndarray]]
    summary: PreprocessSummary
    track_ids: list[str]
    mappings: list[mmap.mmap] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.tensors["history"])

    def release_pages(self) -> None:
        """Drop the pages of the memory-mapped files from this process's resident set (they
        stay in the page cache, so the next read is a minor fault, not a disk read); no-op for
        samples in RAM."""
        for mapping in self.mappings:
            mapping.madvise(mmap.MADV_DONTNEED)

    def subset(self, index: torch.Tensor) -> SampleSet:
        """The samples at ``index`` ``[K]``, copied into RAM (scenes, lanes and summary are
        shared)."""
        return SampleSet(
            {key: value[index] for key, value in self.tensors.items()},
            self.scene_ids,
            self.log_ids,
            self.scene_lanes,
            self.summary,
            [self.track_ids[i] for i in index.tolist()],
        )

    def sample_logs(self) -> np.ndarray:
        """Log id of every sample ``[N]``."""
        return np.asarray(self.log_ids, dtype=object)[self.tensors["scene"].numpy()]
