"""Speed benchmarks that print ratios: ``python -m ptnet.tasks.bench [figures=[1,6]] [...]``
(``conf/bench.yaml``; the figures: :mod:`ptnet.tools.bench`, :mod:`ptnet.tools.bench_data`;
``processes=N``: in N fresh processes, each row's ratios summarized,
:mod:`ptnet.tools.bench_report`)."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ptnet.config_checks import require_count
from ptnet.runtime import hydra_entry, set_threads
from ptnet.tools.bench import (
    bench_config,
    bench_jit,
    bench_models,
    bench_scene,
    bench_trainer,
    town_test_batch,
)
from ptnet.tools.bench_data import bench_av2, bench_cache, bench_data, bench_scale
from ptnet.tools.bench_report import run_processes, summary_lines

FIGURES = tuple(range(1, 11))


def run(cfg: DictConfig) -> None:
    """Time the figures ``cfg.figures`` and print each with its reference and ratio."""
    figures = set(cfg.figures)
    if not figures <= set(FIGURES):
        raise ValueError(f"figures must be among {list(FIGURES)}, got {sorted(figures)}")
    processes = require_count("processes", cfg.processes, 1, noun="process count")
    if processes > 1:
        start = time.perf_counter()
        overrides = [
            override
            for override in HydraConfig.get().overrides.task
            if not override.startswith("processes=")
        ]
        runs = run_processes(overrides, processes)
        print(f"=== each row over the {processes} processes (ratio: median, range)")
        for line in summary_lines(runs):
            print(line)
        print(f"benchmark done in {time.perf_counter() - start:.0f} s")
        return
    for name in ("lightning.pytorch", "lightning.fabric"):
        logging.getLogger(name).setLevel(logging.WARNING)
    print(f"torch {torch.__version__}, {os.cpu_count()} cores, median of {cfg.repeats}")
    start = time.perf_counter()
    trainer_cache = None if cfg.trainer_cache_dir is None else Path(cfg.trainer_cache_dir)
    if figures & {1, 2, 3, 10}:
        town_batch = town_test_batch(trainer_cache) if 3 in figures else None
        for position, threads in enumerate(cfg.figure_threads):
            print(f"--- {set_threads(threads)} intra-op threads", flush=True)
            if figures & {1, 2, 3}:
                bench_models(cfg.repeats, memory=position == 0, town_batch=town_batch)
            if 10 in figures:
                bench_scene(cfg.repeats)
    set_threads(bench_config().threads)
    if 4 in figures:
        bench_data(cfg.repeats, Path(cfg.cache_dir))
    if 5 in figures:
        bench_av2(cfg.repeats, Path(cfg.av2))
    if 6 in figures:
        bench_trainer(cfg.trainer_batches, trainer_cache)
    if 7 in figures:
        bench_jit()
    if 8 in figures:
        bench_cache(cfg.trainer_batches, trainer_cache)
    if 9 in figures and cfg.scale_root is not None:
        bench_scale(Path(cfg.scale_root), cfg.scale_scenarios)
    print(f"benchmark done in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    hydra_entry("bench", run)
