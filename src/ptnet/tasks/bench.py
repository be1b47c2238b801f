"""Speed benchmarks that print ratios: ``python -m ptnet.tasks.bench [--figures 1,6] [...]``
(the figures: :mod:`ptnet.tools.bench`)."""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

import torch

from ptnet.runtime import set_threads
from ptnet.tools import bench
from ptnet.tools.bench import (
    DEFAULT_AV2_SAMPLES,
    bench_av2,
    bench_cache,
    bench_config,
    bench_data,
    bench_jit,
    bench_models,
    bench_scale,
    bench_trainer,
)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=bench.__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument(
        "--av2",
        type=Path,
        default=Path(os.environ.get("PTNET_AV2_SAMPLES", DEFAULT_AV2_SAMPLES)),
        help="the AV2 samples folder (holding motion_forecasting/)",
    )
    parser.add_argument("--cache-dir", type=Path, default=Path(".cache/ptnet-bench"))
    parser.add_argument(
        "--threads", default="1,2", help="comma-separated intra-op thread counts for figures 1-3"
    )
    parser.add_argument(
        "--trainer-batches", type=int, default=80, help="timed batches per trainer run (6)"
    )
    parser.add_argument(
        "--trainer-cache-dir",
        type=Path,
        default=None,
        help="sample cache of the default config for figure 6 (default: the config's own)",
    )
    parser.add_argument("--skip-trainer", action="store_true", help="skip figures 6 and 8")
    parser.add_argument(
        "--figures",
        default="1,2,3,4,5,6,7,8,9",
        help="comma-separated figures to run (1-3 run together); 9 needs --scale-root",
    )
    parser.add_argument(
        "--scale-root",
        type=Path,
        default=None,
        help="an AV2-format dataset (e.g. the exported town) for figure 9",
    )
    parser.add_argument(
        "--scale-scenarios", type=int, default=100, help="scenarios timed in figure 9"
    )
    args = parser.parse_args(argv)
    for name in ("lightning.pytorch", "lightning.fabric"):
        logging.getLogger(name).setLevel(logging.WARNING)
    print(f"torch {torch.__version__}, {os.cpu_count()} cores, median of {args.repeats}")
    start = time.perf_counter()
    figures = {int(figure) for figure in args.figures.split(",")}
    trainer = not args.skip_trainer
    if figures & {1, 2, 3}:
        for position, threads in enumerate(int(t) for t in args.threads.split(",")):
            print(f"--- {set_threads(threads)} intra-op threads", flush=True)
            bench_models(args.repeats, memory=position == 0)
    set_threads(bench_config().threads)
    if 4 in figures:
        bench_data(args.repeats, args.cache_dir)
    if 5 in figures:
        bench_av2(args.repeats, args.av2)
    if 6 in figures and trainer:
        bench_trainer(args.trainer_batches, args.trainer_cache_dir)
    if 7 in figures:
        bench_jit()
    if 8 in figures and trainer:
        bench_cache(args.trainer_batches, args.trainer_cache_dir)
    if 9 in figures and args.scale_root is not None:
        bench_scale(args.scale_root, args.scale_scenarios)
    print(f"benchmark done in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
