"""The data figures of the benchmarks (:mod:`ptnet.tools.bench`: figures 4, 5, 8 and 9): the
DataModule's batches and the town's generation rate, an AV2 scenario's preprocessing, the
sample cache's load and verification, and preprocessing at scale."""

from __future__ import annotations

import statistics
import time
from dataclasses import replace
from pathlib import Path

from hydra.utils import instantiate

from ptnet.data.batch import Batch
from ptnet.data.samples.config import SampleConfig
from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.generate import generate_scenarios, moving_vehicle_samples
from ptnet.tools.bench import (
    bench_config,
    default_datamodule,
    median_seconds,
    paired_median_seconds,
    trainer_seconds_per_batch,
    training_step,
)
from ptnet.tools.bench_report import report

TRAINER_ROUNDS = 3
"""Runs of each trainer loop in figure 8, in turns (one run's it/s moves by 5-10 % on this
shared machine, more than the figure's margin)."""


def bench_data(repeats: int, cache_dir: Path) -> None:
    cfg = bench_config(
        "data.source.config.num_logs=8",
        "data.source.config.log_duration=14",
        "data.preprocess_workers=0",
        f"data.cache_dir={cache_dir}",
        "+data.progress=false",
    )
    datamodule = instantiate(cfg.data)
    datamodule.setup()
    loader = datamodule.train_dataloader()
    batches = iter(loader)

    def next_batch() -> Batch:
        nonlocal batches
        try:
            return next(batches)
        except StopIteration:
            batches = iter(loader)
            return next(batches)

    module = instantiate(bench_config("model=ptnet").model.module)
    batch = next_batch()
    report(
        "4. data: draw a training batch vs a PTNet training step",
        median_seconds(next_batch, 5 * repeats),
        median_seconds(training_step(module, batch), repeats),
        0.1,
    )
    town = replace(SyntheticTownConfig(), num_logs=8)
    start = time.perf_counter()
    scenarios = generate_scenarios(town, 1)
    seconds = time.perf_counter() - start
    print(
        f"   synthetic generation: {moving_vehicle_samples(scenarios) / seconds:.0f} "
        f"vehicle-samples/s ({len(scenarios)} scenarios in {seconds:.2f} s)",
        flush=True,
    )


def bench_av2(repeats: int, root: Path) -> None:
    from ptnet.data.samples.builder import SampleBuilder
    from ptnet.data.sources.av2.common import import_av2
    from ptnet.data.sources.av2.motion import Av2MotionSource
    from ptnet.tools.stage_clock import StageClock, av2_load_stages

    folder = root / "motion_forecasting"
    if not folder.is_dir():
        print(f"5. preprocessing: skipped, no AV2 samples at {folder}")
        return
    try:
        serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
        map_api = import_av2("map.map_api")
    except ImportError as error:
        print(f"5. preprocessing: skipped ({error})")
        return
    source = Av2MotionSource(folder, splits={"train": "val", "val": "val", "test": "val"})
    (record,) = source.records()
    parquet, archive = (next((folder / record).glob(f"{kind}_*")) for kind in ("scenario", "log"))
    builder = SampleBuilder(SampleConfig(), 20, 60, 0.1)

    def ours() -> None:
        for scenario in source.load(record):
            builder.build(scenario)

    def bare() -> None:
        serialization.load_argoverse_scenario_parquet(parquet)
        map_api.ArgoverseStaticMap.from_json(archive)

    report(
        "5. AV2 scenario: our load + convert + samples vs bare av2 load",
        *paired_median_seconds(ours, bare, repeats),
        1.5,
    )
    with StageClock(av2_load_stages()) as clock:
        start = time.perf_counter()
        for _ in range(repeats):
            ours()
    print(f"   ours per stage, ms: {clock.line(time.perf_counter() - start, repeats)}", flush=True)


def folder_bytes(folder: Path) -> int:
    return sum(path.stat().st_size for path in folder.rglob("*") if path.is_file())


def bench_cache(batches: int, cache_dir: Path | None) -> None:
    """8. The memory-mapped sample cache against the same cache read into RAM: trainer
    iterations per second on the default config (PTNet; the medians of
    :data:`TRAINER_ROUNDS` runs of each, in turns), and the cache's bytes per sample;
    the cost of each verification level (:data:`ptnet.data.cache.layout.VERIFY_LEVELS`) as a share
    of the cache's load, memory-mapped (the default) and into RAM (its files warm in the page
    cache: a cold disk makes the full check and the load into RAM slower alike)."""
    import logging

    from ptnet.data.cache.checks import check_cache
    from ptnet.data.cache.load import load_cache

    mapped = default_datamodule(cache_dir)
    in_ram = default_datamodule(cache_dir, in_memory=True)
    samples = len(mapped.sample_set)
    per_sample = folder_bytes(mapped.cache_path) / samples
    rounds = [
        (
            trainer_seconds_per_batch("ptnet", in_ram, batches),
            trainer_seconds_per_batch("ptnet", mapped, batches),
        )
        for _ in range(TRAINER_ROUNDS)
    ]
    ram_seconds = statistics.median(ram for ram, _ in rounds)
    mapped_seconds = statistics.median(mapped for _, mapped in rounds)
    report(
        "8. trainer it/s, memory-mapped vs in-RAM cache (PTNet)",
        1 / mapped_seconds,
        1 / ram_seconds,
        0.95,
        unit="it/s",
        at_least=True,
    )
    print(
        f"   sample cache: {samples} samples, {per_sample / 1e3:.1f} kB per sample on disk "
        f"({mapped.cache_path})",
        flush=True,
    )
    path = mapped.cache_path
    logging.disable(logging.INFO)  # every load logs the preprocessing summary
    try:
        load = median_seconds(lambda: load_cache(path), 5, warmup=1)
        load_in_ram = median_seconds(lambda: load_cache(path, in_memory=True), 5, warmup=1)
        cheap = median_seconds(lambda: check_cache(path, "cheap"), 5, warmup=1)
        full = median_seconds(lambda: check_cache(path, "full"), 5, warmup=1)
    finally:
        logging.disable(logging.NOTSET)
    report("8. cheap cache check (sizes, headers) vs the mapped load", cheap, load, None)
    report("8. full cache check (every checksum) vs the mapped load", full, load, None)
    report("8. cheap cache check vs the load into RAM", cheap, load_in_ram, None)
    report("8. full cache check vs the load into RAM", full, load_in_ram, None)


def bench_scale(root: Path, scenarios: int) -> None:
    """9. Preprocessing of an AV2-format dataset (e.g. the exported town): the first
    ``scenarios`` records of ``root``'s train folder through our converter and sample builder
    (data=av2's grid) against av2's bare load of the same files, each file once."""
    from ptnet.data.samples.builder import SampleBuilder
    from ptnet.data.sources.av2.common import import_av2
    from ptnet.data.sources.av2.motion import Av2MotionSource
    from ptnet.tools.stage_clock import StageClock, av2_load_stages

    serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
    map_api = import_av2("map.map_api")
    source = Av2MotionSource(root, splits={"train": "train", "val": "train", "test": "train"})
    records = source.records()[:scenarios]
    builder = SampleBuilder(SampleConfig(population="focal"), 49, 60, 0.1)
    with StageClock(av2_load_stages()) as clock:
        start = time.perf_counter()
        for record in records:
            for scenario in source.load(record):
                builder.build(scenario)
        ours_total = time.perf_counter() - start
    ours = ours_total / len(records)
    start = time.perf_counter()
    for record in records:
        parquet, archive = (next((root / record).glob(f"{kind}_*")) for kind in ("scenario", "log"))
        serialization.load_argoverse_scenario_parquet(parquet)
        map_api.ArgoverseStaticMap.from_json(archive)
    bare = (time.perf_counter() - start) / len(records)
    report(
        f"9. AV2-format preprocessing per scenario ({len(records)}): ours vs bare av2",
        ours,
        bare,
        None,
    )
    print(
        f"   {1 / ours:.1f} scenarios/s per core ({1 / bare:.1f} for the bare load); "
        f"{builder.summary.actors_kept / len(records):.2f} samples per scenario",
        flush=True,
    )
    print(f"   ours per stage, ms per scenario: {clock.line(ours_total, len(records))}", flush=True)
