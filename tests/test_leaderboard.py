"""The leaderboard path: benchmark populations chosen from the history alone, fallbacks for the
actors a model cannot serve, predict-only splits, and submissions whose official scores equal
the test metrics."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import open_dict

from ptnet.contracts.fallback import FALLBACK_REASONS
from ptnet.data.batch import Batch
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.population import PRIMARY, SECONDARY
from ptnet.data.sources.synthetic.export_av2 import export_town
from ptnet.data.sources.synthetic.generate import generate_scenarios
from ptnet.models.fallback import Fallbacks
from ptnet.models.nets.constant_velocity import ConstantVelocity
from ptnet.tasks.predict import SUBMISSIONS
from ptnet.tasks.predict import run as predict
from ptnet.tasks.submission_scores import (
    score_av2_multi_agent_submission,
    score_av2_submission,
    score_nuscenes_submission,
)
from ptnet.tasks.train import run as train
from tests.nuscenes_fixture import write_nuscenes_fixture
from tests.test_av2 import samples_root  # noqa: F401 (fixture: skips without the recordings)
from tests.test_export_av2 import SMALL_TOWN
from tests.test_real_data import AV2_DATA, real_data_overrides

# ruff: noqa: F811 (the imported fixture is a parameter of the tests)

FOCAL = SampleConfig(population="focal")


def fit_briefly(make_config, tmp_path: Path, *overrides: str) -> Path:
    """The last checkpoint of PTNet fit for two batches on the data of ``overrides``."""
    cfg = make_config("debug=fdr", "logger=csv", *overrides, tiny=False)
    cfg.callbacks.model_checkpoint.dirpath = str(tmp_path / "ckpt")
    cfg.trainer.fast_dev_run = False
    with open_dict(cfg):
        cfg.trainer.limit_train_batches = 2
        cfg.trainer.limit_val_batches = 1
    train(cfg)
    return tmp_path / "ckpt" / "last.ckpt"


@pytest.fixture(scope="module")
def town_scenarios():
    """Three scenarios of a small town (2 s history, 6 s future at 10 Hz)."""
    return generate_scenarios(dataclasses.replace(SMALL_TOWN, num_logs=2), seed=0)[:3]


def with_focal(scenario, index: int, **changes):
    """``scenario`` whose track ``index`` is the focal one, with ``changes`` to that track."""
    tracks = [
        dataclasses.replace(track, focal=i == index, **(changes if i == index else {}))
        for i, track in enumerate(scenario.tracks)
    ]
    return dataclasses.replace(scenario, tracks=tracks)


def evaluated_rows(scenarios, config=FOCAL) -> list[tuple]:
    samples = build_samples(scenarios, config, 20, 60, 0.1)
    tensors = samples.tensors
    return [
        (track, int(population), int(fallback))
        for track, population, fallback in zip(
            samples.track_ids, tensors["population"], tensors["fallback"], strict=True
        )
        if population > 0
    ]


def test_the_population_does_not_depend_on_the_future(town_scenarios):
    scenario = with_focal(town_scenarios[0], 0)
    c = scenario.current_index
    focal = scenario.tracks[0]
    standing = focal.position.copy()
    standing[c + 1 :] = standing[c]  # it stops dead: parked over the window's future
    jumping = focal.position.copy()
    jumping[c + 30 :] += 500.0  # a teleport in the future
    lost = focal.valid.copy()
    lost[c + 5 :] = False  # it leaves the view
    changed = [
        with_focal(scenario, 0, position=standing),
        with_focal(scenario, 0, position=jumping),
        with_focal(scenario, 0, valid=lost),
    ]
    rows = evaluated_rows([scenario])
    assert rows[0][:2] == (focal.id, PRIMARY)
    for other in changed:
        assert evaluated_rows([other]) == rows
    # the training filter does look at the future: the jumping focal track trains no longer
    trainable = build_samples(changed[1:2], FOCAL, 20, 60, 0.1).tensors["trainable"]
    assert not trainable[0]


def test_standing_focal_agents_get_the_model_on_a_lane_and_pedestrians_their_fallback(
    town_scenarios,
):
    base = town_scenarios[1]
    c = base.current_index
    parked = base.tracks[0].position.copy()
    parked[:] = parked[c]
    standing = with_focal(base, 0, position=parked, velocity=np.zeros_like(parked))
    off_map = with_focal(
        dataclasses.replace(base, id="parked-off-map"),
        0,
        position=parked + 500.0,  # far from every lane: no lane path, no direction of travel
        velocity=np.zeros_like(parked),
    )
    pedestrian = with_focal(
        dataclasses.replace(town_scenarios[2], id="pedestrian"), 0, type="pedestrian"
    )
    samples = build_samples([standing, off_map, pedestrian], FOCAL, 20, 60, 0.1)
    tensors = samples.tensors
    focal = (tensors["population"] == PRIMARY).nonzero().flatten()
    assert len(focal) == 3 and tensors["has_future"][focal].all()
    reasons = [FALLBACK_REASONS[int(r)] for r in tensors["fallback"][focal]]
    assert reasons == ["", "stationary", "other_type"]
    on_lane = focal[0]
    assert (tensors["goal_mask"][on_lane] & ~tensors["goal_is_map_free"][on_lane]).any()
    assert not tensors["trainable"][focal].any()  # none trains (parked), all are scored
    summary = samples.summary.population_line()
    assert "focal 3" in summary and "other_type 1" in summary and "stationary " in summary
    served = samples.summary.evaluated_standing_served  # the focal one, and scored ones
    assert served >= 1 and f"standing now, served by the model: {served};" in summary
    batch = Batch.from_tensors(tensors, focal)
    net_prediction = ConstantVelocity(60, 0.1)(batch)
    net_prediction.trajectories = net_prediction.trajectories + 3.0  # not what a fallback does
    prediction = Fallbacks(None, 0.1, 60)(net_prediction, batch)
    assert torch.equal(prediction.trajectories[0], net_prediction.trajectories[0])  # the model's
    assert torch.all(prediction.trajectories[1] == 0)  # standing where it is
    cv = ConstantVelocity(60, 0.1)(batch).trajectories[2]
    assert torch.allclose(prediction.trajectories[2], cv)  # the pedestrian keeps its velocity
    assert prediction.goal_index is None or (prediction.goal_index[1:] == -1).all()


def test_a_missing_or_unobserved_focal_track_is_counted_and_named(town_scenarios):
    without = dataclasses.replace(town_scenarios[0], id="no-focal")
    gone = with_focal(dataclasses.replace(town_scenarios[1], id="gone"), 0)
    valid = gone.tracks[0].valid.copy()
    valid[gone.current_index :] = False
    gone = with_focal(gone, 0, valid=valid)
    summary = build_samples([without, gone], FOCAL, 20, 60, 0.1).summary
    assert summary.population_problems == {
        "no focal track": 1,
        "focal track not observed now": 1,
    }
    lines = "\n".join(summary.lines())
    assert "evaluation: no-focal: no focal track" in lines
    assert "evaluation: gone: focal track not observed now" in lines


def test_the_scored_population_holds_the_focal_and_scored_tracks(town_scenarios):
    scenario = with_focal(town_scenarios[0], 0)
    rows = evaluated_rows([scenario])
    assert [group for _, group, _ in rows].count(PRIMARY) == 1
    assert all(group == SECONDARY for _, group, _ in rows[1:])
    # a context track is neither trained on nor scored
    context = dataclasses.replace(
        scenario,
        tracks=[scenario.tracks[0], dataclasses.replace(scenario.tracks[1], predict=False)],
    )
    assert [track for track, _, _ in evaluated_rows([context])] == [scenario.tracks[0].id]


def predicted_submission(make_config, checkpoint: Path, data: list[str], kind: str) -> Path:
    """The ``kind`` submission file ``predict.py`` writes for the test split of ``data``."""
    cfg = make_config(
        *data,
        f"ckpt_path={checkpoint}",
        "predict.split=test",
        f"predict.submission={kind}",
        tiny=False,
        config="predict",
    )
    predict(cfg)
    return Path(cfg.paths.output_dir) / SUBMISSIONS[kind][0]


def official_equals_ours(official: dict[str, float], metrics: dict) -> None:
    for key, value in official.items():
        assert value == pytest.approx(metrics[f"test/{key}"], abs=1e-6), key


K_MODES = "model.temporal_modes=2"
"""PTNet-2T: two modes per goal path, 8 for the shared scenario's focal track (4 paths), so its
submission holds the K = 6 modes every submission needs."""


def test_av2_submission_scored_officially_equals_the_test_metrics(
    make_config, samples_root, tmp_path
):
    overrides = real_data_overrides("av2", samples_root)
    checkpoint = fit_briefly(make_config, tmp_path, *overrides, K_MODES)
    cfg = make_config(
        *overrides, K_MODES, "logger=csv", f"ckpt_path={checkpoint}", "fit=false", tiny=False
    )
    metrics = train(cfg)
    assert metrics["population/scenarios"] == 1 and metrics["population/focal"] == 1
    assert metrics["population/scored"] == 2
    assert metrics["population/fallback/stationary"] == 0  # the standing one is on a lane area
    assert "test/scored/brier_min_fde_k6" in metrics
    assert cfg.data.history_steps == 49  # the benchmark's 5 s of history
    submission = predicted_submission(make_config, checkpoint, overrides, "av2")
    folder = samples_root / AV2_DATA["av2"][0] / "val"
    official_equals_ours(score_av2_submission(submission, folder), metrics)


def k_modes(k: int) -> tuple[str, ...]:
    """MTP with ``k`` modes, every fallback reason mapped to it: every evaluated actor (the
    standing scored track of the shared AV2 scenario too) gets the K modes a submission
    needs."""
    fallbacks = (f"model.module.fallback.{reason}=model" for reason in FALLBACK_REASONS[1:])
    return ("model=mtp", f"model.num_modes={k}", *fallbacks)


def test_av2_multi_agent_submission_scored_by_av2_equals_the_test_metrics(
    make_config, samples_root, tmp_path
):
    from av2.datasets.motion_forecasting import scenario_serialization as serialization
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    overrides = real_data_overrides("av2", samples_root)
    checkpoint = fit_briefly(make_config, tmp_path, *overrides, *k_modes(6))
    cfg = make_config(
        *overrides, *k_modes(6), "logger=csv", f"ckpt_path={checkpoint}", "fit=false", tiny=False
    )
    metrics = train(cfg)
    assert metrics["test/multi_agent/scenarios"] == 1
    assert metrics["test/multi_agent/padded_actors"] == 0
    submission = predicted_submission(make_config, checkpoint, overrides, "av2_multi_agent")

    read = ChallengeSubmission.from_parquet(submission).predictions
    folder = samples_root / AV2_DATA["av2"][0] / "val"
    scenario = serialization.load_argoverse_scenario_parquet(next(folder.rglob("*.parquet")))
    scored = {
        track.track_id
        for track in scenario.tracks
        if track.category.name in ("FOCAL_TRACK", "SCORED_TRACK")
    }
    probabilities, tracks = read[scenario.scenario_id]
    assert list(read) == [scenario.scenario_id] and set(tracks) == scored and len(scored) == 2
    assert len(probabilities) == 6 and all(t.shape == (6, 60, 2) for t in tracks.values())
    official = score_av2_multi_agent_submission(submission, folder)
    assert len(official) == 7
    for key, value in official.items():
        assert value == pytest.approx(metrics[f"test/multi_agent/{key}"], abs=1e-6), key


@pytest.mark.slow
def test_the_leaderboard_path_on_the_av2_format_town(make_config, tmp_path):
    root = tmp_path / "town_av2"
    export_town(root, 30, config=SMALL_TOWN)
    data = [
        "data=av2",
        f"data.root={root}",
        "data.preprocess_workers=0",
        f"paths.cache_dir={tmp_path / 'cache'}",
    ]
    model = k_modes(6)
    checkpoint = fit_briefly(make_config, tmp_path, *data, *model)
    withheld = train(make_config(*data, *model, f"ckpt_path={checkpoint}", "fit=false", tiny=False))
    assert withheld["test_split"].startswith("predict-only")
    assert not any(key.startswith("test/") for key in withheld)
    submission = predicted_submission(make_config, checkpoint, data, "av2")
    official = score_av2_submission(submission, root / "test_full")
    assert len(official) == 8
    multi_agent = predicted_submission(make_config, checkpoint, data, "av2_multi_agent")
    official_worlds = score_av2_multi_agent_submission(multi_agent, root / "test_full")
    released = train(
        make_config(
            *data,
            *model,
            "data.source.splits.test=test_full",
            f"ckpt_path={checkpoint}",
            "fit=false",
            tiny=False,
        )
    )
    assert released["population/scenarios"] == 3 and released["population/focal"] == 3
    official_equals_ours(official, released)
    assert released["test/multi_agent/scenarios"] == 3
    for key, value in official_worlds.items():
        assert value == pytest.approx(released[f"test/multi_agent/{key}"], abs=1e-6), key


@pytest.mark.slow
def test_nuscenes_submission_scored_by_the_devkit_equals_the_test_metrics(make_config, tmp_path):
    root = tmp_path / "nuscenes"
    write_nuscenes_fixture(root)
    data = ["data=nuscenes", f"data.root={root}", "data.preprocess_workers=0"]
    model = k_modes(10)  # the nuScenes submission holds K = 10 modes per instance
    checkpoint = fit_briefly(make_config, tmp_path, *data, *model, "data.batch_size=4")
    metrics = train(
        make_config(*data, *model, "logger=csv", f"ckpt_path={checkpoint}", "fit=false", tiny=False)
    )
    submission = predicted_submission(make_config, checkpoint, data, "nuscenes")
    written = json.loads(submission.read_text())
    assert len(written) == metrics["population/predict"]
    official = score_nuscenes_submission(submission, root, "v1.0-trainval")
    assert len(official) == 9  # min ADE, min FDE and miss rate at k = 1, 5, 10
    official_equals_ours(official, metrics)
