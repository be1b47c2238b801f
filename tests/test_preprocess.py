"""``python -m ptnet.tasks.preprocess``: builders started together split the shards, a killed one is
taken over and the cache equals an uninterrupted build, and the submitit array build (local
executor) equals the single-process build."""

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from ptnet.data.cache.load import load_cache

REPO = Path(__file__).resolve().parents[1]
TOWN = [
    "data=synthetic_quick",
    "data.source.config.num_logs=8",
    "data.source.config.towns=2",
    "data.source.config.vehicles_per_log=10",
    "data.records_per_shard=1",
    "data.preprocess_workers=0",
]
BUILT = re.compile(r"built shard (\d+) of (\d+)")

pytestmark = pytest.mark.slow


def _start(cache_dir: Path, log: Path, *overrides: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ptnet.tasks.preprocess",
            *TOWN,
            f"paths.cache_dir={cache_dir}",
            f"hydra.run.dir={log.parent / log.stem}",
            *overrides,
        ],
        cwd=REPO,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(log.parent)},
    )


def _cache(cache_dir: Path) -> Path:
    (folder,) = cache_dir.glob("synthetic-*")
    return folder


def _assert_same_cache(a: Path, b: Path) -> None:
    first, second = load_cache(_cache(a), in_memory=True), load_cache(_cache(b), in_memory=True)
    assert first.tensors.keys() == second.tensors.keys()
    for key, value in first.tensors.items():
        assert torch.equal(value, second.tensors[key]), key
    assert first.scene_ids == second.scene_ids and first.track_ids == second.track_ids
    assert first.summary.lines() == second.summary.lines()
    assert all(
        (x == y).all()
        for scene in range(len(first.scene_lanes))
        for x, y in zip(first.scene_lanes[scene], second.scene_lanes[scene], strict=True)
    )


def _built(log: Path) -> list[int]:
    return [int(m.group(1)) for m in BUILT.finditer(log.read_text())]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted single-process build."""
    folder = tmp_path_factory.mktemp("reference")
    process = _start(folder / "cache", folder / "single.log")
    assert process.wait(timeout=300) == 0, (folder / "single.log").read_text()[-3000:]
    return folder / "cache"


def test_two_builders_started_together_split_the_shards(tmp_path, reference):
    logs = [tmp_path / "first.log", tmp_path / "second.log"]
    processes = [_start(tmp_path / "cache", log) for log in logs]
    for process, log in zip(processes, logs, strict=True):
        assert process.wait(timeout=300) == 0, log.read_text()[-3000:]
    built = [_built(log) for log in logs]
    assert sorted(built[0] + built[1]) == list(range(8))  # every shard once
    assert built[0] and built[1]
    assert "another builder wrote it first" not in logs[0].read_text() + logs[1].read_text()
    _assert_same_cache(tmp_path / "cache", reference)


def test_a_builder_killed_mid_build_is_taken_over_and_the_cache_is_unchanged(tmp_path, reference):
    victim_log, survivor_log = tmp_path / "victim.log", tmp_path / "survivor.log"
    victim = _start(tmp_path / "cache", victim_log)
    deadline = time.monotonic() + 240
    while not _built(victim_log):
        assert time.monotonic() < deadline and victim.poll() is None, victim_log.read_text()
        time.sleep(0.2)
    survivor = _start(tmp_path / "cache", survivor_log)
    victim.kill()
    victim.wait()
    assert survivor.wait(timeout=300) == 0, survivor_log.read_text()[-3000:]
    _assert_same_cache(tmp_path / "cache", reference)
    assert not (_cache(tmp_path / "cache") / "shards").exists()


def test_the_submitit_array_build_equals_the_single_process_build(tmp_path, reference):
    log = tmp_path / "array.log"
    process = _start(
        tmp_path / "cache",
        log,
        "array.tasks=2",
        "array.cluster=local",
        f"array.folder={tmp_path / 'submitit'}",
    )
    assert process.wait(timeout=400) == 0, log.read_text()[-3000:]
    task_logs = "".join(p.read_text() for p in (tmp_path / "submitit").glob("*_log.*"))
    assert sorted(int(m.group(1)) for m in BUILT.finditer(task_logs)) == list(range(8))
    assert "submitted 2 shard-building tasks" in log.read_text()
    _assert_same_cache(tmp_path / "cache", reference)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("array.tasks=-1", "array.tasks must be a task count >= 0, got -1"),
        ("array.tasks=true", "array.tasks must be a task count >= 0, got True"),
        ("array.cluster=pbs", r"array.cluster must be one of \['slurm', 'local'\], got 'pbs'"),
    ],
)
def test_bad_array_settings_are_named(override, message):
    from hydra import compose, initialize_config_dir

    from ptnet.tasks.preprocess import check_array

    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("preprocess", overrides=[override])
    with pytest.raises(ValueError, match=message):
        check_array(cfg.array)
