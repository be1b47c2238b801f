"""Real data end to end: the AV2 recordings in ``../shared/data/av2`` and the nuScenes-format
fixture go through the configs, the sample cache, PTNet and GoalNet, and a whole training run."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import torch
from hydra.utils import instantiate

from ptnet.data.geometry import from_frame
from ptnet.lit_module import off_road_modes
from ptnet.metrics.accumulators import OffRoadRate
from ptnet.metrics.feasibility import feasibility_violations
from ptnet.metrics.leaderboards import NuScenesSuite
from ptnet.models.prediction import Prediction
from ptnet.tasks.submission import write_nuscenes_submission
from ptnet.tasks.train import run as train
from tests.nuscenes_fixture import SCENES, write_nuscenes_fixture
from tests.test_av2 import samples_root  # noqa: F401 (fixture: skips without the recordings)

# ruff: noqa: F811 (the imported fixture is a parameter of the tests)

EVERY_SPLIT_IN_VAL = "data.allow_split_overlap=[train/val,train/test,val/test]"
AV2_DATA = {
    "av2": (
        "motion_forecasting",
        ["data.source.splits.train=val", "data.source.splits.test=val", EVERY_SPLIT_IN_VAL],
    ),
    "av2_sensor": ("sensor", ["data.source.splits.train=val", EVERY_SPLIT_IN_VAL]),
}


def real_data_overrides(name: str, root: Path) -> list[str]:
    folder, overrides = AV2_DATA[name]
    return [f"data={name}", f"data.root={root / folder}", "data.preprocess_workers=0", *overrides]


@pytest.fixture
def nuscenes_root(tmp_path) -> Path:
    root = tmp_path / "nuscenes"
    write_nuscenes_fixture(root)
    return root


def first_test_batch(cfg) -> tuple:
    datamodule = instantiate(cfg.data)
    datamodule.setup()
    return datamodule, next(iter(datamodule.test_dataloader()))


@pytest.mark.parametrize("name", sorted(AV2_DATA))
def test_ptnet_and_goalnet_run_on_real_batches_and_ptnet_stays_feasible(
    make_config,
    samples_root,
    name,
):
    cfg = make_config(*real_data_overrides(name, samples_root), tiny=False)
    datamodule, batch = first_test_batch(cfg)
    summary = datamodule.sample_set.summary
    print(
        f"\n{name}: {len(datamodule.sample_set)} samples; ground-truth violation rates "
        + ", ".join(
            f"{key} {summary.ground_truth_violation_rate(key):.3f}"
            for key in ("curvature", "lateral_speed", "traversal_accel_min", "any")
        )
    )
    for model in ("ptnet", "goalnet"):
        model_cfg = make_config(
            *real_data_overrides(name, samples_root), f"model={model}", tiny=False
        )
        net = instantiate(model_cfg.model.module).net.eval()
        with torch.no_grad():
            prediction = net(batch)
        assert prediction.trajectories.shape[:1] == (len(batch),)
        assert torch.isfinite(prediction.trajectories[prediction.mode_mask]).all()
        if model == "ptnet":
            modes = prediction.trajectories.shape[1]
            violations = feasibility_violations(
                prediction.trajectories,
                prediction.headings,
                torch.zeros(len(batch), modes, 2),
                torch.zeros(len(batch), modes),
                cfg.data.dt,
            )
            real = prediction.mode_mask
            for key in ("curvature", "traversal_accel_min", "traversal_accel_max"):
                assert int(violations[key][real].sum()) == 0, key


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(AV2_DATA))
def test_training_on_real_av2_data_runs_end_to_end(make_config, samples_root, name):
    cfg = make_config(*real_data_overrides(name, samples_root), "debug=fdr", tiny=False)
    metrics = train(cfg)
    written = json.loads((Path(cfg.paths.output_dir) / "test_metrics.json").read_text())
    assert written == metrics and metrics["test/min_ade"] == metrics["test/min_ade"]
    assert metrics["test/viol_curvature"] == 0.0
    assert metrics["metric_suite"] == "av2"
    for key in ("min_ade_k6", "min_fde_k6", "miss_rate_k6", "brier_min_fde_k6", "min_fde_k1"):
        assert metrics[f"test/{key}"] == metrics[f"test/{key}"], key
    # the suite's min_fde_k1 and the most probable mode's fde, summed over actors by two
    # metrics in their own order: equal to float64 rounding
    assert metrics["test/min_fde_k1"] == pytest.approx(metrics["test/fde"], rel=1e-12)
    # every split reads val/: the protocol says the test split selected the checkpoint
    assert metrics["protocol/split/test"].endswith("/val")
    assert metrics["protocol/split/train"] == metrics["protocol/split/test"]
    assert metrics["protocol/checkpoint_selected_on"] == "val"
    assert metrics["protocol/test_is_selection_split"] == 1.0
    assert metrics["protocol/test_logs_in_selection_split"] == metrics["protocol/test_logs"]
    assert metrics["protocol/modes"] == 6.0 and metrics["test/modes_below_k6"] == 0.0
    summary = (Path(cfg.paths.output_dir) / "summary.txt").read_text()
    assert "protocol/test_is_selection_split: 1" in summary


@pytest.mark.slow
def test_training_on_nuscenes_runs_end_to_end(make_config, nuscenes_root):
    cfg = make_config(
        "data=nuscenes",
        f"data.root={nuscenes_root}",
        "data.preprocess_workers=0",
        "data.batch_size=4",
        "debug=fdr",
        tiny=False,
    )
    metrics = train(cfg)
    assert metrics["test/min_ade"] == metrics["test/min_ade"]
    assert metrics["test/viol_curvature"] == 0.0
    assert (Path(cfg.paths.output_dir) / "test_scenes.png").exists()
    assert metrics["metric_suite"] == "nuscenes"
    for k in (1, 5, 10):
        for name in ("min_ade", "min_fde", "miss_rate"):
            assert metrics[f"test/{name}_k{k}"] == metrics[f"test/{name}_k{k}"], (name, k)
    assert 0.0 <= metrics["test/off_road_rate"] <= 1.0
    assert "test/brier_min_fde_k6" not in metrics


def test_the_off_road_rate_needs_a_map_with_a_drivable_area(make_config):
    cfg = make_config("metrics=nuscenes", "debug=fdr")
    with pytest.raises(ValueError, match="set metrics.off_road=false"):
        train(cfg)
    metrics = train(make_config("metrics=nuscenes", "metrics.off_road=false", "debug=fdr"))
    assert metrics["metric_suite"] == "nuscenes" and "test/off_road_rate" not in metrics


def test_nuscenes_batches_feed_ptnet(make_config, nuscenes_root):
    cfg = make_config(
        "data=nuscenes", f"data.root={nuscenes_root}", "data.preprocess_workers=0", tiny=False
    )
    _, batch = first_test_batch(cfg)
    assert batch.future.shape[1:] == (12, 2) and batch.history.shape[1:] == (5, 2)
    model_cfg = make_config("data=nuscenes", f"data.root={nuscenes_root}", tiny=False)
    net = instantiate(model_cfg.model.module).net.eval()
    with torch.no_grad():
        prediction = net(batch)
    assert prediction.trajectories.shape[2] == 12
    assert torch.isfinite(prediction.trajectories[prediction.mode_mask]).all()


def test_off_road_modes_place_the_actor_frames_on_the_map(make_config, nuscenes_root):
    cfg = make_config(
        "data=nuscenes", f"data.root={nuscenes_root}", "data.preprocess_workers=0", tiny=False
    )
    datamodule, batch = first_test_batch(cfg)
    batch = batch.select(batch.fallback == 0)  # the cars the model serves
    assert len(batch) and (batch.yaw == 0).all()  # they head east: turn their frames by 90 deg
    quarter = torch.tensor([[0.0, 1.0], [-1.0, 0.0]])  # frame x = world y, frame y = world -x
    batch = dataclasses.replace(batch, yaw=batch.yaw + math.pi / 2, future=batch.future @ quarter.T)
    scene_ids = [datamodule.scene_ids[i] for i in batch.scene.tolist()]
    area = datamodule.drivable_area()
    left = batch.future + torch.tensor([12.0, 0.0])  # 12 m north of each car: off the road
    prediction = Prediction(
        torch.stack([left, batch.future], 1),
        torch.log(torch.tensor([[0.4, 0.6]])).expand(len(batch), 2),
        torch.ones(len(batch), 2, dtype=torch.bool),
    )
    off_road, evaluated = off_road_modes(area, scene_ids, prediction, batch, modes=10)
    assert evaluated.all()
    assert off_road[:, 0].all(), "12 m north of the lane is off the road"
    assert not off_road[:, 1].any(), "the recorded futures stay on the road"
    off_road, evaluated = off_road_modes(area, scene_ids, prediction, batch, modes=1)
    assert evaluated[:, 1].all() and not evaluated[:, 0].any()  # the more probable mode only
    assert not off_road.any()


def test_the_off_road_rate_is_the_devkits_over_every_mode_the_submission_holds(
    make_config, nuscenes_root, tmp_path, monkeypatch
):
    """Twelve modes per car, the second and the two least probable 12 m north of the road:
    the submission holds the suite's K = 10 most probable, and the devkit's OffRoadRate over
    them (1 in 10) is the suite's off-road rate; over all twelve it would be 3 in 12."""
    devkit = pytest.importorskip("nuscenes.eval.prediction.metrics")
    from nuscenes.eval.prediction.data_classes import Prediction as DevkitPrediction
    from nuscenes.map_expansion.map_api import NuScenesMap
    from nuscenes.nuscenes import NuScenes
    from nuscenes.prediction import PredictHelper

    cfg = make_config(
        "data=nuscenes", f"data.root={nuscenes_root}", "data.preprocess_workers=0", tiny=False
    )
    datamodule, batch = first_test_batch(cfg)
    batch = batch.select(batch.fallback == 0)  # the moving cars
    scene_ids = [datamodule.scene_ids[i] for i in batch.scene.tolist()]
    suite = NuScenesSuite()
    off = torch.tensor([m in (1, 10, 11) for m in range(12)])
    trajectories = batch.future[:, None] + torch.where(
        off[:, None, None], 12.0, 0.0
    ) * torch.tensor([0.0, 1.0])
    probabilities = torch.arange(12, 0, -1, dtype=torch.float64) / 78.0
    prediction = Prediction(
        trajectories,
        probabilities.log().expand(len(batch), 12),
        torch.ones(len(batch), 12, dtype=torch.bool),
    )
    off_road, evaluated = off_road_modes(
        datamodule.drivable_area(), scene_ids, prediction, batch, suite.modes
    )
    ours = OffRoadRate()
    ours.update(off_road, evaluated)
    assert ours.compute()["off_road_rate"].item() == pytest.approx(0.1, abs=1e-12)

    world = from_frame(
        trajectories.double().numpy(),
        batch.origin.double().numpy()[:, None, None],
        batch.yaw.double().numpy()[:, None, None],
    )
    rows = [(a, m) for a in range(len(batch)) for m in range(12)]
    table = pa.table(
        {
            "scene_id": [scene_ids[a] for a, _ in rows],
            "track_id": [f"car-{a}" for a, _ in rows],
            "mode": [m for _, m in rows],
            "probability": [float(probabilities[m]) for _, m in rows],
            "x": [world[a, m, :, 0].tolist() for a, m in rows],
            "y": [world[a, m, :, 1].tolist() for a, m in rows],
            "category": ["scored"] * len(rows),
            "fallback": [""] * len(rows),
        }
    )
    scored = {scene: {} for scene in scene_ids}
    for a, scene in enumerate(scene_ids):
        scored[scene][f"car-{a}"] = "scored"
    path = write_nuscenes_submission(
        table, tmp_path / "nuscenes.json", scored=scored, modes=suite.modes
    )
    locations = sorted({location for _, _, location in SCENES})
    monkeypatch.setattr(
        devkit,
        "load_all_maps",
        lambda helper: {m: NuScenesMap(str(nuscenes_root), m) for m in locations},
    )
    helper = PredictHelper(NuScenes("v1.0-trainval", dataroot=str(nuscenes_root), verbose=False))
    official = devkit.OffRoadRate(helper, [devkit.RowMean()])
    submitted = [DevkitPrediction.deserialize(p) for p in json.loads(path.read_text())]
    assert {p.number_of_modes for p in submitted} == {suite.modes}
    rates = [official(None, p)[0] for p in submitted]
    assert np.mean(rates) == pytest.approx(ours.compute()["off_road_rate"].item(), abs=1e-12)
