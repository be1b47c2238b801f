"""Benchmark the synthetic town: ``python -m ptnet.data.sources.synthetic --logs N [--seed S]``.

Prints the wall time of :func:`generate_scenarios` with the default configuration (but ``N``
logs) and the throughput in logs, scenarios and moving vehicle samples (vehicles with a full
window that move at least 1 m in their future) per second.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.generate import generate_scenarios, moving_vehicle_samples


def argument_parser() -> argparse.ArgumentParser:
    """The command line's parser: ``--logs N [--seed S]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=SyntheticTownConfig.num_logs)
    parser.add_argument("--seed", type=int, default=0)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = argument_parser().parse_args(argv)
    config = replace(SyntheticTownConfig(), num_logs=args.logs)
    start = time.perf_counter()
    scenarios = generate_scenarios(config, args.seed)
    seconds = time.perf_counter() - start
    samples = moving_vehicle_samples(scenarios)
    print(
        f"{args.logs} logs, {len(scenarios)} scenarios, {samples} moving vehicle samples "
        f"in {seconds:.2f} s: {args.logs / seconds:.1f} logs/s, "
        f"{len(scenarios) / seconds:.1f} scenarios/s, {samples / seconds:.0f} vehicle-samples/s"
    )


if __name__ == "__main__":
    main()
