"""predict.py: predictions of a checkpoint for every actor through the Trainer, as a parquet
file and figures, with the model and sample settings the checkpoint stores; the same for
scenarios in memory; checkpoints describe themselves, and a wrong request stops clearly."""

import logging
from pathlib import Path

import lightning as L
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import open_dict

from ptnet.checkpoint import CONFIG_KEY, _with_moved_targets, load_checkpoint
from ptnet.data.batch import Batch
from ptnet.data.datamodule import ordered_loader
from ptnet.data.geometry import from_frame
from ptnet.tasks.predict import COLUMNS, PredictionWriter, predict_scenarios, scored_tracks
from ptnet.tasks.predict import run as predict
from ptnet.tasks.train import run as train
from tests.lane_graphs import t_junction_scenario

TRAINED_WITH = ("model.temporal_modes=2", "data.samples.goal_feature_stride=10")
"""Settings other than the defaults: prediction must take them from the checkpoint."""


def fit_briefly(make_config, tmp_path: Path, *overrides: str) -> Path:
    """The last checkpoint of a fit of two batches with ``overrides``."""
    cfg = make_config("debug=fdr", "logger=csv", *overrides)
    cfg.callbacks.model_checkpoint.dirpath = str(tmp_path / "ckpt")
    cfg.trainer.fast_dev_run = False
    with open_dict(cfg):
        cfg.trainer.limit_train_batches = 2
        cfg.trainer.limit_val_batches = 1
        cfg.trainer.limit_test_batches = 1
    train(cfg)
    return tmp_path / "ckpt" / "last.ckpt"


@pytest.fixture
def trained(make_config, tmp_path):
    """``(make_config, checkpoint)`` of a PTNet-2T (goal features every 10th path point)
    trained for two batches."""
    return make_config, fit_briefly(make_config, tmp_path, *TRAINED_WITH)


def predict_config(make_config, checkpoint, *overrides):
    return make_config(
        f"ckpt_path={checkpoint}", "predict.max_figures=2", *overrides, config="predict"
    )


def test_predict_writes_every_actor_and_mode_in_the_world_frame(trained):
    make_config, checkpoint = trained
    cfg = predict_config(make_config, checkpoint)
    path = predict(cfg)
    out = Path(cfg.paths.output_dir)
    assert path == out / "predictions.parquet"
    table = pq.read_table(path)
    assert tuple(table.column_names) == COLUMNS
    rows = table.to_pydict()
    datamodule = instantiate(cfg.data)  # the checkpoint's samples were set into cfg.data
    samples = datamodule.split_samples(None)  # the evaluated actors, not the training-only ones
    assert rows["sample"] == sorted(rows["sample"])
    assert sorted(set(rows["sample"])) == list(range(len(samples)))
    # the checkpoint's model, with no model= given: 2 temporal modes and 4 reserve profiles
    # per goal, near-duplicates dropped, so every actor has at least K = 6 distinct modes
    per_actor = np.bincount(rows["sample"], minlength=len(samples))
    assert per_actor.min() >= 6
    goal_rows = sum(g >= 0 for g in rows["goal_index"])
    assert goal_rows <= int(samples.tensors["goal_mask"].sum()) * 6
    # probabilities of one actor sum to 1; the first point is a step ahead of the actor
    first = [r for r, s in enumerate(rows["sample"]) if s == 0]
    assert sum(rows["probability"][r] for r in first) == pytest.approx(1.0, abs=1e-5)
    origin = samples.tensors["origin"][0].double().numpy()
    start = np.array([rows["x"][first[0]][0], rows["y"][first[0]][0]])
    speed = float(samples.tensors["current_speed"][0])
    assert np.linalg.norm(start - origin) == pytest.approx(speed * 0.1, abs=0.5)
    assert all(len(x) == 60 for x in rows["x"]) and rows["track_id"][0].startswith("v")
    assert len(list((out / "scenes").glob("*.png"))) == 2


def test_the_writer_collects_trainer_batches_into_rows_of_the_right_samples(trained):
    make_config, checkpoint = trained
    module, config = load_checkpoint(checkpoint)
    cfg = predict_config(make_config, checkpoint)
    with open_dict(cfg.data):
        cfg.data.samples = config["data"]["samples"]
    datamodule = instantiate(cfg.data)
    datamodule.setup()
    samples = datamodule.sample_set.subset(datamodule.split_indices["test"])
    tables = []
    for batch_size in (7, len(samples)):
        writer = PredictionWriter(samples)
        trainer = L.Trainer(accelerator="cpu", logger=False, callbacks=[writer])
        trainer.predict(module, dataloaders=ordered_loader(samples, batch_size))
        tables.append(writer.table.to_pydict())
    # batch boundaries change nothing but float32 rounding (BLAS kernels block by batch size)
    floats = ("probability", "x", "y", "heading", "speed")
    for name, values in tables[0].items():
        if name in floats:
            assert np.allclose(values, tables[1][name], rtol=1e-5, atol=1e-4), name
        else:
            assert values == tables[1][name], name
    rows = tables[0]
    with torch.no_grad():
        prediction = module.net(Batch.from_tensors(samples.tensors, slice(None)).trim_goals())
    sample, mode = rows["sample"][-1], rows["mode"][-1]
    world = from_frame(
        prediction.trajectories[sample, mode].double().numpy(),
        samples.tensors["origin"][sample].double().numpy(),
        float(samples.tensors["yaw"][sample]),
    )
    np.testing.assert_allclose(rows["x"][-1], world[:, 0], atol=1e-4)
    assert rows["track_id"][-1] == samples.track_ids[sample]
    assert rows["scene_id"][-1] == samples.scene_ids[int(samples.tensors["scene"][sample])]


def test_checkpoints_store_the_resolved_model_and_sample_config(trained):
    make_config, checkpoint = trained
    stored = torch.load(checkpoint, weights_only=False)[CONFIG_KEY]
    assert "${" not in repr(stored)
    model = stored["model"]
    assert model["name"] == "ptnet" and model["temporal_modes"] == 2
    assert model["module"]["metrics"]["_target_"] == "ptnet.metrics.leaderboards.Av2Suite"
    assert model["module"]["net"]["head"]["future_steps"] == 60
    assert model["module"]["scheduler"]["T_max"] == 1
    assert stored["data"]["samples"]["goal_feature_stride"] == 10
    assert {k: v for k, v in stored["data"].items() if k != "samples"} == {
        "history_steps": 20,
        "future_steps": 60,
        "dt": 0.1,
    }


def test_other_data_is_predicted_with_the_checkpoints_sample_settings(trained, caplog):
    make_config, checkpoint = trained
    cfg = predict_config(make_config, checkpoint, "data=synthetic_quick", "data.source.seed=1")
    with caplog.at_level(logging.WARNING):
        table = pq.read_table(predict(cfg))
    assert "data.samples.goal_feature_stride" in caplog.text
    assert table.num_rows > 0 and cfg.data.samples.goal_feature_stride == 10


def test_model_given_to_predict_stops_with_a_clear_error(trained):
    make_config, checkpoint = trained
    with pytest.raises(ValueError, match="builds the model stored in the checkpoint.*drop model="):
        predict(predict_config(make_config, checkpoint, "model=goalnet"))


def test_a_time_grid_other_than_the_checkpoints_stops_with_a_clear_error(trained):
    make_config, checkpoint = trained
    with pytest.raises(ValueError, match=r"data.future_steps=30 \(checkpoint: 60\)"):
        predict(predict_config(make_config, checkpoint, "data.future_steps=30"))


def test_a_submission_needs_a_source_that_lists_the_scored_tracks(make_config):
    source = instantiate(make_config().data.source)  # the town: no benchmark's listing
    with pytest.raises(
        ValueError, match="submission=av2 needs the benchmark's dataset.*'synthetic'"
    ):
        scored_tracks(source, "test", "av2")


def test_a_checkpoint_without_its_config_or_file_gives_a_clear_error(trained, tmp_path):
    _, checkpoint = trained
    old = torch.load(checkpoint, weights_only=False)
    del old[CONFIG_KEY]
    torch.save(old, tmp_path / "old.ckpt")
    with pytest.raises(ValueError, match="stores no 'config' entry .* data.samples, data.history"):
        load_checkpoint(tmp_path / "old.ckpt")
    with pytest.raises(FileNotFoundError, match="ckpt_path: no checkpoint file"):
        load_checkpoint(tmp_path / "none.ckpt")


def test_a_checkpoint_whose_weights_no_longer_fit_its_net_says_so(trained, tmp_path):
    """As one trained with a goal-feature layout that changed since (the interaction columns
    grew from 4 to 8): here its stored samples config gets the features switched on."""
    _, checkpoint = trained
    stale = torch.load(checkpoint, weights_only=False)
    stale[CONFIG_KEY]["model"]["module"]["net"]["encoder"]["dims"]["samples"]["interaction"] = True
    torch.save(stale, tmp_path / "stale.ckpt")
    with pytest.raises(ValueError, match="weights do not fit the net .* retrain it"):
        load_checkpoint(tmp_path / "stale.ckpt")


def test_a_checkpoint_stored_before_modules_moved_loads_and_predicts(trained, tmp_path):
    """Its config names the goal-path config and the leaderboard suite by their old modules,
    and the population by its former name (``training``, now ``moving``)."""
    make_config, checkpoint = trained
    old = torch.load(checkpoint, weights_only=False)
    module_config = old[CONFIG_KEY]["model"]["module"]
    assert module_config["metrics"]["_target_"] == "ptnet.metrics.leaderboards.Av2Suite"
    module_config["metrics"]["_target_"] = "ptnet.metrics.benchmarks.Av2Suite"
    paths = old[CONFIG_KEY]["data"]["samples"]["paths"]
    assert paths["_target_"] == "ptnet.data.path_config.PathConfig"
    paths["_target_"] = "ptnet.data.paths.PathConfig"
    old[CONFIG_KEY]["data"]["samples"]["population"] = "training"
    module_config["population"] = "training"
    module_config["net"]["encoder"]["dims"]["samples"]["population"] = "training"
    torch.save(old, tmp_path / "moved.ckpt")
    module, config = load_checkpoint(tmp_path / "moved.ckpt")
    assert config["data"]["samples"]["population"] == "moving"
    assert _with_moved_targets(
        {"_target_": "ptnet.metrics.leaderboards.NuScenesSuite", "off_road_modes": 10}
    ) == {"_target_": "ptnet.metrics.leaderboards.NuScenesSuite"}
    samples = {"_target_": "ptnet.data.samples.config.SampleConfig", "off_map_distance": 4.0}
    assert _with_moved_targets(samples) == {"_target_": "ptnet.data.samples.config.SampleConfig"}
    samples["paths"] = {"_target_": "ptnet.data.goal_paths.PathConfig", "search_radius": 2.0}
    moved = _with_moved_targets(samples)["paths"]
    assert moved["_target_"] == "ptnet.data.path_config.PathConfig"
    assert moved["search_radius"] == 0.25  # from the lane area
    del samples["off_map_distance"]  # stored since: measured from the lane area already
    assert _with_moved_targets(samples)["paths"]["search_radius"] == 2.0
    assert config["data"]["samples"]["paths"]["_target_"] == "ptnet.data.path_config.PathConfig"
    assert type(module.suite).__module__ == "ptnet.metrics.leaderboards"
    assert predict(predict_config(make_config, tmp_path / "moved.ckpt")).is_file()


def test_a_checkpoint_stored_before_the_learned_map_free_path_loads_with_the_fixed_arc(
    trained, tmp_path
):
    """Its config has no ``map_free_path`` (nor its weights): the net is the paper's, whose
    map-free modes track the sample's fixed arc."""
    make_config, checkpoint = trained
    old = torch.load(checkpoint, weights_only=False)
    assert old[CONFIG_KEY]["model"]["map_free_path"]["enabled"]
    del old[CONFIG_KEY]["model"]["map_free_path"]
    del old[CONFIG_KEY]["model"]["module"]["net"]["map_free_path"]
    old["state_dict"] = {
        key: value for key, value in old["state_dict"].items() if "map_free_path" not in key
    }
    torch.save(old, tmp_path / "before.ckpt")
    module, _ = load_checkpoint(tmp_path / "before.ckpt")
    assert module.net.map_free_path is None
    assert predict(predict_config(make_config, tmp_path / "before.ckpt")).is_file()


def test_data_derived_buffers_load_from_the_checkpoint(make_config, tmp_path):
    checkpoint = fit_briefly(make_config, tmp_path, "model=covernet", "model.max_set_size=64")
    module, _ = load_checkpoint(checkpoint)
    stored = torch.load(checkpoint, weights_only=False)["state_dict"]["net.trajectory_set"]
    assert len(stored) > 0
    torch.testing.assert_close(module.net.trajectory_set, stored)


def test_predict_scenarios_in_memory_needs_only_the_history(trained):
    _, checkpoint = trained
    module, config = load_checkpoint(checkpoint)
    ended = t_junction_scenario("left", future=0)  # recorded up to the current step only
    table = predict_scenarios(module, [ended], config["data"], accelerator="cpu")
    rows = table.to_pydict()
    # the stem actor has three goals (left, right, map-free), six modes each before the
    # near-duplicates go: at least K = 6 on its goals
    modes = len(rows["x"])
    assert 6 <= modes <= 18
    assert rows["scene_id"] == ["t-junction"] * modes and rows["track_id"] == ["car"] * modes
    assert set(rows["goal_index"]) <= {0, 1, 2} and all(len(x) == 60 for x in rows["x"])
    assert sum(rows["probability"]) == pytest.approx(1.0, abs=1e-5)
    current = ended.tracks[0].position[ended.current_index]
    assert rows["origin_x"][0] == pytest.approx(current[0], abs=1e-4)
    # the future, where recorded, changes nothing: inputs never see it
    recorded = predict_scenarios(
        module, [t_junction_scenario("left")], config["data"], accelerator="cpu"
    )
    np.testing.assert_allclose(recorded.to_pydict()["x"], rows["x"], atol=1e-5)
    np.testing.assert_allclose(recorded.to_pydict()["probability"], rows["probability"], atol=1e-6)
