"""Learning curves per manoeuvre class (ptnet.tasks.class_curves) on a sweep of briefly trained
runs."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from ptnet.tasks.class_curves import run
from ptnet.tools.class_curves import best_checkpoint, class_curves, markdown
from ptnet.tools.diagnosis.manoeuvres import MANOEUVRES
from tests.test_predict import fit_briefly


def fake_run(sweep: Path, name: str, cfg, checkpoint: Path, seed: int) -> Path:
    """A finished sweep run: its Hydra config, a best checkpoint and test_metrics.json."""
    run = sweep / name
    (run / ".hydra").mkdir(parents=True)
    (run / "checkpoints").mkdir()
    cfg = cfg.copy()
    cfg.seed = seed
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    shutil.copy(checkpoint, run / "checkpoints" / "epoch000.ckpt")
    shutil.copy(checkpoint, run / "checkpoints" / "last.ckpt")
    (run / "test_metrics.json").write_text(json.dumps({"test/ade": 1.0}))
    return run


def test_class_curves_of_a_sweep(make_config, tmp_path):
    checkpoint = fit_briefly(make_config, tmp_path)
    cfg = make_config("debug=fdr", "logger=csv")
    sweep = tmp_path / "sweep"
    for seed in (0, 1):
        fake_run(sweep, f"seed={seed}", cfg, checkpoint, seed)
    curves = class_curves(sweep)
    (variant,) = curves
    cells = curves[variant][str(float(cfg.data.train_fraction))]
    assert list(cells) == list(MANOEUVRES)
    samples = instantiate(cfg.data).split_samples("test")
    assert sum(cell["actors"][0] for cell in cells.values()) == int(
        samples.tensors["has_future"].sum()
    )
    for cell in cells.values():
        assert len(cell["min_ade"]) == 2
        if cell["actors"][0]:
            assert cell["min_ade"][0] <= cell["ade"][0] + 1e-9
            assert cell["min_ade"][0] == cell["min_ade"][1]  # the same checkpoint twice
        else:
            assert math.isnan(cell["min_ade"][0])
    table = markdown(curves)
    assert all(name in table for name in MANOEUVRES)
    run(OmegaConf.create({"sweep_dir": str(sweep), "ratio": ["a", "b"], "threads": 1}))
    assert (sweep / "report" / "class_curves.md").read_text() == table


def test_a_run_without_its_best_checkpoint_is_named(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="expected one best checkpoint"):
        best_checkpoint(tmp_path)


def test_an_empty_sweep_stops_with_a_message(tmp_path):
    with pytest.raises(FileNotFoundError, match="no finished run"):
        run(OmegaConf.create({"sweep_dir": str(tmp_path), "ratio": ["a", "b"], "threads": 1}))
