"""The benchmark suites against the official code: ``av2``'s metric functions and
``nuscenes-devkit``'s metric classes, on the same float64 arrays, to 1e-9.

The arrays hold the cases where definitions part: tied probabilities, tied final errors with
different averages, errors of exactly 2 m (dyadic coordinates, so the arithmetic is exact),
stationary futures, actors with one valid mode and masked modes (which hold the highest
log-probability, so a metric that ranked them would differ). The official code gets each actor's
valid modes only. Where probabilities tie, the official code needs an order: it gets the top k
chosen by our documented rule (av2's submissions are already ranked by the submitter) or, for
the devkit, strictly decreasing scores in that order, since its ``argsort`` is not stable with
AVX-512 NumPy builds (ties come back in no fixed order). Actors without ties get their raw
probabilities.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ptnet.metrics.accumulators import OffRoadRate, TrajectoryErrorMetrics
from ptnet.metrics.leaderboards import Av2Suite, NuScenesSuite
from ptnet.metrics.trajectory import rank_modes

TOLERANCE = 1e-9
ACTORS = 600
MODES = 10


def benchmark_arrays(steps: int, seed: int) -> dict[str, np.ndarray]:
    """Random predictions with every edge case (see the module docstring), float64."""
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.normal(0.0, 1.0, (ACTORS, steps, 2)) + [1.0, 0.0], axis=1)
    pred = gt[:, None] + rng.normal(0.0, 1.5, (ACTORS, MODES, steps, 2)).cumsum(2) / 3
    exact = np.arange(ACTORS) % 5 == 0  # dyadic coordinates: errors of exactly 2 m
    gt[exact] = np.round(gt[exact] * 4) / 4
    pred[exact] = np.round(pred[exact] * 4) / 4
    pred[exact, 0] = gt[exact] + [0.0, 2.0]  # DE 2 m at every step
    pred[exact, 1] = gt[exact] + [-1.0, 0.0]
    pred[exact, 1, steps // 2] = gt[exact, steps // 2] + [2.0, 0.0]  # largest DE exactly 2 m
    stationary = np.arange(ACTORS) % 7 == 1
    gt[stationary] = 0.0
    pred[stationary, 2] = 0.0
    equal_final = np.arange(ACTORS) % 3 == 2  # equal FDE, different ADE
    pred[equal_final, 4, -1] = pred[equal_final, 3, -1]
    logits = rng.normal(0.0, 1.0, (ACTORS, MODES))
    tied = np.arange(ACTORS) % 2 == 0
    logits[tied] = rng.integers(0, 3, (int(tied.sum()), MODES))
    mode_mask = rng.random((ACTORS, MODES)) < 0.7
    mode_mask[np.arange(ACTORS) % 11 == 3] = False  # one valid mode
    mode_mask[:, 0] |= ~mode_mask.any(1)
    mode_mask[np.arange(ACTORS) % 13 == 4] = True  # all ten
    logits = np.where(mode_mask, logits, -np.inf)
    log_probs = np.minimum(logits - np.log(np.exp(logits).sum(1, keepdims=True)), 0.0)
    log_probs[~mode_mask] = 5.0  # invalid modes look most probable
    return {"pred": pred, "gt": gt, "log_probs": log_probs, "mode_mask": mode_mask}


def ranked_valid_modes(log_probs: np.ndarray, mode_mask: np.ndarray) -> list[int]:
    """The documented rule, written out: descending probability, lower index first."""
    valid = np.flatnonzero(mode_mask)
    return sorted(valid.tolist(), key=lambda m: (-log_probs[m], m))


def suite_values(suite, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-actor values of ``suite``, and its means through the metric object."""
    pred, gt = (torch.from_numpy(arrays[k]) for k in ("pred", "gt"))
    log_probs, mode_mask = (
        torch.from_numpy(arrays["log_probs"]),
        torch.from_numpy(arrays["mode_mask"]),
    )
    de = torch.linalg.vector_norm(pred - gt[:, None], dim=-1)
    order = rank_modes(log_probs, mode_mask)
    per_actor = {k: v.numpy() for k, v in suite.values(de, log_probs, mode_mask, order).items()}
    metric = TrajectoryErrorMetrics(0.1, gt.shape[1], suite)
    zeros = torch.zeros(len(gt), dtype=torch.float64)
    metric.update(pred, log_probs, mode_mask, gt, torch.zeros(len(gt), 2).double(), zeros)
    means = {k: v.item() for k, v in metric.compute().items()}
    return per_actor, means


def assert_equal_to_official(ours, means, official: dict[str, list[float]]) -> None:
    for key, values in official.items():
        np.testing.assert_allclose(ours[key], values, atol=TOLERANCE, rtol=0, err_msg=key)
        assert abs(means[key] - float(np.mean(values))) <= TOLERANCE, key


# -- Argoverse 2 --------------------------------------------------------------------------------


def av2_official(arrays: dict[str, np.ndarray], top_k: tuple[int, ...]) -> dict:
    """The leaderboard's selection over ``av2``'s own per-mode functions."""
    metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")
    official = {f"{n}_k{k}": [] for k in top_k for n in ("min_ade", "min_fde", "miss_rate")}
    official |= {f"brier_min_fde_k{k}": [] for k in top_k}
    for b in range(ACTORS):
        ranked = ranked_valid_modes(arrays["log_probs"][b], arrays["mode_mask"][b])
        for k in top_k:
            top = ranked[:k]
            forecasts, gt = arrays["pred"][b, top], arrays["gt"][b]
            probabilities = np.exp(arrays["log_probs"][b, top])
            fde = metrics.compute_fde(forecasts, gt)
            best = int(np.argmin(fde))
            official[f"min_fde_k{k}"].append(fde[best])
            official[f"min_ade_k{k}"].append(metrics.compute_ade(forecasts, gt)[best])
            missed = metrics.compute_is_missed_prediction(forecasts, gt, 2.0)[best]
            official[f"miss_rate_k{k}"].append(float(missed))
            brier = metrics.compute_brier_fde(forecasts, gt, probabilities, normalize=True)
            official[f"brier_min_fde_k{k}"].append(brier[best])
    return official


@pytest.mark.parametrize("seed", [0, 1])
def test_av2_suite_equals_the_official_av2_functions(seed):
    arrays = benchmark_arrays(steps=60, seed=seed)
    suite = Av2Suite(top_k=(1, 2, 6, 10))
    ours, means = suite_values(suite, arrays)
    assert_equal_to_official(ours, means, av2_official(arrays, suite.top_k))


def test_av2_min_ade_is_the_ade_of_the_min_fde_mode_not_the_lowest_ade():
    arrays = benchmark_arrays(steps=60, seed=0)
    ours, _ = suite_values(Av2Suite(), arrays)
    lowest, _ = suite_values(NuScenesSuite(top_k=(6,), monitor="min_ade_k6"), arrays)
    gap = ours["min_ade_k6"] - lowest["min_ade_k6"]
    assert gap.min() >= 0.0 and gap.mean() > 0.05, "the definitions would not differ here"
    np.testing.assert_array_equal(ours["min_fde_k6"], lowest["min_fde_k6"])


# -- nuScenes -----------------------------------------------------------------------------------


def nuscenes_official(arrays: dict[str, np.ndarray], top_k: tuple[int, ...]) -> dict:
    """The devkit's MinADEK, MinFDEK and MissRateTopK on each actor's valid modes."""
    devkit = pytest.importorskip("nuscenes.eval.prediction.metrics")
    from nuscenes.eval.prediction.data_classes import Prediction

    classes = {
        "min_ade": devkit.MinADEK(list(top_k), [devkit.RowMean()]),
        "min_fde": devkit.MinFDEK(list(top_k), [devkit.RowMean()]),
        "miss_rate": devkit.MissRateTopK(list(top_k), [devkit.RowMean()], tolerance=2.0),
    }
    rows = {name: [] for name in classes}
    for b in range(ACTORS):
        valid = np.flatnonzero(arrays["mode_mask"][b])
        probabilities = np.exp(arrays["log_probs"][b, valid])
        if len(np.unique(probabilities)) < len(probabilities):
            ranked = ranked_valid_modes(arrays["log_probs"][b], arrays["mode_mask"][b])
            rank = {mode: r for r, mode in enumerate(ranked)}
            probabilities = np.array([len(valid) - rank[m] for m in valid], float) / len(valid)
        prediction = Prediction("instance", "sample", arrays["pred"][b, valid], probabilities)
        for name, metric in classes.items():
            rows[name].append(metric(arrays["gt"][b], prediction)[0])
    official = {}
    for name, metric in classes.items():
        table = np.array(rows[name])  # [actors, len(top_k)], as compute_metrics fills it
        assert metric.aggregators[0](table) == pytest.approx(table.mean(0).tolist(), abs=1e-12)
        for column, k in enumerate(top_k):
            official[f"{name}_k{k}"] = table[:, column]
    return official


@pytest.mark.parametrize("seed", [0, 1])
def test_nuscenes_suite_equals_the_official_devkit_metrics(seed):
    arrays = benchmark_arrays(steps=12, seed=seed)
    suite = NuScenesSuite()
    ours, means = suite_values(suite, arrays)
    assert_equal_to_official(ours, means, nuscenes_official(arrays, suite.top_k))


def test_nuscenes_misses_on_the_largest_error_and_av2_on_the_final_one():
    arrays = benchmark_arrays(steps=12, seed=0)
    suites = (Av2Suite(top_k=(1, 5), monitor="min_ade_k5"), NuScenesSuite(top_k=(1, 5)))
    (av2, _), (nuscenes, _) = (suite_values(s, arrays) for s in suites)
    differ = av2["miss_rate_k5"] != nuscenes["miss_rate_k5"]
    assert 0 < differ.mean() < 0.5
    assert (nuscenes["miss_rate_k5"] >= av2["miss_rate_k5"]).all()  # max >= final error


# -- one tie rule everywhere --------------------------------------------------------------------


@pytest.mark.parametrize("suite", [Av2Suite(), NuScenesSuite()], ids=["av2", "nuscenes"])
def test_the_most_probable_mode_is_the_top_1_mode_under_ties(suite):
    arrays = benchmark_arrays(steps=12, seed=3)
    _, means = suite_values(suite, arrays)
    assert means["fde"] == means["min_fde_k1"]
    assert means["ade"] == means["min_ade_k1"]


def test_tied_probabilities_rank_the_lower_mode_index_first():
    # modes 1 and 2 tie; only mode 2 is within 2 m. Top 1 is mode 1 (the lower index).
    gt = torch.zeros(1, 4, 2, dtype=torch.float64)
    pred = torch.zeros(1, 3, 4, 2, dtype=torch.float64)
    pred[0, 0, :, 1], pred[0, 1, :, 1], pred[0, 2, :, 1] = 9.0, 5.0, 1.0
    log_probs = torch.log(torch.tensor([[0.2, 0.4, 0.4]], dtype=torch.float64))
    mask = torch.ones(1, 3, dtype=torch.bool)
    de = torch.linalg.vector_norm(pred - gt[:, None], dim=-1)
    for suite in (
        Av2Suite(top_k=(1, 2), monitor="min_fde_k1"),
        NuScenesSuite(top_k=(1, 2), monitor="min_fde_k1"),
    ):
        values = suite.values(de, log_probs, mask, rank_modes(log_probs, mask))
        assert values["min_fde_k1"].item() == 5.0 and values["min_fde_k2"].item() == 1.0


# -- configuration ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Av2Suite(monitor="min_ade_k5"), "monitor='min_ade_k5' is not a key"),
        (lambda: NuScenesSuite(top_k=()), "top_k must list mode counts >= 1"),
        (lambda: Av2Suite(top_k=(0, 6)), "top_k[0] must be a mode count >= 1, got 0"),
        (lambda: Av2Suite(top_k=(1.5,), monitor="min_fde_k1"), "top_k[0] must be a mode count"),
        (lambda: Av2Suite(miss_threshold=0.0), "miss_threshold must be > 0"),
    ],
)
def test_bad_suite_options_name_their_parameter(make, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("(", r"\(")):
        make()


# -- off road -----------------------------------------------------------------------------------


def off_road_trajectories(rng: np.random.Generator, actors: int) -> np.ndarray:
    """``[actors, 6, 12, 2]`` map-frame trajectories around the fixture's junction: along the
    approach lane, down the south exit, off the road, across its edge, stationary, three
    points only, off the map, and jittered copies of these."""
    t = np.linspace(0.0, 1.0, 12)[:, None]
    line = lambda a, b: np.asarray(a) + t * (np.asarray(b) - np.asarray(a))  # noqa: E731
    shapes = [
        line((102, 100), (158, 100.5)),  # on the approach lane
        line((170, 90), (170, 35)),  # down the south exit
        line((110, 112), (150, 115)),  # off the road
        line((120, 101), (150, 106.4)),  # crosses the edge (y = 106)
        np.repeat([[130.0, 102.0]], 12, 0),  # stationary
        np.repeat([[120.0, 100.0], [125.0, 100.5], [130.0, 101.0]], 4, 0),  # three points
        line((-0.3, 100), (20, 100)),  # off the map's edge
        line((165, 99), (169.5, 31)),  # along the slanted edge of the south exit
    ]
    chosen = rng.integers(0, len(shapes), (actors, 6))
    jitter = rng.normal(0.0, 0.6, (actors, 6, 12, 2)) * (rng.random((actors, 6, 1, 1)) < 0.5)
    return np.stack([shapes[i] for i in chosen.ravel()]).reshape(actors, 6, 12, 2) + jitter


def test_off_road_rate_equals_the_devkit_on_the_fixture_maps(tmp_path, monkeypatch):
    pytest.importorskip("nuscenes")
    import nuscenes.eval.prediction.metrics as devkit
    from nuscenes.eval.prediction.data_classes import Prediction
    from nuscenes.map_expansion.map_api import NuScenesMap
    from nuscenes.nuscenes import NuScenes
    from nuscenes.prediction import PredictHelper

    from ptnet.data.sources.nuscenes.drivable_area import NuScenesDrivableArea
    from tests.nuscenes_fixture import write_nuscenes_fixture

    dataset = write_nuscenes_fixture(tmp_path / "nuscenes")
    root, version = str(dataset["root"]), dataset["version"]
    helper = PredictHelper(NuScenes(version=version, dataroot=root, verbose=False))
    locations = sorted(set(dataset["locations"].values()))  # the fixture has two of the four
    monkeypatch.setattr(
        devkit, "load_all_maps", lambda helper: {m: NuScenesMap(root, m) for m in locations}
    )
    official = devkit.OffRoadRate(helper, [devkit.RowMean()])

    rng = np.random.default_rng(0)
    scenes = sorted(dataset["samples"])
    scene_ids = [
        f"{scene}-{dataset['samples'][scene][rng.integers(0, 8)]}"
        for scene in rng.choice(scenes, 300)
    ]
    trajectories = off_road_trajectories(rng, len(scene_ids))
    evaluated = rng.random((len(scene_ids), 6)) < 0.7
    evaluated[:, 0] = True
    flags = NuScenesDrivableArea(root, version).off_road(scene_ids, trajectories, evaluated)
    assert not flags[~evaluated].any()
    ours = OffRoadRate()
    ours.update(torch.from_numpy(flags), torch.from_numpy(evaluated))

    rates = []
    for scene_id, modes, chosen in zip(scene_ids, trajectories, evaluated, strict=True):
        sample = scene_id.rsplit("-", 1)[1]
        prediction = Prediction("instance", sample, modes[chosen], np.ones(int(chosen.sum())))
        rates.append(official(None, prediction)[0])
    ours_per_actor = (flags & evaluated).sum(1) / evaluated.sum(1)
    np.testing.assert_allclose(ours_per_actor, rates, atol=TOLERANCE, rtol=0)
    assert 0.2 < np.mean(rates) < 0.8, "the cases should mix on-road and off-road modes"
    assert math.isclose(ours.compute()["off_road_rate"].item(), np.mean(rates), abs_tol=1e-12)


def test_off_road_rate_needs_evaluated_modes():
    metric = OffRoadRate()
    with pytest.raises(ValueError, match="at least one evaluated mode"):
        metric.update(torch.zeros(2, 3, dtype=torch.bool), torch.tensor([[True] * 3, [False] * 3]))
