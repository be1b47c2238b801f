"""The benchmark's report lines (:func:`report`), and the benchmark over fresh processes:
``python -m ptnet.tasks.bench processes=3 [...]``.

One process's ratios move between runs (by up to 0.2 at 2 threads on a shared 2-core
machine: what the allocator, the caches and the neighbours did in that process). With
``processes`` above 1 the task runs the same figures in that many fresh processes, one after
the other (their output streams through), each of them recording every row it prints
(:func:`record`, called by :func:`report`), and then prints each row's ratios over the
processes: the median, the range and how many missed the target.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

RECORD_ENV = "PTNET_BENCH_RECORD"
"""The environment variable naming the file a benchmark process appends its rows to."""


def report(
    name: str,
    value: float | None,
    reference: float | None,
    target: float | None,
    unit="ms",
    at_least: bool = False,
) -> str:
    """One line: the figure, its reference, the ratio and whether it meets ``target`` (at
    most; ``at_least``: at least). A missing or negative figure, or a missing reference or
    one that prints as 0.00, prints "n/a" for the ratio and the run goes on."""
    scale = 1e3 if unit == "ms" else 1.0

    def shown(figure: float | None) -> str:
        return "      n/a" if figure is None else f"{figure * scale:9.2f}"

    # a reference that prints as 0.00 (e.g. a peak already reached before the step) has no ratio
    measured = (
        value is not None and reference is not None and value >= 0 and reference * scale >= 0.005
    )
    ratio = value / reference if measured else None
    goal = "" if target is None else f" (target {'>=' if at_least else '<='} {target})"
    verdict = ""
    if ratio is not None and target is not None:
        met = ratio >= target if at_least else ratio <= target
        verdict = " ok" if met else f" MISSES {target}x"
    line = (
        f"{name:<58} {shown(value)} {unit} vs {shown(reference)} {unit}  "
        f"ratio {'  n/a' if ratio is None else f'{ratio:5.2f}'}{goal}{verdict}"
    )
    print(line, flush=True)
    record(name, ratio, target, at_least)
    return line


def record(name: str, ratio: float | None, target: float | None, at_least: bool) -> None:
    """Append the row ``name`` (its ratio, None where it has none, and target) to the file
    that :data:`RECORD_ENV` names, with the intra-op thread count it ran at; nothing where it
    is unset."""
    path = os.environ.get(RECORD_ENV)
    if not path:
        return
    row = {
        "name": name.strip(),
        "threads": torch.get_num_threads(),
        "ratio": ratio,
        "target": target,
        "at_least": at_least,
    }
    with open(path, "a", encoding="utf-8") as file:
        file.write(json.dumps(row) + "\n")


def run_processes(overrides: list[str], processes: int) -> list[list[dict]]:
    """Run ``python -m ptnet.tasks.bench`` with ``overrides`` (and ``processes=1``) in
    ``processes`` fresh processes, one after the other; returns each one's recorded rows.
    A process that fails raises, naming its exit status."""
    runs = []
    with tempfile.TemporaryDirectory() as folder:
        for index in range(processes):
            path = Path(folder) / f"rows-{index}.jsonl"
            path.touch()
            print(f"=== process {index + 1} of {processes}", flush=True)
            command = [sys.executable, "-m", "ptnet.tasks.bench", *overrides, "processes=1"]
            done = subprocess.run(command, env={**os.environ, RECORD_ENV: str(path)})
            if done.returncode:
                raise RuntimeError(
                    f"benchmark process {index + 1} of {processes} exited with status "
                    f"{done.returncode}"
                )
            lines = path.read_text(encoding="utf-8").splitlines()
            runs.append([json.loads(line) for line in lines])
    return runs


def summary_lines(runs: list[list[dict]]) -> list[str]:
    """One line per row of ``runs`` (each process's recorded rows), in the order first seen:
    the median and range of its ratios over the processes and how many met its target
    (processes where it printed no ratio are counted as such)."""
    rows: dict[tuple[str, int], list[dict]] = {}
    for run in runs:
        for row in run:
            rows.setdefault((row["name"], row["threads"]), []).append(row)
    lines = []
    for (name, threads), seen in rows.items():
        ratios = [row["ratio"] for row in seen if row["ratio"] is not None]
        missing = len(seen) - len(ratios)
        if not ratios:
            lines.append(f"{name:<58} {threads}T  ratio n/a in {len(seen)} processes")
            continue
        target, at_least = seen[0]["target"], seen[0]["at_least"]
        text = (
            f"{name:<58} {threads}T  median {statistics.median(ratios):5.2f}, "
            f"{min(ratios):.2f}-{max(ratios):.2f} over {len(ratios)} processes"
        )
        if missing:
            text += f" (n/a in {missing})"
        if target is not None:
            met = sum(ratio >= target if at_least else ratio <= target for ratio in ratios)
            sign = ">=" if at_least else "<="
            verdict = "ok in all" if met == len(ratios) else f"MISSES in {len(ratios) - met}"
            text += f" (target {sign} {target}) {verdict}"
        lines.append(text)
    return lines
