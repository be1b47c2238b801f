"""Reliability: non-finite losses and gradients stop training, bad config values stop a run at
start, runs are deterministic, a killed run resumes, and DDP gives the single-process metrics."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from hydra.utils import instantiate

from ptnet.config_checks import check_fused_clipping
from ptnet.data.datamodule import EpochSeededBatchSampler
from ptnet.tasks.train import run as train
from tests.conftest import CONF_DIR, TINY_DATA

ROOT = Path(__file__).resolve().parents[1]


def tiny_run_args(tmp_path: Path, name: str, *overrides: str) -> list[str]:
    return [
        *TINY_DATA,
        "logger=csv",
        f"paths.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={tmp_path / name}",
        *overrides,
    ]


def train_subprocess(tmp_path: Path, name: str, *overrides: str) -> subprocess.Popen:
    env = os.environ | {"OMP_NUM_THREADS": "1", "WANDB_MODE": "offline"}
    return subprocess.Popen(
        [sys.executable, "train.py", *tiny_run_args(tmp_path, name, *overrides)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def finish(process: subprocess.Popen, timeout: float = 300) -> str:
    output, _ = process.communicate(timeout=timeout)
    assert process.returncode == 0, output[-3000:]
    return output


def metrics_of(tmp_path: Path, name: str) -> dict[str, float]:
    """The run's test metrics, without the suite's name (the town's is always ``av2``) and the
    ``protocol/`` record (its strings say where the splits come from, not what was scored)."""
    written = json.loads((tmp_path / name / "test_metrics.json").read_text())
    assert written.pop("metric_suite") == "av2"
    return {k: v for k, v in written.items() if not k.startswith("protocol/")}


# -- numerical safety ---------------------------------------------------------------------------


def fit_with(make_config, tmp_path, break_net) -> Path:
    """Fit a tiny PTNet whose net is broken by ``break_net(net)``; returns the checkpoint dir."""
    cfg = make_config("trainer.max_epochs=2", "logger=csv")
    datamodule = instantiate(cfg.data)
    module = instantiate(cfg.model.module)
    break_net(module.net)
    callbacks = [instantiate(cfg.callbacks.model_checkpoint)]
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=False)
    with pytest.raises(FloatingPointError) as error:
        trainer.fit(module, datamodule=datamodule)
    return error.value, Path(cfg.callbacks.model_checkpoint.dirpath)


def assert_checkpoints_finite(directory: Path) -> None:
    for path in directory.glob("*.ckpt"):
        state = torch.load(path, weights_only=False)["state_dict"]
        assert all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point())


def test_a_non_finite_loss_stops_training_naming_the_batch(make_config, tmp_path):
    def nan_on_batch_3(net):
        forward, calls = net.forward, []

        def broken(batch, **kwargs):
            calls.append(1)
            prediction = forward(batch, **kwargs)
            if len(calls) == 4:
                prediction.log_probs = prediction.log_probs * math.nan
            return prediction

        net.forward = broken

    error, checkpoints = fit_with(make_config, tmp_path, nan_on_batch_3)
    assert "non-finite training loss nan at epoch 0, training batch 3" in str(error)
    assert_checkpoints_finite(checkpoints)


def test_a_non_finite_gradient_stops_training_naming_the_parameter(make_config, tmp_path):
    def nan_gradient(net):
        weight = net.head.mlp[-1].weight
        weight.register_hook(lambda grad: grad * math.nan)

    error, checkpoints = fit_with(make_config, tmp_path, nan_gradient)
    message = str(error)
    assert "non-finite gradient at epoch 0, training batch 0" in message
    assert "in 1 parameter(s): head.mlp." in message
    assert_checkpoints_finite(checkpoints)


# -- bad config ---------------------------------------------------------------------------------


DECODER = "model.module.net.decoder"
"""Where the net reaches ``model.decoder`` (``${model.decoder}``): the full key Hydra reports."""


@pytest.mark.parametrize(
    "override, message, full_key",
    [
        ("model.temporal_modes=0", "temporal_modes must be >= 1, got 0", "model.module.net.head"),
        ("data.train_fraction=1.5", "train_fraction must be in (0, 1], got 1.5", "data"),
        ("data.train_fraction=0", "train_fraction must be in (0, 1], got 0", "data"),
        (
            "model.decoder.lookahead=0",
            "model.decoder.lookahead must be a finite distance > 0 m, got 0",
            DECODER,
        ),
        (
            "model.decoder.lookahead=-5",
            "model.decoder.lookahead must be a finite distance > 0 m, got -5",
            DECODER,
        ),
        (
            "model.decoder.min_lookahead=12",
            "need 0 < model.decoder.min_lookahead <= model.decoder.lookahead",
            DECODER,
        ),
        ("model.decoder.min_lookahead=null", "lookahead_time and min_lookahead go", DECODER),
    ],
)
def test_bad_config_values_stop_the_run_at_start_naming_key_and_range(override, message, full_key):
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="train", overrides=[override])
    with pytest.raises(Exception) as error:
        instantiate(cfg.data)
        instantiate(cfg.model.module)
    assert message in str(error.value)
    assert f"full_key: {full_key}" in str(error.value)


@pytest.mark.parametrize(
    ("fused", "precision", "clip", "refused"),
    [
        (True, "16-mixed", 1.0, True),
        (True, "32-true", 1.0, False),
        (True, "bf16-mixed", 1.0, False),
        (True, "16-true", 1.0, False),
        (True, "16-mixed", 0.0, False),
        (False, "16-mixed", 1.0, False),
    ],
)
def test_a_fused_optimizer_with_float16_clipping_is_refused_naming_the_settings(
    make_config, fused, precision, clip, refused
):
    cfg = make_config(f"model.module.optimizer.fused={fused}")
    optimizer = instantiate(cfg.model.module.optimizer)(params=[torch.nn.Parameter(torch.ones(2))])
    assert optimizer.defaults["fused"] is fused
    if not refused:
        check_fused_clipping(optimizer.defaults["fused"], precision, clip)
        return
    with pytest.raises(ValueError) as error:
        check_fused_clipping(optimizer.defaults["fused"], precision, clip)
    for setting in (
        "model.module.optimizer.fused=true",
        "trainer.precision=16-mixed",
        "trainer.gradient_clip_val=1.0",
    ):
        assert setting in str(error.value)


@pytest.mark.parametrize("group, name", [("model", "ptnett"), ("data", "argoverse")])
def test_unknown_model_or_data_names_list_the_options(group, name):
    with (
        initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"),
        pytest.raises(HydraException) as error,
    ):
        compose(config_name="train", overrides=[f"{group}={name}"])
    message = str(error.value)
    assert f"Could not find '{group}/{name}'" in message
    assert "ptnet" in message if group == "model" else "av2" in message


# -- batches, determinism, resume, DDP ----------------------------------------------------------


def test_training_batches_depend_only_on_seed_and_epoch_and_shard_over_ranks():
    batches = EpochSeededBatchSampler(10, 3, shuffle=True, seed=4)
    batches.set_epoch(2)
    first = list(batches)
    again = EpochSeededBatchSampler(10, 3, shuffle=True, seed=4)
    again.set_epoch(2)
    assert list(again) == first and sorted(sum(first, [])) == list(range(10))
    again.set_epoch(3)
    assert list(again) != first
    ranks = [EpochSeededBatchSampler(11, 4, shuffle=False, rank=r, world=2) for r in (0, 1)]
    assert [sum(list(r), []) for r in ranks] == [list(range(0, 11, 2)), list(range(1, 11, 2))]
    train_ranks = [EpochSeededBatchSampler(11, 4, shuffle=True, rank=r, world=2) for r in (0, 1)]
    assert [len(sum(list(r), [])) for r in train_ranks] == [5, 5]


@pytest.mark.slow
def test_the_same_seed_and_config_give_identical_test_metrics(make_config, tmp_path):
    runs = []
    for name in ("a", "b"):
        cfg = make_config("trainer.max_epochs=2", "logger=csv")
        cfg.paths.output_dir = str(tmp_path / name)
        cfg.callbacks.model_checkpoint.dirpath = str(tmp_path / name / "checkpoints")
        runs.append(train(cfg))
    assert runs[0] == runs[1]


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_last_checkpoint_with_identical_metrics(tmp_path):
    epochs = "trainer.max_epochs=4"
    finish(train_subprocess(tmp_path, "whole", epochs))
    killed = train_subprocess(tmp_path, "killed", epochs)
    last = tmp_path / "killed" / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 240
    while not last.exists() and killed.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert last.exists(), "no epoch-end checkpoint appeared"
    time.sleep(0.3)  # into the next epoch
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    assert killed.returncode == -signal.SIGKILL
    assert not (tmp_path / "killed" / "test_metrics.json").exists()
    resumed = finish(train_subprocess(tmp_path, "killed", epochs, "ckpt_path=last"))
    assert "Restored all states from the checkpoint" in resumed
    assert metrics_of(tmp_path, "killed") == metrics_of(tmp_path, "whole")


@pytest.mark.slow
def test_ddp_trains_on_two_cpu_processes_and_tests_as_one_process_does(tmp_path):
    """PTNet trains on 2 CPU ranks; the test metrics gathered over the 2 ranks equal those of a
    single process testing the same checkpoint."""
    output = finish(
        train_subprocess(
            tmp_path, "ddp", "trainer=ddp", "trainer.max_epochs=1", "+trainer.limit_train_batches=3"
        )
    )
    assert "MEMBER: 2/2" in output
    (best,) = (tmp_path / "ddp" / "checkpoints").glob("epoch*.ckpt")
    finish(train_subprocess(tmp_path, "single", "fit=false", f"ckpt_path={best}"))
    single, ddp = metrics_of(tmp_path, "single"), metrics_of(tmp_path, "ddp")
    assert single.keys() == ddp.keys()
    assert all(math.isfinite(value) for value in ddp.values())
    for key, value in single.items():
        assert ddp[key] == pytest.approx(value, rel=1e-4, abs=1e-5), key
