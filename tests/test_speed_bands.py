"""Test metrics by current speed (ptnet.metrics.speed_bands): the bands, their keys against the
overall ones, and bad band edges."""

from __future__ import annotations

import math

import pytest
import torch

from ptnet.metrics.accumulators import TrajectoryErrorMetrics
from ptnet.metrics.leaderboards import Av2Suite
from ptnet.metrics.speed_bands import SpeedBandMetrics, band_names, check_edges
from ptnet.tasks.train import run as train

F64 = torch.float64
DT, STEPS = 0.1, 4


def test_band_names_and_edges():
    assert band_names((0.5, 3.0, 6.0, 20.0)) == ["0-0.5", "0.5-3", "3-6", "6-20", "20-inf"]
    assert band_names(()) == ["0-inf"]
    assert check_edges([1, 2.5]) == (1.0, 2.5)
    for bad in ([3.0, 1.0], [0.0, 2.0], [1.0, math.inf], [1.0, 1.0], ["fast"], 5):
        with pytest.raises(ValueError, match="module.speed_bands"):
            check_edges(bad)


def test_bands_split_actors_at_the_edges_lower_edge_included():
    metric = SpeedBandMetrics((0.5, 3.0), DT, STEPS, Av2Suite())
    speed = torch.tensor([0.0, 0.5, 2.9, 3.0, 30.0], dtype=F64)
    rows = {band: mask.nonzero()[:, 0].tolist() for band, mask in metric.bands(speed)}
    assert rows == {0: [0], 1: [1, 2], 2: [3, 4]}


def random_predictions(actors: int, modes: int = 6, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    gt = torch.randn(actors, STEPS, 2, generator=generator, dtype=F64).cumsum(1)
    noise = torch.randn(actors, modes, STEPS, 2, generator=generator, dtype=F64)
    trajectories = gt[:, None] + noise
    log_probs = torch.randn(actors, modes, generator=generator, dtype=F64).log_softmax(-1)
    mask = torch.ones(actors, modes, dtype=torch.bool)
    start = (torch.zeros(actors, 2, dtype=F64), torch.zeros(actors, dtype=F64))
    return trajectories, log_probs, mask, gt, *start


def test_band_means_weighted_by_their_actors_give_the_overall_means():
    inputs = random_predictions(40)
    speed = torch.linspace(0.0, 25.0, 40, dtype=F64)
    bands = SpeedBandMetrics((0.5, 3.0, 6.0, 20.0), DT, STEPS, Av2Suite())
    overall = TrajectoryErrorMetrics(DT, STEPS, Av2Suite())
    overall.update(*inputs)
    for band, rows in bands.bands(speed):
        bands.errors[band].update(*(tensor[rows] for tensor in inputs))
    values = bands.compute()
    counts = {name: values[f"{name}/actors"].item() for name in bands.names}
    assert sum(counts.values()) == 40 and min(counts.values()) > 0
    expected = overall.compute()
    for key in ("ade", "fde", "ate", "cte", "min_fde_k6", "brier_min_fde_k6", "miss_rate_k6"):
        weighted = sum(values[f"{name}/{key}"].item() * counts[name] for name in bands.names)
        assert weighted / 40 == pytest.approx(expected[key].item(), rel=1e-12)
    assert "0-0.5/min_ade_k1" not in values  # the suite's keys at its largest k only
    bands.reset()
    assert all(bands.compute()[f"{name}/actors"].item() == 0 for name in bands.names)
    assert set(bands.compute()) == {f"{name}/actors" for name in bands.names}


@pytest.mark.slow
def test_a_test_run_writes_the_speed_bands_and_they_add_up(make_config):
    metrics = train(make_config("trainer.max_epochs=1", "logger=csv"))
    names = band_names((0.5, 3.0, 6.0, 20.0))
    counts = {name: metrics[f"test/by_speed/{name}/actors"] for name in names}
    actors = sum(counts.values())
    assert actors > 0
    for key in ("ade", "brier_min_fde_k6"):
        weighted = sum(
            metrics[f"test/by_speed/{name}/{key}"] * count
            for name, count in counts.items()
            if count
        )
        assert weighted / actors == pytest.approx(metrics[f"test/{key}"], rel=1e-5)
    assert any(key.endswith("/oracle_goal_ade") for key in metrics)
