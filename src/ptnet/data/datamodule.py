"""The LightningDataModule: cached samples, splits by log, nested training fractions."""

from __future__ import annotations

import hashlib
import logging
import math
import shutil
from collections.abc import Callable
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from ptnet.contracts.fallback import FALLBACK_REASONS
from ptnet.data.batch import Batch
from ptnet.data.cache.build import build_cache
from ptnet.data.cache.layout import CACHE_FORMAT, VERIFY_LEVELS, CacheUnusable, save_atomically
from ptnet.data.cache.load import load_cache
from ptnet.data.prefetch import PrefetchingLoader, prefetch_depth
from ptnet.data.samples.builder import SampleBuilder
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.population import NOT_EVALUATED, PRIMARY, primary_and_secondary
from ptnet.data.samples.store import SampleSet
from ptnet.data.sources.base import ScenarioSource

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
SPLIT_PAIRS = ("train/val", "train/test", "val/test")
"""Names of the split pairs that ``allow_split_overlap`` may list."""


RELEASE_EVERY = 1
"""Batches between two releases of the memory-mapped samples' pages (see
:class:`SampleDataset`). Measured on the 20,000-scenario town, training batches: every batch
2.8 ms per batch drawn and at most 5 MB of mapped samples resident; every 4 batches 2.3 ms and
220 MB; never 1.2 ms and 430 MB (most of the training split)."""


class SampleDataset(Dataset):
    """Samples held as stacked tensors; indexing with a list of indices returns a :class:`Batch`.

    ``release_pages`` (e.g. :meth:`SampleSet.release_pages`) is called every
    :data:`RELEASE_EVERY` batches, so that reading a memory-mapped dataset does not leave it in
    the process's resident set: the kernel maps the cached pages around every page read
    (fault-around), so a few random batches would otherwise map most of the files.
    """

    def __init__(
        self,
        tensors: dict[str, torch.Tensor],
        indices: torch.Tensor,
        release_pages: Callable[[], None] | None = None,
    ):
        self.tensors = tensors
        self.indices = indices
        self.release_pages = release_pages
        self.batches = 0

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, positions: list[int]) -> Batch:
        index = self.indices[torch.as_tensor(positions)]
        batch = Batch.from_tensors(self.tensors, index).trim_goals()
        self.batches += 1
        if self.release_pages is not None and self.batches % RELEASE_EVERY == 0:
            self.release_pages()
        return batch


def _already_collated(batch: Batch) -> Batch:
    """The DataLoader's ``collate_fn``: :class:`SampleDataset` returns whole batches."""
    return batch


def sample_loader(
    dataset: SampleDataset, batches: Sampler[list[int]], num_workers: int = 0, prefetch: int = 0
) -> DataLoader:
    """Loads one :class:`Batch` of ``dataset`` per list of positions ``batches`` yields, in
    its order; ``prefetch`` batches ahead on a background thread
    (:class:`~ptnet.data.prefetch.PrefetchingLoader`)."""
    return PrefetchingLoader(
        dataset,
        sampler=batches,
        batch_size=None,
        collate_fn=_already_collated,
        num_workers=num_workers,
        persistent_workers=num_workers > 0,
        prefetch=prefetch,
    )


class EpochSeededBatchSampler(Sampler[list[int]]):
    """Batches of dataset positions, shuffled per epoch from ``(seed, epoch)`` and sharded
    over distributed ranks.

    Shuffling depends only on the seed and the epoch (Lightning calls :meth:`set_epoch`), so a
    run resumed from an epoch-end checkpoint sees the same batches as an uninterrupted one.
    Rank ``r`` of ``world`` takes every ``world``-th position; when shuffling (training), the
    positions are first cut to a multiple of ``world`` so that every rank runs as many steps.
    """

    def __init__(
        self,
        size: int,
        batch_size: int,
        shuffle: bool,
        seed: int = 0,
        rank: int = 0,
        world: int = 1,
    ):
        self.size = size
        self.batch_size = batch_size
        self.shuffle = shuffle
        self.seed = seed
        self.rank = rank
        self.world = world
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _positions(self) -> list[int]:
        if not self.shuffle:
            return list(range(self.rank, self.size, self.world))
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
        order = torch.randperm(self.size, generator=generator)
        order = order[: self.size - self.size % self.world] if self.world > 1 else order
        return order[self.rank :: self.world].tolist()

    def __iter__(self):
        positions = self._positions()
        for start in range(0, len(positions), self.batch_size):
            yield positions[start : start + self.batch_size]

    def __len__(self) -> int:
        return math.ceil(len(self._positions()) / self.batch_size)


def ordered_loader(samples: SampleSet, batch_size: int) -> DataLoader:
    """Batches of ``batch_size`` samples of ``samples``, in their order."""
    dataset = SampleDataset(samples.tensors, torch.arange(len(samples)))
    return sample_loader(dataset, EpochSeededBatchSampler(len(samples), batch_size, shuffle=False))


def split_logs(
    log_ids: list[str], val_fraction: float, test_fraction: float, seed: int
) -> dict[str, list[str]]:
    """Assign each distinct log to train/val/test with a seeded permutation."""
    logs = sorted(set(log_ids))
    order = np.random.default_rng(seed).permutation(len(logs))
    n_test = max(1, round(test_fraction * len(logs))) if test_fraction > 0 else 0
    n_val = max(1, round(val_fraction * len(logs))) if val_fraction > 0 else 0
    if n_test + n_val >= len(logs):
        raise ValueError(
            f"{len(logs)} logs are too few for val_fraction={val_fraction} and "
            f"test_fraction={test_fraction}: no training log would remain"
        )
    shuffled = [logs[i] for i in order]
    return {
        "test": shuffled[:n_test],
        "val": shuffled[n_test : n_test + n_val],
        "train": shuffled[n_test + n_val :],
    }


def training_subset(train_logs: list[str], fraction: float, seed: int) -> list[str]:
    """The first ``ceil(fraction * n)`` training logs of a seeded permutation: for one seed the
    subsets are nested (the 25 % subset lies inside the 50 % subset)."""
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    logs = sorted(train_logs)
    order = np.random.default_rng(seed).permutation(len(logs))
    return [logs[i] for i in order[: max(1, math.ceil(fraction * len(logs)))]]


class TrajectoryDataModule(L.LightningDataModule):
    """Builds (once, cached on disk) and serves actor samples from a scenario source.

    Args:
        source: the dataset converter (see :class:`ptnet.data.sources.base.ScenarioSource`).
        root: the dataset folder the source reads (configs interpolate it into the source),
            or None for generated data; logged.
        samples: actor selection, paths and labels.
        history_steps / future_steps / dt: the time grid (steps, seconds).
        cache_dir: where built samples are cached; the file name holds a hash of everything
            that shapes them, so a changed config builds a new cache.
        batch_size / eval_batch_size: actors per training / evaluation batch.
        val_fraction / test_fraction: share of logs held out (split by log, seeded), for
            sources without splits of their own.
        train_fraction: share of the training logs used, in (0, 1]; nested for one seed.
        split_seed / fraction_seed / shuffle_seed: seeds of the log split, of the training
            subset and of the training batches' order (per epoch, see
            :class:`EpochSeededBatchSampler`).
        num_workers: DataLoader workers (batches are one indexing op; 0 is usually fastest).
        prefetch_batches: batches drawn ahead on a background thread while a step runs, with
            ``num_workers=0`` (:mod:`ptnet.data.prefetch`); 0: none.
        preprocess_workers: processes that build samples from scenarios (0 or 1: in-process).
        records_per_shard: source records per cache shard (the unit an interrupted
            preprocessing resumes from).
        allow_split_overlap: pairs of the dataset's own splits (:data:`SPLIT_PAIRS`, e.g.
            ``"val/test"``) that may share logs; any other overlap stops the run, since the
            second split's metrics would not be held-out figures.
        cache_in_memory: read the cached samples into RAM instead of memory-mapping them
            (the default keeps them on disk and in the page cache, shared by every process).
        cache_verify: what a load of the cache checks
            (:data:`ptnet.data.cache.layout.VERIFY_LEVELS`): ``cheap`` sizes and headers (and
            every checksum once after this machine restarted), ``full`` every checksum at every
            load.

    Training batches hold the training actors of the train split; validation and test
    batches the evaluated actors (``samples.population``) with a recorded future. A val or
    test split whose evaluated actors have no recorded future (a test folder with the futures
    withheld) is *predict-only* (:attr:`predict_only`): ``predict.py`` predicts it, nothing
    scores it.
    """

    def __init__(
        self,
        source: ScenarioSource,
        samples: SampleConfig,
        history_steps: int,
        future_steps: int,
        dt: float,
        cache_dir: str,
        root: str | None = None,
        batch_size: int = 64,
        eval_batch_size: int = 256,
        val_fraction: float = 0.15,
        test_fraction: float = 0.15,
        train_fraction: float = 1.0,
        split_seed: int = 0,
        fraction_seed: int = 0,
        shuffle_seed: int = 0,
        num_workers: int = 0,
        prefetch_batches: int = 2,
        preprocess_workers: int = 2,
        records_per_shard: int = 32,
        allow_split_overlap: tuple[str, ...] = (),
        cache_in_memory: bool = False,
        cache_verify: str = "cheap",
        progress: bool = True,
    ):
        super().__init__()
        if history_steps < 1 or future_steps < 2:
            raise ValueError(
                f"need history_steps >= 1 and future_steps >= 2, got {history_steps}, "
                f"{future_steps}"
            )
        if not dt > 0:
            raise ValueError(f"dt must be > 0 seconds, got {dt}")
        if not 0 < train_fraction <= 1:
            raise ValueError(f"train_fraction must be in (0, 1], got {train_fraction}")
        for name, value in (("val_fraction", val_fraction), ("test_fraction", test_fraction)):
            if not 0 <= value < 1:
                raise ValueError(f"{name} must be in [0, 1), got {value}")
        if batch_size < 1 or eval_batch_size < 1:
            raise ValueError("batch_size and eval_batch_size must be >= 1")
        if records_per_shard < 1:
            raise ValueError(f"records_per_shard must be >= 1, got {records_per_shard}")
        self.source = source
        self.root = root
        self.sample_config = samples
        self.history_steps = history_steps
        self.future_steps = future_steps
        self.dt = dt
        self.cache_dir = Path(cache_dir)
        self.batch_size = batch_size
        self.eval_batch_size = eval_batch_size
        self.val_fraction = val_fraction
        self.test_fraction = test_fraction
        self.train_fraction = train_fraction
        self.split_seed = split_seed
        self.fraction_seed = fraction_seed
        self.shuffle_seed = shuffle_seed
        self.num_workers = num_workers
        self.prefetch_batches = prefetch_depth(prefetch_batches)
        self.preprocess_workers = preprocess_workers
        self.records_per_shard = records_per_shard
        unknown = sorted(set(allow_split_overlap) - set(SPLIT_PAIRS))
        if unknown:
            raise ValueError(
                f"allow_split_overlap lists {unknown}; the split pairs are {list(SPLIT_PAIRS)}"
            )
        self.allow_split_overlap = tuple(allow_split_overlap)
        self.cache_in_memory = cache_in_memory
        if cache_verify not in VERIFY_LEVELS:
            raise ValueError(
                f"data.cache_verify must be one of {list(VERIFY_LEVELS)}, got {cache_verify!r}"
            )
        self.cache_verify = cache_verify
        self.progress = progress
        self._cache_path: Path | None = None
        self._prepared = False
        self.sample_set: SampleSet | None = None
        self.split_indices: dict[str, torch.Tensor] = {}
        self.evaluated_indices: dict[str, torch.Tensor] = {}
        self.training_indices: dict[str, torch.Tensor] = {}
        self.predict_only: set[str] = set()

    @property
    def cache_path(self) -> Path:
        """The cache folder of this source and sample config (see :mod:`ptnet.data.cache`):
        a hash of the options only; the dataset files are checked against the listing stored
        in the folder, once per process (:meth:`prepare_data`)."""
        if self._cache_path is not None:
            return self._cache_path
        key = "|".join(
            [
                str(CACHE_FORMAT),
                self.source.cache_key(),
                repr(self.sample_config),
                str(self.history_steps),
                str(self.future_steps),
                repr(float(self.dt)),
                str(self.records_per_shard),
            ]
        )
        digest = hashlib.sha256(key.encode()).hexdigest()[:16]
        self._cache_path = self.cache_dir / f"{self.source.name}-{digest}"
        return self._cache_path

    def prepare_data(self) -> None:
        """Build the sample cache, or check that the complete one matches the dataset files
        (once per process); concurrent callers share the shards (:func:`build_cache`)."""
        if not self._prepared:
            self.build_cache()

    def build_cache(self, merge: bool = True) -> bool:
        """Build the shards of the sample cache that no other builder holds and, with
        ``merge``, wait for the rest and merge them (:func:`ptnet.data.cache.build.build_cache`);
        returns whether the cache is complete."""
        path = self.cache_path
        if self.root is not None:
            log.info("dataset %s at %s", self.source.name, self.root)
        if (path / "index.json").exists():
            log.info("sample cache: %s", path)
        else:
            log.info("no sample cache at %s: building it", path)
        builder = SampleBuilder(self.sample_config, self.history_steps, self.future_steps, self.dt)
        complete = build_cache(
            self.source,
            builder,
            path,
            records_per_shard=self.records_per_shard,
            workers=self.preprocess_workers,
            progress=self.progress,
            merge=merge,
        )
        self._prepared = complete
        return complete

    def setup(self, stage: str | None = None) -> None:
        if self.sample_set is not None:
            return
        self.prepare_data()
        try:
            self.sample_set = load_cache(self.cache_path, self.cache_in_memory, self.cache_verify)
        except CacheUnusable as error:
            log.warning("the sample cache is %s: %s; rebuilding it", error.what, error)
            shutil.rmtree(self.cache_path)
            self._prepared = False
            self.prepare_data()
            self.sample_set = load_cache(self.cache_path, self.cache_in_memory, self.cache_verify)
        splits = self._log_splits()
        logs = self.sample_set.sample_logs()
        splits["train"] = training_subset(splits["train"], self.train_fraction, self.fraction_seed)
        tensors = self.sample_set.tensors
        trainable = tensors["trainable"].numpy()
        evaluated = tensors["population"].numpy() != NOT_EVALUATED
        scored = evaluated & tensors["has_future"].numpy()
        for name, chosen in splits.items():
            in_split = np.isin(logs, chosen)
            self.training_indices[name] = torch.from_numpy(np.flatnonzero(in_split & trainable))
            self.evaluated_indices[name] = torch.from_numpy(np.flatnonzero(in_split & evaluated))
            rows = trainable if name == "train" else scored
            self.split_indices[name] = torch.from_numpy(np.flatnonzero(in_split & rows))
            log.info(
                "%s split: %d logs, %d samples (%d evaluated actors)",
                name,
                len(chosen),
                len(self.split_indices[name]),
                len(self.evaluated_indices[name]),
            )
        if len(self.split_indices["train"]) == 0:
            raise ValueError("the training split holds no sample")
        for name in ("val", "test"):
            if len(self.split_indices[name]):
                continue
            if len(self.evaluated_indices[name]):
                self.predict_only.add(name)
                log.warning(
                    "the %s split's %d evaluated actors have no recorded future: it is "
                    "predict-only (predict.py predicts it; no %s metrics)",
                    name,
                    len(self.evaluated_indices[name]),
                    name,
                )
            else:
                log.warning("the %s split holds no sample", name)

    def split_samples(self, split: str | None, rows: str = "evaluated") -> SampleSet:
        """The samples of one split (None: every split), ``rows`` ``"evaluated"`` (the
        evaluated population, recorded future or not: what ``predict.py`` predicts) or
        ``"training"`` (the actors the training filter keeps, with their labels).

        Raises:
            ValueError: an unknown ``split`` or ``rows``, or no such sample.
        """
        self.setup()
        indices = {"evaluated": self.evaluated_indices, "training": self.training_indices}
        if rows not in indices:
            raise ValueError(f"rows must be 'evaluated' or 'training', got {rows!r}")
        if split is not None and split not in SPLITS:
            raise ValueError(f"split must be one of {list(SPLITS)} or null, got {split!r}")
        if split is not None:
            samples = self.sample_set.subset(indices[rows][split])
        else:
            tensors = self.sample_set.tensors
            every = tensors["trainable"] if rows == "training" else tensors["population"] > 0
            samples = self.sample_set.subset(torch.from_numpy(np.flatnonzero(every.numpy())))
        if len(samples) == 0:
            where = f"the {split} split of " if split else ""
            raise ValueError(
                f"no actor sample in {where}the data ({self.cache_path}) among the {rows} actors"
            )
        return samples

    @property
    def scene_ids(self) -> list[str]:
        """The scenario id of each scene index (``Batch.scene``) of the samples."""
        self.setup()
        return self.sample_set.scene_ids

    def drivable_area(self):
        """The source's drivable-area map, which ``metrics.off_road`` scores on.

        Raises:
            ValueError: the source has none (only ``data=nuscenes`` has one).
        """
        if not hasattr(self.source, "drivable_area"):
            raise ValueError(
                f"metrics.off_road=true scores the off-road rate on a drivable-area map, "
                f"which the data source {self.source.name!r} has none of (data=nuscenes has "
                f"one): set metrics.off_road=false"
            )
        return self.source.drivable_area()

    def population_counts(self, split: str) -> dict[str, int]:
        """Who the ``split``'s metrics score: scenarios, actors of the primary (and secondary)
        population, fallback uses per reason, and the evaluated actors without a recorded
        future (predicted, not scored)."""
        self.setup()
        tensors, rows = self.sample_set.tensors, self.split_indices[split]
        population = tensors["population"][rows]
        fallback = tensors["fallback"][rows]
        primary, secondary = primary_and_secondary(self.sample_config.population)
        counts = {
            "scenarios": len(tensors["scene"][rows].unique()),
            primary: int((population == PRIMARY).sum()),
        }
        if secondary:
            counts[secondary] = len(rows)
        for index, reason in enumerate(FALLBACK_REASONS[1:], start=1):
            counts[f"fallback/{reason}"] = int((fallback == index).sum())
        evaluated = self.evaluated_indices[split]
        counts["without_future"] = len(evaluated) - len(rows)
        return counts

    def _log_splits(self) -> dict[str, list[str]]:
        """Log ids per split: the dataset's own splits where it has them, else seeded."""
        own = self.source.splits()
        if own is None:
            return split_logs(
                self.sample_set.log_ids, self.val_fraction, self.test_fraction, self.split_seed
            )
        missing = {"train", "val", "test"} - set(own)
        if missing:
            raise ValueError(f"data source {self.source.name!r} defines no {sorted(missing)} split")
        overlaps = {}
        for pair in SPLIT_PAIRS:
            first, second = pair.split("/")
            shared = set(own[first]) & set(own[second])
            if shared:
                overlaps[pair] = (
                    f"the {first} and {second} splits overlap in {len(shared)} of "
                    f"{len(own[second])} logs: {second} metrics are not held-out figures"
                )
        refused = [pair for pair in overlaps if pair not in self.allow_split_overlap]
        if refused:
            allowed = [p for p in SPLIT_PAIRS if p in overlaps or p in self.allow_split_overlap]
            raise ValueError(
                f"{'; '.join(overlaps[pair] for pair in refused)}; point the splits at "
                f"separate folders, or opt in with data.allow_split_overlap=[{','.join(allowed)}]"
            )
        for message in overlaps.values():
            log.warning("%s (allowed by data.allow_split_overlap)", message)
        return {name: sorted(own[name]) for name in ("train", "val", "test")}

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        dataset = SampleDataset(
            self.sample_set.tensors, self.split_indices[split], self.sample_set.release_pages
        )
        trainer = self.trainer
        batches = EpochSeededBatchSampler(
            len(dataset),
            self.batch_size if split == "train" else self.eval_batch_size,
            shuffle,
            self.shuffle_seed,
            rank=trainer.global_rank if trainer is not None else 0,
            world=trainer.world_size if trainer is not None else 1,
        )
        return sample_loader(dataset, batches, self.num_workers, self.prefetch_batches)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def train_futures(self) -> torch.Tensor:
        """``[N, T, 2]`` ground-truth futures of the training split (actor frames, metres)."""
        self.setup()
        return self.sample_set.tensors["future"][self.split_indices["train"]]

    def cached(self, name: str, compute: Callable[[], torch.Tensor]) -> torch.Tensor:
        """A tensor derived from the training split (e.g. anchors), computed once and cached
        next to the samples; the key covers the samples, the split and ``name``."""
        split = (
            f"{self.val_fraction}|{self.test_fraction}|{self.split_seed}|"
            f"{self.train_fraction}|{self.fraction_seed}"
        )
        digest = hashlib.sha256(f"{self.cache_path.name}|{split}|{name}".encode()).hexdigest()
        path = self.cache_dir / f"derived-{digest[:16]}.pt"
        if path.exists():
            log.info("reusing cached %s from %s", name, path)
            return torch.load(path)
        value = compute()
        save_atomically(value, path)
        log.info("cached %s at %s", name, path)
        return value

    def scene_lanes(self, scene: int) -> list[np.ndarray]:
        """Lane centerlines ``[P, 2]`` (world frame) near the actors of scene ``scene``."""
        return self.sample_set.scene_lanes[scene]
