"""The calibration command on the real AV2 samples and a tiny town."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import InstantiationException
from omegaconf import DictConfig, open_dict

from ptnet.data.sources.synthetic.config import parse_value
from ptnet.tasks import calibrate
from ptnet.tools.calibration.calibrate import valid_runs
from tests.conftest import CONF_DIR

SAMPLES = Path(
    os.environ.get(
        "PTNET_AV2_SAMPLES", Path(__file__).resolve().parents[1].parent / "shared/data/av2"
    )
)


def calibrate_config(tmp_path: Path, *overrides: str) -> DictConfig:
    """``conf/calibrate.yaml`` with ``overrides``, its outputs under ``tmp_path``."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose("calibrate", overrides=list(overrides))
    with open_dict(cfg):
        cfg.paths.output_dir = str(tmp_path / "run")
    return cfg


def test_valid_runs_keep_only_long_contiguous_runs():
    valid = np.array([True] * 12 + [False] + [True] * 5 + [False] * 2 + [True] * 11)
    assert valid_runs(valid) == [slice(0, 12), slice(20, 31)]


def test_command_prints_real_and_town_side_by_side(tmp_path, capsys):
    if not SAMPLES.is_dir():
        pytest.skip(f"AV2 sample folder {SAMPLES} is absent (set PTNET_AV2_SAMPLES)")
    pytest.importorskip("av2")
    out = tmp_path / "stats.json"
    calibrate.run(
        calibrate_config(tmp_path, f"av2={SAMPLES}", "data.source.config.num_logs=1", f"json={out}")
    )
    table = capsys.readouterr().out
    assert "| offset straight (+left) |" in table
    numbers = json.loads(out.read_text())
    # Both sensor logs and the motion scenario give moving vehicles matched to lanes.
    assert numbers["real"]["offset straight (+left)"]["count"] > 1000
    assert numbers["real"]["km driven"]["count"] > 30
    assert numbers["town"]["offset left (+left)"]["mean"] > 0.2
    assert numbers["town"]["offset right (+left)"]["mean"] < -0.1
    assert "| stopped vehicles | real sensor | real motion | town |" in table
    stopped = numbers["stopped"]
    # The sensor logs: 93 vehicles seen >= 5 s, 49 of them stand throughout, 8 in a lane.
    in_lane = stopped["real sensor"]["of them in a lane (<= 1.5 m)"]
    assert (in_lane["hits"], in_lane["total"]) == (8, 49)
    assert stopped["real sensor"]["stationary (< 0.5 m/s, >= 5 s seen)"]["total"] == 93
    assert stopped["town"]["of them in a lane (<= 1.5 m)"]["hits"] == 0
    assert stopped["real motion"]["leader moving again within 3 s"]["leaders"] > 0


def test_parse_value_reads_bools_optionals_and_open_tuples():
    assert parse_value("yes", bool) is True
    assert parse_value("False", bool) is False
    assert parse_value("none", float | None) is None
    assert parse_value("2.5", float | None) == 2.5
    assert parse_value("1,2,3", tuple[int, ...]) == (1, 2, 3)
    with pytest.raises(ValueError, match="expected true or false"):
        parse_value("maybe", bool)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("lane_width=wide", "lane_width: expected float, got 'wide'"),
        ("grid_x=3.5", "grid_x: expected int, got 3.5"),
        ("block_size=[60,10]", "block_size: low 60.0 > high 10.0"),
        ("halt_probability=1.5", r"halt_probability must be in \[0, 1\]"),
    ],
)
def test_a_bad_town_field_is_refused_by_name_before_measuring(tmp_path, override, message):
    cfg = calibrate_config(tmp_path, "av2=/nonexistent", f"++data.source.config.{override}")
    with pytest.raises(InstantiationException, match=message):
        calibrate.run(cfg)
