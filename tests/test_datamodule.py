import numpy as np
import pytest
import torch

from ptnet.data.batch import Batch
from ptnet.data.datamodule import TrajectoryDataModule, split_logs, training_subset
from ptnet.data.samples.config import SampleConfig
from tests.lane_graphs import t_junction_scenario

LOGS = [f"log{i:02d}" for i in range(40)]


def test_training_subsets_are_nested_for_one_seed():
    quarter = set(training_subset(LOGS, 0.25, seed=3))
    half = set(training_subset(LOGS, 0.5, seed=3))
    full = set(training_subset(LOGS, 1.0, seed=3))
    assert len(quarter) == 10 and len(half) == 20 and full == set(LOGS)
    assert quarter <= half <= full
    assert set(training_subset(LOGS, 0.25, seed=4)) != quarter


@pytest.mark.parametrize("fraction", [0.0, 1.5, -0.1])
def test_fraction_outside_the_unit_interval_names_the_parameter(fraction):
    with pytest.raises(ValueError, match=r"^fraction must be in \(0, 1\]"):
        training_subset(LOGS, fraction, seed=0)


def test_splits_partition_the_logs_and_do_not_depend_on_the_fraction():
    splits = split_logs(LOGS, 0.15, 0.15, seed=0)
    assert sorted(splits["train"] + splits["val"] + splits["test"]) == LOGS
    assert len(splits["test"]) == 6 and len(splits["val"]) == 6
    assert split_logs(LOGS, 0.15, 0.15, seed=0) == splits


class ListSource:
    """T-junction scenarios from a list of turns, one log and one record each.

    ``own_splits`` are returned by ``splits()``; a record named in ``broken`` raises on loading.
    """

    name = "list"

    def __init__(self, turns: list[str], tag: str = "a", own_splits=None, broken=()):
        self.turns = turns
        self.tag = tag
        self.own_splits = own_splits
        self.broken = set(broken)
        self.loaded: list[str] = []

    def cache_key(self) -> str:
        return f"{self.turns}|{self.tag}|{sorted(self.broken)}"

    def files(self) -> list:
        return []

    def records(self) -> list[str]:
        return [f"log{i}" for i in range(len(self.turns))]

    def load(self, record: str):
        self.loaded.append(record)
        if record in self.broken:
            raise OSError(f"{record}.parquet: truncated file")
        i = int(record.removeprefix("log"))
        base = t_junction_scenario(self.turns[i])
        yield type(base)(
            f"s{i}",
            record,
            base.dt,
            base.current_index,
            base.lanes,
            base.tracks,
            base.traffic_controls,
        )

    def splits(self):
        return self.own_splits


def make_datamodule(tmp_path, source, **kwargs) -> TrajectoryDataModule:
    args = dict(
        samples=SampleConfig(),
        history_steps=20,
        future_steps=60,
        dt=0.1,
        cache_dir=str(tmp_path),
        batch_size=3,
        val_fraction=0.2,
        test_fraction=0.2,
        preprocess_workers=0,
        progress=False,
    )
    return TrajectoryDataModule(source=source, **(args | kwargs))


def test_datamodule_serves_batches_and_keeps_the_test_set_fixed(tmp_path):
    turns = ["left", "right"] * 5
    full = make_datamodule(tmp_path, ListSource(turns))
    full.setup()
    small = make_datamodule(tmp_path, ListSource(turns), train_fraction=0.5)
    small.setup()
    assert torch.equal(full.split_indices["test"], small.split_indices["test"])
    assert len(small.split_indices["train"]) == 3 and len(full.split_indices["train"]) == 6
    assert set(small.split_indices["train"].tolist()) <= set(full.split_indices["train"].tolist())
    batch = next(iter(full.train_dataloader()))
    assert isinstance(batch, Batch) and len(batch) == 3
    assert batch.goal_paths.shape[1] == 3  # trimmed from 8 slots to the 3 goals used
    unfetched = make_datamodule(tmp_path, ListSource(turns), prefetch_batches=0)
    unfetched.setup()
    for prefetched, plain in zip(
        full.train_dataloader(), unfetched.train_dataloader(), strict=True
    ):  # the same batches in the same order, drawn ahead or not
        torch.testing.assert_close(prefetched.future, plain.future)


def test_cache_is_reused_and_its_key_follows_the_config(tmp_path, caplog):
    first = make_datamodule(tmp_path, ListSource(["left"] * 5))
    first.setup()
    again = make_datamodule(tmp_path, ListSource(["left"] * 5))
    with caplog.at_level("INFO"):
        again.setup()
    assert "sample cache:" in caplog.text and "building" not in caplog.text
    assert again.cache_path == first.cache_path
    other_source = make_datamodule(tmp_path, ListSource(["left"] * 5, tag="b"))
    other_samples = make_datamodule(
        tmp_path, ListSource(["left"] * 5), samples=SampleConfig(match_allowance=0.25)
    )
    assert len({first.cache_path, other_source.cache_path, other_samples.cache_path}) == 3


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("train_fraction", 0.0, r"^train_fraction must be in \(0, 1\]"),
        ("val_fraction", 1.0, r"^val_fraction must be in \[0, 1\)"),
        ("dt", 0.0, "^dt must be > 0"),
        ("batch_size", 0, "^batch_size and eval_batch_size must be >= 1"),
        ("prefetch_batches", -1, "^data.prefetch_batches must be a batch count >= 0"),
        ("prefetch_batches", 1.5, "^data.prefetch_batches must be a batch count >= 0"),
    ],
)
def test_bad_data_config_names_the_parameter(tmp_path, key, value, message):
    with pytest.raises(ValueError, match=message):
        make_datamodule(tmp_path, ListSource(["left"]), **{key: value})


def test_sample_logs_follow_the_scene_index(tmp_path):
    dm = make_datamodule(tmp_path, ListSource(["left", "right", "left", "right", "left"]))
    dm.setup()
    logs = dm.sample_set.sample_logs()
    assert list(logs) == [f"log{i}" for i in range(5)]
    assert np.all(dm.sample_set.tensors["scene"].numpy() == np.arange(5))
