"""python -m ptnet.tasks.traffic_split: checkpoints' ADE on the same actors by the traffic
around them (ptnet.tools.traffic_split)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import open_dict

from ptnet.data.samples.store import SampleSet
from ptnet.data.samples.summary import PreprocessSummary
from ptnet.tasks.traffic_split import run
from ptnet.tools.traffic_split import GROUPS, group_rows, shared_samples, traffic_groups
from tests.conftest import CONF_DIR, TINY_DATA
from tests.test_predict import fit_briefly

HISTORY = 21


def scene_samples(neighbours: list[list[tuple[float, float, bool]]]) -> SampleSet:
    """Samples whose scene context holds, per sample, neighbours at ``(x, y)`` (actor frame,
    metres) at the current step, observed then or only earlier (``observed``)."""
    count = max(1, max(len(n) for n in neighbours))
    positions = torch.zeros(len(neighbours), count, HISTORY, 5)
    valid = torch.zeros(len(neighbours), count, HISTORY, dtype=torch.bool)
    for i, sample in enumerate(neighbours):
        for j, (x, y, observed) in enumerate(sample):
            positions[i, j, :, 0], positions[i, j, :, 1] = x, y
            valid[i, j, :-1] = True
            valid[i, j, -1] = observed
    tensors = {"history": torch.zeros(len(neighbours), HISTORY, 2)}
    tensors |= {"neighbours": positions, "neighbour_valid": valid}
    return SampleSet(tensors, [], [], [], PreprocessSummary(), [])


def test_groups_count_the_actors_observed_now_near_and_one_ahead_in_the_lane():
    samples = scene_samples(
        [
            [],
            [(10.0, 0.5, True)],  # near, and ahead in the lane
            [(5.0, 4.0, True), (-5.0, 0.0, True), (20.0, -1.0, True), (10.0, 0.0, False)],
            [(35.0, 0.0, True), (12.0, 3.0, True)],  # ahead beyond the radius; one beside
        ]
    )
    groups = traffic_groups(samples, radius=30.0, ahead_reach=40.0, ahead_lateral=2.5)
    assert set(groups) == set(GROUPS)
    assert groups["alone"].tolist() == [True, False, False, False]
    assert groups["1-2 near"].tolist() == [False, True, False, True]
    assert groups["3+ near"].tolist() == [False, False, True, False]
    assert groups["leader"].tolist() == [False, True, True, True]
    assert (groups["leader"] ^ groups["no leader"]).all() and groups["all"].all()
    far = traffic_groups(samples, radius=30.0, ahead_reach=30.0, ahead_lateral=2.5)
    assert far["leader"].tolist() == [False, True, True, False]


def test_rows_hold_each_checkpoints_mean_and_its_ratio_to_the_first():
    groups = {name: np.zeros(4, bool) for name in GROUPS}
    groups["all"][:] = True
    groups["alone"][:2] = True
    errors = {"a": np.array([1.0, 2.0, 3.0, 9.0]), "b": np.array([0.5, 1.0, 3.0, 9.0])}
    served = np.array([True, True, True, False])
    rows = group_rows(errors, groups, served)
    assert list(rows) == list(GROUPS)
    assert rows["all"]["actors"] == 3 and rows["all"]["ade"] == {"a": 2.0, "b": 1.5}
    assert rows["alone"]["ratio"]["b"] == pytest.approx(0.5) and rows["alone"]["share"] == 2 / 3
    assert rows["leader"]["actors"] == 0 and rows["leader"]["ade"]["a"] is None


def test_checkpoints_on_other_samples_are_refused_naming_the_setting():
    scene_on = {"enabled": True, "agent_radius": 40.0}
    base = {"samples": {"match_heading": 0.6, "scene": {"enabled": False}}, "dt": 0.1}
    other = {"samples": {"match_heading": 0.6, "scene": scene_on}, "dt": 0.1}
    shared = shared_samples([base, other], ["graph.ckpt", "scene.ckpt"])
    assert shared["scene"] == scene_on and shared["match_heading"] == 0.6
    older = {"samples": {"match_heading": 0.6}, "dt": 0.1}  # written before the scene context
    assert shared_samples([older], ["older.ckpt"])["scene"] == {"enabled": True}
    changed = {"samples": {"match_heading": 0.5, "scene": scene_on}, "dt": 0.1}
    with pytest.raises(ValueError, match=r"changed.ckpt .*data.samples.match_heading"):
        shared_samples([base, changed], ["graph.ckpt", "changed.ckpt"])


def _config(tmp_path, *overrides: str):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose("traffic_split", [*TINY_DATA, *overrides])
    with open_dict(cfg):
        cfg.paths.output_dir = str(tmp_path / "traffic")
        cfg.paths.cache_dir = str(tmp_path / "cache")
    return cfg


def test_the_command_compares_a_graph_and_a_scene_checkpoint_on_the_same_actors(
    make_config, tmp_path
):
    graph = fit_briefly(make_config, tmp_path / "graph")
    scene = fit_briefly(make_config, tmp_path / "scene", "model/encoder=scene")
    result = run(_config(tmp_path, f"ckpt_paths=[{graph},{scene}]"))
    rows = result["rows"]
    assert list(rows) == list(GROUPS) and rows["all"]["actors"] > 0
    assert rows["all"]["ratio"][str(graph)] == pytest.approx(1.0)
    assert (
        rows["alone"]["actors"] + rows["1-2 near"]["actors"] + rows["3+ near"]["actors"]
        == (rows["all"]["actors"])
    )
    assert rows["leader"]["actors"] + rows["no leader"]["actors"] == rows["all"]["actors"]
    assert all(value > 0 for value in rows["all"]["ade"].values())
    written = json.loads((tmp_path / "traffic" / "traffic_split.json").read_text())
    assert written["rows"] == json.loads(json.dumps(rows))


@pytest.mark.parametrize(
    "override, message",
    [
        ("radius=0", "radius must be > 0 m"),
        ("ahead_reach=far", "ahead_reach must be > 0 m, got 'far'"),
        ("ckpt_paths=[]", "ckpt_paths must be a non-empty"),
    ],
)
def test_a_bad_setting_is_refused_naming_it(tmp_path, override, message):
    cfg = _config(tmp_path, "ckpt_paths=[none.ckpt]", override)
    with pytest.raises(ValueError, match=message):
        run(cfg)


def test_a_missing_checkpoint_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(Path("none.ckpt"))):
        run(_config(tmp_path, "ckpt_paths=[none.ckpt]"))
