"""The calibration command on the real AV2 samples and a tiny town."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from ptnet import calibrate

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
