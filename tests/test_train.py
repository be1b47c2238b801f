import json
from pathlib import Path

import pytest
import torch
from hydra.utils import instantiate

from ptnet.tasks.train import run as train

CONF = Path(__file__).resolve().parents[1] / "conf"
REQUIRED_KEYS = [
    "test/ade",
    "test/fde",
    "test/ate",
    "test/cte",
    "test/min_ade",
    "test/min_fde",
    "test/viol_curvature",
    "test/viol_lateral_speed",
    "test/viol_centripetal_accel",
    "test/viol_traversal_accel_min",
    "test/viol_traversal_accel_max",
    "gt/viol_curvature",
    "gt/viol_lateral_speed",
    "gt/viol_centripetal_accel",
    "gt/viol_traversal_accel_min",
    "gt/viol_traversal_accel_max",
    "test/ate_1s",
    "test/cte_6s",
    "test/de_3s",
    "test/best_ate_6s",
    "test/goal_accuracy",
    "test/oracle_goal_ade",
    "test/oracle_goal_fde",
    "test/jerk",
    "test/jerk_over_limit",
    "gt/jerk",
    "gt/jerk_over_limit",
]
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
MODELS = sorted(p.stem for p in (CONF / "model").glob("*.yaml"))


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_fast_dev_run_writes_complete_test_metrics(make_config, model):
    cfg = make_config(f"model={model}", "debug=fdr")
    metrics = train(cfg)
    written = json.loads((Path(cfg.paths.output_dir) / "test_metrics.json").read_text())
    assert written == metrics
    missing = [k for k in REQUIRED_KEYS if k not in metrics]
    assert not missing, f"missing keys: {missing}"
    assert metrics.pop("metric_suite") == "av2"
    protocol = {k: metrics.pop(k) for k in list(metrics) if k.startswith("protocol/")}
    assert all(v == v for v in metrics.values()), "NaN in test metrics"
    assert (Path(cfg.paths.output_dir) / "test_scenes.png").exists()
    assert protocol["protocol/split/test"].startswith("seeded log split")
    assert protocol["protocol/test_is_selection_split"] == 0.0
    assert (protocol["protocol/history_steps"], protocol["protocol/future_steps"]) == (20, 60)
    assert protocol["protocol/modes"] == 6.0 and protocol["protocol/top_k"] == "1,6"
    assert metrics["test/modes_below_k6"] == 0.0
    summary = (Path(cfg.paths.output_dir) / "summary.txt").read_text()
    assert "protocol/population: moving" in summary


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_config_composes_and_instantiates(make_config, experiment):
    cfg = make_config(f"experiment={experiment}", tiny=False)
    module = instantiate(cfg.model.module)
    assert module.hparams.future_steps == cfg.data.future_steps
    datamodule = instantiate(cfg.data)
    assert datamodule.future_steps == cfg.data.future_steps


@pytest.mark.slow
def test_second_run_reuses_the_cache(make_config, caplog):
    cfg = make_config("model=cv", "debug=fdr")
    train(cfg)
    caplog.clear()
    with caplog.at_level("INFO"):
        train(cfg)
    assert "sample cache:" in caplog.text and "building" not in caplog.text


@pytest.mark.slow
@pytest.mark.parametrize(
    "suite, monitor",
    [("av2", "brier_min_fde_k6"), ("nuscenes", "min_ade_k1"), ("av2", "min_ade_k6")],
)
def test_checkpoints_are_selected_on_the_suites_monitor_key(make_config, suite, monitor):
    cfg = make_config(
        f"metrics={suite}",
        f"metrics.monitor={monitor}",
        "trainer.max_epochs=2",
        *(["metrics.off_road=false"] if suite == "nuscenes" else []),
    )
    metrics = train(cfg)
    assert metrics["metric_suite"] == suite
    best = torch.load(Path(cfg.paths.output_dir) / "checkpoints" / "last.ckpt", weights_only=False)[
        "callbacks"
    ]
    (state,) = [v for k, v in best.items() if k.startswith("ModelCheckpoint")]
    assert state["monitor"] == f"val/{monitor}"
    assert torch.isfinite(state["best_model_score"])
    assert Path(state["best_model_path"]).exists()


def test_a_run_resumed_in_its_run_dir_continues_the_same_wandb_run(make_config, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    limits = [
        f"+trainer.limit_{stage}_batches={n}"
        for stage, n in (("train", 2), ("val", 1), ("test", 1))
    ]
    cfg = make_config("trainer.max_epochs=1", *limits)
    train(cfg)
    out = Path(cfg.paths.output_dir)
    run_id = (out / "wandb_id.txt").read_text().strip()
    train(make_config("trainer.max_epochs=2", *limits, "ckpt_path=last"))
    runs = sorted(p.name for p in (out / "wandb").glob("offline-run-*"))
    assert len(runs) == 2 and all(name.endswith(f"-{run_id}") for name in runs)
    assert torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)["epoch"] == 2
