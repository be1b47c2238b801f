"""The calibration command on the real AV2 samples and a tiny town."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.tasks import calibrate

SAMPLES = Path(
    os.environ.get(
        "PTNET_AV2_SAMPLES", Path(__file__).resolve().parents[1].parent / "shared/data/av2"
    )
)


def test_valid_runs_keep_only_long_contiguous_runs():
    valid = np.array([True] * 12 + [False] + [True] * 5 + [False] * 2 + [True] * 11)
    assert calibrate.valid_runs(valid) == [slice(0, 12), slice(20, 31)]


def test_command_prints_real_and_town_side_by_side(tmp_path, capsys):
    if not SAMPLES.is_dir():
        pytest.skip(f"AV2 sample folder {SAMPLES} is absent (set PTNET_AV2_SAMPLES)")
    pytest.importorskip("av2")
    out = tmp_path / "stats.json"
    calibrate.main(["--av2", str(SAMPLES), "--town-logs", "1", "--json", str(out)])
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


def test_town_overrides_parse_with_each_field_type():
    config = calibrate.town_config(
        ["block_size=10,60", "grid_x=3", "two_lane_probability=0.5", "num_logs=2"], 48
    )
    assert config.block_size == (10.0, 60.0)
    assert config.grid_x == 3 and isinstance(config.grid_x, int)
    assert config.two_lane_probability == 0.5
    assert config.num_logs == 2
    assert calibrate.town_config([], 5) == SyntheticTownConfig(num_logs=5)


def test_parse_value_reads_bools_optionals_and_open_tuples():
    assert calibrate.parse_value("yes", bool) is True
    assert calibrate.parse_value("False", bool) is False
    assert calibrate.parse_value("none", float | None) is None
    assert calibrate.parse_value("2.5", float | None) == 2.5
    assert calibrate.parse_value("1,2,3", tuple[int, ...]) == (1, 2, 3)
    with pytest.raises(ValueError, match="expected true or false"):
        calibrate.parse_value("maybe", bool)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("no_such_knob=1", "no field 'no_such_knob'"),
        ("grid_xx=3", "did you mean grid_x"),
        ("grid_x=3.5", r"grid_x=3.5: field grid_x \(int\): expected int"),
        ("block_size=10", "block_size=10: field block_size .*expected 2 comma-separated"),
        ("block_size=60,10", "block_size: low 60.0 > high 10.0"),
        ("grid_x", "expected KEY=VALUE"),
    ],
)
def test_bad_town_override_names_the_field(override, message):
    with pytest.raises(ValueError, match=message):
        calibrate.town_config([override], 48)


def test_command_rejects_a_bad_town_override_before_measuring(capsys):
    with pytest.raises(SystemExit) as exit_info:
        calibrate.main(["--av2", "/nonexistent", "--town", "lane_width=wide"])
    assert exit_info.value.code == 2
    assert "lane_width=wide: field lane_width (float): expected float" in capsys.readouterr().err
