"""python -m ptnet.tasks.interaction_check: the standing-car scenes and the leader-hidden comparison
of a checkpoint trained with the interaction features."""

from __future__ import annotations

import json

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import open_dict

from ptnet.data.batch import Batch
from ptnet.data.handbuilt import stopped_car_scene
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.tasks.interaction_check import run as run_check
from ptnet.tools.interaction_check import BRANCHES, PLACEMENTS, hide_leaders
from tests.conftest import CONF_DIR, TINY_DATA
from tests.test_predict import fit_briefly


def _check_config(tmp_path, checkpoint, *overrides):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(
            "interaction_check",
            [*TINY_DATA, "data.samples.interaction=true", f"ckpt_path={checkpoint}", *overrides],
        )
    with open_dict(cfg):
        cfg.paths.output_dir = str(tmp_path / "check")
        cfg.paths.cache_dir = str(tmp_path / "cache")
    (tmp_path / "check").mkdir(exist_ok=True)
    return cfg


def test_hiding_the_leader_gives_the_goal_features_and_leader_of_the_scene_without_it():
    """The car standing on the left branch, hidden: the net's goal features (of the real goal
    paths) and the leader fields the cap reads are those of the scene without the car."""
    config = SampleConfig(interaction=True)
    with_car, without_car = (
        Batch.from_tensors(
            build_samples([stopped_car_scene(car)], config, 20, 60, 0.1).tensors, slice(0, 1)
        )
        for car in ("left", None)
    )
    hidden = hide_leaders(with_car, config.leader_reach)
    real = with_car.goal_mask
    assert with_car.leader_present.any()
    assert not torch.equal(with_car.goal_features[real], without_car.goal_features[real])
    assert torch.equal(hidden.goal_features[real], without_car.goal_features[real])
    for name in ("leader_gap", "leader_speed", "leader_accel", "leader_present"):
        assert torch.equal(getattr(hidden, name), getattr(without_car, name)), name
    assert with_car.leader_present.any()  # the batch itself is left as it was


def test_the_check_reports_every_scene_and_branch_and_the_hidden_leader(make_config, tmp_path):
    checkpoint = fit_briefly(make_config, tmp_path, "data.samples.interaction=true")
    result = run_check(_check_config(tmp_path, checkpoint, "check.speeds=[4.0,8.0]"))
    rows = result["standing_car"]
    assert len(rows) == 2 * len(PLACEMENTS) * len(BRANCHES)
    assert {(r["speed"], r["car"], r["branch"]) for r in rows} == {
        (s, c or "none", b) for s in (4.0, 8.0) for c in PLACEMENTS for b in BRANCHES
    }
    assert all(r["progress"] > 0 and 0.0 <= r["stop_share"] <= 1.0 for r in rows)
    written = json.loads((tmp_path / "check" / "interaction_check.json").read_text())
    assert written["standing_car"] == rows
    assert (tmp_path / "check" / "standing_car.png").stat().st_size > 0
    hidden = result["leader_hidden"]
    assert hidden["actors"] >= 0
    if hidden["actors"]:
        assert 0.0 <= hidden["past_leader_truth"] <= 1.0
        assert hidden["abs_error_built"] >= 0.0


def test_a_checkpoint_without_the_features_is_refused_by_name(make_config, tmp_path):
    checkpoint = fit_briefly(make_config, tmp_path)
    with pytest.raises(ValueError, match="data.samples.interaction=false"):
        run_check(_check_config(tmp_path, checkpoint))


def test_a_ptnet_with_the_leader_cap_stops_short_of_the_standing_car_on_its_branch(
    make_config, tmp_path
):
    """Trained (briefly) on the town with model.leader_cap.enabled: every mode on the branch
    with the standing car stops short of it, at both speeds; the check says the cap was on."""
    checkpoint = fit_briefly(
        make_config, tmp_path, "data.samples.interaction=true", "model.leader_cap.enabled=true"
    )
    result = run_check(_check_config(tmp_path, checkpoint, "check.split=null"))
    assert result["leader_cap"] is True
    blocked = [r for r in result["standing_car"] if r["car"] == r["branch"]]
    assert len(blocked) == 2 * len(BRANCHES)
    assert all(r["stops_short"] and r["stop_share"] == 1.0 for r in blocked), blocked
    assert all(r["accel_0_2s"] < 0 for r in blocked if r["speed"] == 8.0)
