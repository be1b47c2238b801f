"""task=predict: predictions of a checkpoint for every actor, as a parquet file and figures;
the same for scenarios in memory; a checkpoint of another model stops with a clear error."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from omegaconf import open_dict

from ptnet.data.samples.config import SampleConfig
from ptnet.tasks.predict import COLUMNS, load_module, predict_scenarios
from ptnet.tasks.train import execute, run
from tests.lane_graphs import t_junction_scenario


@pytest.fixture
def trained(make_config, tmp_path):
    """``(make_config, checkpoint)`` of a PTNet trained for one batch."""
    cfg = make_config("debug=fdr", "logger=csv")
    cfg.callbacks.model_checkpoint.dirpath = str(tmp_path / "ckpt")
    cfg.trainer.fast_dev_run = False
    with open_dict(cfg):
        cfg.trainer.limit_train_batches = 2
        cfg.trainer.limit_val_batches = 1
        cfg.trainer.limit_test_batches = 1
    run(cfg)
    return make_config, tmp_path / "ckpt" / "last.ckpt"


def predict_config(make_config, checkpoint, *overrides):
    cfg = make_config(
        "task=predict", f"ckpt_path={checkpoint}", "predict.max_figures=2", *overrides
    )
    return cfg


def test_predict_writes_every_actor_and_mode_in_the_world_frame(trained):
    make_config, checkpoint = trained
    cfg = predict_config(make_config, checkpoint)
    execute(cfg)
    out = Path(cfg.paths.output_dir)
    table = pq.read_table(out / "predictions.parquet")
    assert tuple(table.column_names) == COLUMNS
    rows = table.to_pydict()
    module = load_module(cfg, checkpoint)
    from hydra.utils import instantiate

    datamodule = instantiate(cfg.data)
    datamodule.setup()
    samples = datamodule.sample_set
    assert sorted(set(rows["sample"])) == list(range(len(samples)))
    expected_rows = int(samples.tensors["goal_mask"].sum()) * module.net.head.temporal_modes
    assert table.num_rows == expected_rows
    # probabilities of one actor sum to 1; the first point is a step ahead of the actor
    first = [r for r, s in enumerate(rows["sample"]) if s == 0]
    assert sum(rows["probability"][r] for r in first) == pytest.approx(1.0, abs=1e-5)
    origin = samples.tensors["origin"][0].double().numpy()
    start = np.array([rows["x"][first[0]][0], rows["y"][first[0]][0]])
    speed = float(samples.tensors["current_speed"][0])
    assert np.linalg.norm(start - origin) == pytest.approx(speed * 0.1, abs=0.5)
    assert all(len(x) == 60 for x in rows["x"]) and rows["track_id"][0].startswith("v")
    assert len(list((out / "scenes").glob("*.png"))) == 2


def test_predict_scenarios_in_memory_needs_only_the_history(trained):
    make_config, checkpoint = trained
    module = load_module(predict_config(make_config, checkpoint), checkpoint)
    ended = t_junction_scenario("left", future=0)  # recorded up to the current step only
    table = predict_scenarios(module, [ended], SampleConfig(), 20, 60, 0.1)
    rows = table.to_pydict()
    # the stem actor has three goals (left, right, map-free): one row per goal and mode
    assert rows["scene_id"] == ["t-junction"] * 3 and rows["track_id"] == ["car"] * 3
    assert rows["goal_index"] == [0, 1, 2] and all(len(x) == 60 for x in rows["x"])
    assert sum(rows["probability"]) == pytest.approx(1.0, abs=1e-5)
    current = ended.tracks[0].position[ended.current_index]
    assert rows["origin_x"][0] == pytest.approx(current[0], abs=1e-4)
    # the future, where recorded, changes nothing: inputs never see it
    recorded = predict_scenarios(module, [t_junction_scenario("left")], SampleConfig(), 20, 60, 0.1)
    np.testing.assert_allclose(recorded.to_pydict()["x"], rows["x"], atol=1e-5)
    np.testing.assert_allclose(recorded.to_pydict()["probability"], rows["probability"], atol=1e-6)


def test_a_checkpoint_of_another_model_or_size_gives_a_clear_error(trained):
    make_config, checkpoint = trained
    with pytest.raises(ValueError, match="holds a PTNet, but model=goalnet builds a GoalNet"):
        load_module(predict_config(make_config, checkpoint, "model=goalnet"), checkpoint)
    with pytest.raises(ValueError, match=r"other model settings .* checkpoint \(128,"):
        load_module(predict_config(make_config, checkpoint, "model.hidden_dim=64"), checkpoint)
    with pytest.raises(FileNotFoundError, match="ckpt_path: no checkpoint file"):
        load_module(predict_config(make_config, checkpoint), checkpoint.parent / "none.ckpt")


def test_checkpoints_record_the_net_class(trained):
    _, checkpoint = trained
    assert torch.load(checkpoint, weights_only=False)["net_class"] == "PTNet"
