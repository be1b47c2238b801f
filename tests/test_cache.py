"""The sharded sample cache: parallel equals serial, interrupted builds resume, bad records
are skipped and named, a source's own splits are used; the store is memory-mapped and loads
without unpickling; every load checks sizes and headers, every checksum is checked by the merge,
after a restart and on request; damaged files, older layouts and changed dataset files are
rebuilt with a message naming them; builders share the shards through claims; a worker that
cannot start or dies fails the build."""

import json
import os
import pickle
import shutil
import socket
import subprocess
import sys
import time
from concurrent import futures
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
import pytest
import torch

from ptnet.data.cache import checks, claims, folder, layout, merge
from ptnet.data.cache.build import build_cache
from ptnet.data.cache.layout import CacheDamaged, CacheOutdated
from ptnet.data.cache.load import load_cache
from ptnet.data.datamodule import SampleDataset
from ptnet.data.samples.builder import SampleBuilder
from ptnet.data.samples.config import SampleConfig
from tests.test_datamodule import ListSource, make_datamodule

TURNS = ["left", "right", "left", "right", "left"]


def builder() -> SampleBuilder:
    return SampleBuilder(SampleConfig(), 20, 60, 0.1)


def build(source, directory, **kwargs):
    build_cache(source, builder(), directory, progress=False, **kwargs)
    return load_cache(directory)


def assert_same_samples(a, b) -> None:
    assert a.tensors.keys() == b.tensors.keys()
    for key, value in a.tensors.items():
        assert torch.equal(value, b.tensors[key]), key
    assert a.scene_ids == b.scene_ids and a.log_ids == b.log_ids
    assert a.summary.lines() == b.summary.lines()


def test_parallel_build_gives_the_same_samples_and_summary(tmp_path):
    source = ListSource(TURNS, broken={"log2"})
    serial = build(source, tmp_path / "serial", records_per_shard=2, workers=0)
    parallel = build(source, tmp_path / "parallel", records_per_shard=2, workers=2)
    assert_same_samples(serial, parallel)
    assert serial.scene_ids == ["s0", "s1", "s3", "s4"]


class InterruptedSource(ListSource):
    """Stops the process (as Ctrl-C would) when it reaches ``stop_at``."""

    def __init__(self, turns, stop_at: str):
        super().__init__(turns)
        self.stop_at = stop_at

    def cache_key(self) -> str:
        return ListSource(self.turns).cache_key()

    def load(self, record: str):
        if record == self.stop_at:
            raise KeyboardInterrupt
        yield from super().load(record)


def test_an_interrupted_build_resumes_with_the_missing_shards_only(tmp_path):
    directory = tmp_path / "cache"
    with pytest.raises(KeyboardInterrupt):
        build_cache(
            InterruptedSource(TURNS, stop_at="log3"),
            builder(),
            directory,
            records_per_shard=1,
            progress=False,
        )
    assert sorted(p.name for p in (directory / "shards").iterdir()) == ["00000", "00001", "00002"]
    assert json.loads((directory / "index.json").read_text())["complete"] is False
    with pytest.raises(RuntimeError, match="incomplete"):
        load_cache(directory)
    resumed_source = ListSource(TURNS)
    resumed = build(resumed_source, directory, records_per_shard=1)
    assert resumed_source.loaded == ["log3", "log4"]
    assert_same_samples(resumed, build(ListSource(TURNS), tmp_path / "whole", records_per_shard=1))


def test_a_complete_cache_loads_without_touching_the_source(tmp_path):
    build(ListSource(TURNS), tmp_path, records_per_shard=2)
    again = ListSource(TURNS)
    samples = build(again, tmp_path, records_per_shard=2)
    assert again.loaded == [] and len(samples) == 5


def test_a_record_that_fails_to_load_is_skipped_named_and_summarised(tmp_path):
    samples = build(ListSource(TURNS, broken={"log1", "log4"}), tmp_path, records_per_shard=2)
    assert samples.scene_ids == ["s0", "s2", "s3"]
    assert sum(samples.summary.scenarios_skipped.values()) == 2
    assert "log1: OSError: log1.parquet: truncated file" in samples.summary.skipped_names
    summary_file = (tmp_path / "summary.txt").read_text()
    assert "skipped: 2" in summary_file and "log4.parquet: truncated file" in summary_file


def test_a_source_without_records_says_so(tmp_path):
    with pytest.raises(ValueError, match="lists no record"):
        build(ListSource([]), tmp_path)


def test_the_datamodule_uses_the_sources_own_splits_and_refuses_unnamed_overlaps(tmp_path, caplog):
    own = {"train": ["log0", "log1", "log2"], "val": ["log3"], "test": ["log3", "log4"]}
    with pytest.raises(
        ValueError,
        match=r"val and test splits overlap in 1 of 2 logs.*"
        r"data.allow_split_overlap=\[val/test\]",
    ):
        make_datamodule(tmp_path, ListSource(TURNS, own_splits=own)).setup()
    dm = make_datamodule(
        tmp_path, ListSource(TURNS, own_splits=own), allow_split_overlap=["val/test"]
    )
    with caplog.at_level("WARNING"):
        dm.setup()
    assert dm.split_indices["train"].tolist() == [0, 1, 2]
    assert dm.split_indices["test"].tolist() == [3, 4]
    assert "val and test splits overlap in 1 of 2 logs" in caplog.text
    assert "train and test splits overlap" not in caplog.text
    own["train"].append("log4")
    overlapping = make_datamodule(
        tmp_path, ListSource(TURNS, tag="b", own_splits=own), allow_split_overlap=["val/test"]
    )
    with pytest.raises(
        ValueError,
        match=r"train and test splits overlap in 1 of 2 logs.*"
        r"allow_split_overlap=\[train/test,val/test\]",
    ):
        overlapping.setup()
    with pytest.raises(ValueError, match="allow_split_overlap lists"):
        make_datamodule(tmp_path, ListSource(TURNS), allow_split_overlap=["test/train"])


def _build_in_a_joblib_worker(source, directory):
    return build(source, directory, records_per_shard=2, workers=2).scene_ids


def test_a_build_inside_a_joblib_sweep_job_runs_in_process(tmp_path):
    """A joblib (loky) worker, as `hydra/launcher=parallel` runs sweep jobs, cannot spawn the
    build's worker pool: the build runs in the job's process and gives the same samples."""
    from joblib import Parallel, delayed

    source = ListSource(TURNS, broken={"log2"})
    (scene_ids,) = Parallel(n_jobs=2, backend="loky", timeout=120)(
        [delayed(_build_in_a_joblib_worker)(source, tmp_path / "in-worker")]
    )
    serial = build(source, tmp_path / "serial", records_per_shard=2, workers=0)
    assert scene_ids == serial.scene_ids
    assert_same_samples(load_cache(tmp_path / "in-worker"), serial)


def test_the_store_is_memory_mapped_and_equals_its_in_memory_read(tmp_path):
    mapped = build(ListSource(TURNS), tmp_path, records_per_shard=2)
    maps = Path("/proc/self/maps").read_text()
    assert str(tmp_path / "samples" / "goal_paths.npy") in maps
    assert_same_samples(mapped, load_cache(tmp_path, in_memory=True))
    assert mapped.tensors["origin"].dtype == torch.float64
    assert mapped.tensors["history"].dtype == torch.float32
    assert len(mapped.scene_lanes) == 5 and mapped.scene_lanes[4][0].shape[1] == 2
    assert not (tmp_path / "shards").exists()  # merged, then deleted


def test_the_store_loads_without_unpickling(tmp_path, monkeypatch):
    build(ListSource(TURNS), tmp_path, records_per_shard=2)

    def refuse(*args, **kwargs):
        raise AssertionError("the cache must not unpickle")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    assert len(load_cache(tmp_path)) == 5


def _halve(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flip_last_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    ("damage", "why", "verify"),
    [(_halve, "bytes, written with", "cheap"), (_flip_last_byte, "checksum differs", "full")],
)
def test_a_damaged_store_file_is_named_and_rebuilt(tmp_path, caplog, damage, why, verify):
    first = make_datamodule(tmp_path, ListSource(TURNS))
    first.prepare_data()
    intact = load_cache(first.cache_path, in_memory=True)  # a mapping of a truncated file faults
    damaged = first.cache_path / "samples" / "goal_paths.npy"
    damage(damaged)
    with pytest.raises(CacheDamaged, match=f"{damaged}: .*{why}"):
        load_cache(first.cache_path, verify=verify)
    again = make_datamodule(tmp_path, ListSource(TURNS), cache_verify=verify)
    with caplog.at_level("WARNING"):
        again.setup()
    assert f"the sample cache is damaged: {damaged}" in caplog.text
    assert_same_samples(again.sample_set, intact)


def _count_checksums(monkeypatch) -> list[Path]:
    """Record the files the checks of a load checksum from now on."""
    read, real_checksum = [], checks.file_checksum

    def counted(path: Path) -> str:
        read.append(path)
        return real_checksum(path)

    monkeypatch.setattr(checks, "file_checksum", counted)
    return read


def test_a_cheap_load_reads_no_checksum_and_a_full_one_finds_a_same_size_alteration(
    tmp_path, monkeypatch
):
    build(ListSource(TURNS), tmp_path, records_per_shard=2)
    altered = tmp_path / "samples" / "history.npy"
    _flip_last_byte(altered)
    checksummed = _count_checksums(monkeypatch)
    assert len(load_cache(tmp_path)) == 5  # the merge checked it in this boot: sizes only
    assert checksummed == []
    with pytest.raises(CacheDamaged, match=f"{altered}: checksum differs"):
        load_cache(tmp_path, verify="full")
    with pytest.raises(ValueError, match=r"verify must be one of \['cheap', 'full'\], got 'all'"):
        load_cache(tmp_path, verify="all")
    with pytest.raises(ValueError, match=r"data.cache_verify must be one of \['cheap', 'full'\]"):
        make_datamodule(tmp_path, ListSource(TURNS), cache_verify="paranoid")


def test_the_first_load_after_the_machine_restarted_checks_every_checksum_once(
    tmp_path, monkeypatch, caplog
):
    build(ListSource(TURNS), tmp_path, records_per_shard=2)
    files = len(json.loads((tmp_path / "samples" / "meta.json").read_text())["files"])
    checksummed = _count_checksums(monkeypatch)
    monkeypatch.setattr(checks, "boot_id", lambda: "a later boot")
    with caplog.at_level("INFO"):
        load_cache(tmp_path)
    assert len(checksummed) == files
    assert "this machine restarted since its last full check" in caplog.text
    load_cache(tmp_path)
    assert len(checksummed) == files  # recorded: the next load is cheap again
    _flip_last_byte(tmp_path / "samples" / "scene.npy")
    monkeypatch.setattr(checks, "boot_id", lambda: "a crash later")
    with pytest.raises(CacheDamaged, match="scene.npy: checksum differs"):
        load_cache(tmp_path)


def test_a_merge_that_reads_back_other_bytes_than_it_wrote_fails_by_name(tmp_path, monkeypatch):
    real_checksum = merge.file_checksum

    def misread_store(path: Path) -> str:
        return "0" * 32 if path.parent.name.startswith("samples.partial") else real_checksum(path)

    monkeypatch.setattr(merge, "file_checksum", misread_store)
    misread = r"samples.partial-[^/]*/actor_features.npy: reads back other bytes than were written"
    with pytest.raises(CacheDamaged, match=misread):
        build(ListSource(TURNS), tmp_path, records_per_shard=2)
    assert json.loads((tmp_path / "index.json").read_text())["complete"] is False


def _rewrite_meta(store: Path, change) -> None:
    meta = json.loads((store / "meta.json").read_text())
    change(meta)
    (store / "meta.json").write_text(json.dumps(meta))


def test_a_store_file_whose_size_header_or_rows_disagree_is_named(tmp_path):
    build(ListSource(TURNS), tmp_path, records_per_shard=2)
    store = tmp_path / "samples"
    padded = store / "yaw.npy"
    padded.write_bytes(padded.read_bytes() + b"\0" * 8)
    with pytest.raises(CacheDamaged, match=f"{padded}: {padded.stat().st_size} bytes, written"):
        load_cache(tmp_path)
    _rewrite_meta(store, lambda meta: meta["files"]["yaw"].update(bytes=padded.stat().st_size))
    with pytest.raises(CacheDamaged, match=f"{padded}: its header's .* needs 40 bytes of data, "):
        load_cache(tmp_path)
    shorter = store / "current_speed.npy"
    np.save(shorter, np.zeros(4, np.float32))
    _rewrite_meta(
        store, lambda meta: meta["files"]["current_speed"].update(bytes=shorter.stat().st_size)
    )
    padded.write_bytes(padded.read_bytes()[:-8])
    _rewrite_meta(store, lambda meta: meta["files"]["yaw"].update(bytes=padded.stat().st_size))
    with pytest.raises(CacheDamaged, match=rf"{shorter}: \(4,\) rows, .*meta.json counts 5"):
        load_cache(tmp_path)


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]


def test_a_cache_of_an_older_layout_in_its_folder_is_rebuilt_with_one_line(tmp_path, caplog):
    """A hand-copied folder of this format whose samples lack a field (written before the
    field was added): one warning naming it, the cache rebuilt, the samples right."""
    first = make_datamodule(tmp_path, ListSource(TURNS))
    first.setup()
    intact = first.sample_set
    store = first.cache_path / "samples"

    def drop_lane_change(meta: dict) -> None:
        meta["fields"].remove("goal_is_lane_change")
        del meta["files"]["goal_is_lane_change"]

    _rewrite_meta(store, drop_lane_change)
    (store / "goal_is_lane_change.npy").unlink()
    with pytest.raises(CacheOutdated, match=r"lack the fields \['goal_is_lane_change'\]"):
        load_cache(first.cache_path)
    again = make_datamodule(tmp_path, ListSource(TURNS))
    with caplog.at_level("WARNING"):
        again.setup()
    (line,) = _warnings(caplog)
    assert line.startswith(f"the sample cache is of another layout: {store / 'meta.json'}: ")
    assert line.endswith("; rebuilding it")
    assert_same_samples(again.sample_set, intact)


def test_a_cache_of_another_format_is_never_read(tmp_path, caplog):
    dm = make_datamodule(tmp_path, ListSource(TURNS))
    dm.setup()
    old = tmp_path / "list-0123456789abcdef"
    shutil.copytree(dm.cache_path, old)
    plan = json.loads((old / "index.json").read_text())
    (old / "index.json").write_text(json.dumps(plan | {"format": layout.CACHE_FORMAT - 1}))
    with pytest.raises(CacheOutdated, match=f"format {layout.CACHE_FORMAT - 1}, this code reads"):
        load_cache(old)
    other = make_datamodule(tmp_path, ListSource(TURNS, tag="b"))
    with caplog.at_level("WARNING"):
        other.setup()
    (line,) = _warnings(caplog)
    assert f"{old} (format {layout.CACHE_FORMAT - 1}, " in line and dm.cache_path.name not in line
    assert f"writes format {layout.CACHE_FORMAT}, so it builds a new cache in " in line
    assert "leaves them in place" in line
    index = dm.cache_path / "index.json"
    index.write_text(json.dumps(plan | {"format": layout.CACHE_FORMAT - 1}))
    caplog.clear()
    again = make_datamodule(tmp_path, ListSource(TURNS))
    with caplog.at_level("WARNING"):
        again.setup()
    (line,) = _warnings(caplog)
    assert f"it has format {layout.CACHE_FORMAT - 1}, this code reads" in line
    assert_same_samples(again.sample_set, dm.sample_set)


class FileSource(ListSource):
    """A :class:`ListSource` whose records read files of ``folder`` (for the listing)."""

    def __init__(self, turns, folder: Path):
        super().__init__(turns)
        self.folder = folder

    def files(self) -> list[Path]:
        return sorted(self.folder.glob("*.parquet"))


def test_changed_dataset_files_rebuild_the_cache_and_unchanged_ones_are_stat_once(
    tmp_path, caplog, monkeypatch
):
    data = tmp_path / "data"
    data.mkdir()
    for i in range(len(TURNS)):
        (data / f"log{i}.parquet").write_text("x")
    build(FileSource(TURNS, data), tmp_path / "cache", records_per_shard=2)
    listed = []
    real_listing = folder.file_listing
    monkeypatch.setattr(folder, "file_listing", lambda s: listed.append(1) or real_listing(s))
    make_datamodule(tmp_path / "dm", FileSource(TURNS, data)).setup()
    dm = make_datamodule(tmp_path / "dm", FileSource(TURNS, data))
    dm.setup()
    dm.prepare_data()  # Lightning calls it again: the files are not listed again
    assert len(listed) == 2  # once when the first built, once when the second checked
    (data / "log3.parquet").write_text("changed")
    source = FileSource(TURNS, data)
    with caplog.at_level("WARNING"):
        build(source, tmp_path / "cache", records_per_shard=2)
    assert "dataset files 1 changed (e.g. " in caplog.text and "log3.parquet" in caplog.text
    assert source.loaded == [f"log{i}" for i in range(len(TURNS))]


def _claim_file(directory: Path, name: str, host: str, pid: int, age: float = 0.0) -> Path:
    path = directory / "claims" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"host": host, "pid": pid, "token": "other"}))
    if age:
        then = time.time() - age
        os.utime(path, (then, then))
    return path


def test_builders_skip_live_claims_and_take_over_stopped_ones(tmp_path, caplog):
    (tmp_path / "index.json").parent.mkdir(exist_ok=True)
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _claim_file(tmp_path, "00001", socket.gethostname(), other.pid)
        _claim_file(tmp_path, "00002", "another-host", 1, age=claims.STALE_SECONDS + 5)
        source = ListSource(TURNS)
        done = build_cache(
            source, builder(), tmp_path, records_per_shard=2, progress=False, merge=False
        )
        assert not done and source.loaded == ["log0", "log1", "log4"]  # shard 1 is held
        other.kill()
        other.wait()
        resumed = ListSource(TURNS)
        with caplog.at_level("WARNING"):
            samples = build(resumed, tmp_path, records_per_shard=2)
        assert "00001: its builder stopped; taking its claim over" in caplog.text
        assert resumed.loaded == ["log2", "log3"]
    finally:
        other.kill()
    assert_same_samples(samples, build(ListSource(TURNS), tmp_path / "whole", records_per_shard=2))
    assert not list((tmp_path / "claims").iterdir())


class DyingSource(ListSource):
    """Kills the worker process that loads ``log1``."""

    def load(self, record: str):
        if record == "log1":
            os._exit(3)
        yield from super().load(record)


class UnstartableSource(ListSource):
    """Cannot be unpickled: a spawned worker fails before it starts."""

    def __setstate__(self, state):
        raise ImportError("this source cannot be loaded in a worker")


@pytest.mark.parametrize("source", [DyingSource(TURNS), UnstartableSource(TURNS)])
def test_a_worker_that_dies_or_cannot_start_fails_the_build(tmp_path, source):
    started = time.perf_counter()
    with pytest.raises(RuntimeError, match="a preprocessing worker could not start or died"):
        build_cache(source, builder(), tmp_path, records_per_shard=1, workers=2, progress=False)
    assert time.perf_counter() - started < 120
    assert not list((tmp_path / "claims").iterdir())


def test_a_pool_that_breaks_between_two_shards_fails_the_build_by_name(tmp_path, monkeypatch):
    """A worker that dies while this process hands out the next shard breaks the pool at
    ``submit``, not at a result: the same error, naming the shard the workers were building
    (0, not the one being handed out), and no claim left."""
    submitted = []

    def submit_then_break(executor, function, *args):
        if submitted:
            raise BrokenProcessPool("A child process terminated abruptly")
        submitted.append(args)
        return original_submit(executor, function, *args)

    original_submit = futures.ProcessPoolExecutor.submit
    monkeypatch.setattr(futures.ProcessPoolExecutor, "submit", submit_then_break)
    with pytest.raises(RuntimeError, match="could not start or died while building shard 0 "):
        build_cache(
            ListSource(TURNS), builder(), tmp_path, records_per_shard=1, workers=2, progress=False
        )
    assert not list((tmp_path / "claims").iterdir())


def test_released_pages_read_back_the_same_samples_and_loaders_release_them(tmp_path):
    mapped = build(ListSource(TURNS), tmp_path, records_per_shard=2)
    expected = load_cache(tmp_path, in_memory=True)
    for _ in range(2):
        assert_same_samples(mapped, expected)
        mapped.release_pages()
    released = []
    dataset = SampleDataset(mapped.tensors, torch.arange(5), lambda: released.append(1))
    for _ in range(3):
        dataset[[0, 1]]
    assert len(released) == 3
