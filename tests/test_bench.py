"""The benchmark's report line never fails on a figure: a zero or missing reference prints
"n/a" and the verdict follows the target's direction; over fresh processes each row is
recorded and summarized."""

import json
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from ptnet.runtime import config_dir
from ptnet.tasks import bench as bench_task
from ptnet.tools.bench_report import RECORD_ENV, report, summary_lines


def test_a_zero_or_missing_reference_prints_n_a_and_goes_on(capsys):
    assert "ratio   n/a" in report("peak memory", 12.0, 0.0, None, unit="MiB")
    assert "ratio   n/a" in report("peak memory", 5.46, 0.0039, None, unit="MiB")  # prints 0.00
    assert "ratio   n/a" in report("peak memory", None, 3.0, 1.3, unit="MiB")
    line = report("missing", 1.0, None, 1.3)
    assert "n/a" in line and "MISSES" not in line
    assert capsys.readouterr().out.count("n/a") >= 3


def test_targets_read_at_most_or_at_least():
    assert report("step", 0.012, 0.010, 1.3).endswith("(target <= 1.3) ok")
    assert report("step", 0.020, 0.010, 1.3).endswith("MISSES 1.3x")
    assert report("it/s", 9.0, 10.0, 0.95, unit="it/s", at_least=True).endswith("MISSES 0.95x")
    assert report("it/s", 9.8, 10.0, 0.95, unit="it/s", at_least=True).endswith(
        "(target >= 0.95) ok"
    )


def test_report_records_its_row_where_a_run_over_processes_asks(tmp_path, monkeypatch):
    rows = tmp_path / "rows.jsonl"
    report("step", 0.012, 0.010, 1.3)
    assert not rows.exists()
    monkeypatch.setenv(RECORD_ENV, str(rows))
    report("  step", 0.012, 0.010, 1.3)
    report("peak memory", 12.0, 0.0, None, unit="MiB")
    recorded = [json.loads(line) for line in rows.read_text().splitlines()]
    assert [row["name"] for row in recorded] == ["step", "peak memory"]
    assert recorded[0]["ratio"] == pytest.approx(1.2) and recorded[0]["target"] == 1.3
    assert recorded[1]["ratio"] is None
    assert recorded[0]["threads"] == torch.get_num_threads()


def test_the_summary_gives_each_rows_median_range_and_misses_per_thread_count():
    def row(name, ratio, threads=1, target=1.0, at_least=False):
        return {"name": name, "threads": threads, "ratio": ratio, "target": target,
                "at_least": at_least}  # fmt: skip

    runs = [
        [row("step", 0.9), row("step", 1.1, threads=2), row("it/s", 0.97, 1, 0.95, True)],
        [row("step", 1.05), row("step", 0.95, threads=2), row("it/s", 0.93, 1, 0.95, True)],
        [row("step", 0.8), row("step", None, threads=2), row("memory", None, target=None)],
    ]
    lines = summary_lines(runs)
    assert len(lines) == 4
    assert lines[0].startswith("step") and " 1T " in lines[0]
    assert "median  0.90, 0.80-1.05 over 3 processes (target <= 1.0) MISSES in 1" in lines[0]
    assert "median  1.02, 0.95-1.10 over 2 processes (n/a in 1)" in lines[1] and " 2T " in lines[1]
    assert "(target >= 0.95) MISSES in 1" in lines[2]
    assert lines[3].endswith("ratio n/a in 1 processes")
    assert summary_lines([[row("step", 0.9)], [row("step", 0.7)]])[0].endswith("ok in all")


def test_the_bench_over_two_fresh_processes_summarizes_each_row():
    """End to end: the overrides reach the processes, each records its rows, the summary
    follows (figure 10 at one thread, one timed run: the cheapest figure with a target)."""
    command = [
        sys.executable, "-m", "ptnet.tasks.bench", "figures=[10]", "figure_threads=[1]",
        "repeats=1", "processes=2",
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    assert done.stdout.count("--- 1 intra-op threads") == 2
    summary = done.stdout.split("=== each row over the 2 processes")[1]
    assert "PTNet training step, scene vs graph encoder" in summary
    assert summary.count("over 2 processes") == 3


def test_a_bad_process_count_is_refused_naming_the_setting():
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="bench", overrides=["processes=0"])
    with pytest.raises(ValueError, match="processes must be a process count >= 1, got 0"):
        bench_task.run(cfg)
