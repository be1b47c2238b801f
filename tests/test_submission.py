"""Submission files: written through the challenges' own classes, read back by them and scored
by their own metric code to the numbers the project's suites give the same modes; bad tables,
incomplete submissions and bad settings stop with a message naming the offender, writing no
file.

The tables hold actors with K to 30 modes (mode indices with gaps, rows in no order) in city
coordinates kilometres from the origin; one AV2 focal track has six modes tied in probability
across the top-6 boundary, the dropped one (the highest index) being the closest to the truth,
so a writer that broke the tie otherwise than the project would score differently.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from ptnet.metrics.leaderboards import Av2Suite, NuScenesSuite
from ptnet.metrics.trajectory import rank_modes
from ptnet.tasks.submission import (
    NEEDED,
    write_av2_multi_agent_submission,
    write_av2_submission,
    write_nuscenes_submission,
)

av2_metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")
av2_submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission")
nuscenes_classes = pytest.importorskip("nuscenes.eval.prediction.data_classes")
nuscenes_metrics = pytest.importorskip("nuscenes.eval.prediction.metrics")

TOLERANCE = 1e-6
MODE_SLOTS = 30
AV2_STEPS, NUSCENES_STEPS = 60, 12
TIED_TRACK = "focal-tied"
TIED_PROBABILITIES = [0.3, *[0.1] * 6, 0.05, 0.05, 0.0]
"""Modes 1-6 tie: the top 6 are modes 0-5, mode 6 is left out."""


def actor(
    rng, scene: str, track: str, category: str, steps: int, modes: int | None = None, least=6
):
    """One actor: ``modes`` (None: ``least`` to 30 at random) random valid mode indices,
    probabilities summing to 1, a ground truth ``[T, 2]`` and mode futures ``[n, T, 2]``
    around it (final errors of a few metres)."""
    count = int(rng.integers(least, MODE_SLOTS + 1)) if modes is None else modes
    gt = rng.uniform(-3000.0, 3000.0, 2) + np.cumsum(rng.normal([1.0, 0.0], 0.5, (steps, 2)), 0)
    drift = rng.normal(0.0, 2.5, (count, 1, 2)) * np.linspace(0.1, 1.0, steps)[:, None]
    return {
        "scene_id": scene,
        "track_id": track,
        "category": category,
        "mode": np.sort(rng.choice(MODE_SLOTS, count, replace=False)),
        "probability": rng.dirichlet(np.ones(count)),
        "futures": gt + drift + rng.normal(0.0, 0.1, (count, steps, 2)),
        "gt": gt,
    }


def predictions_table(rng, actors: list[dict]) -> pa.Table:
    """The predictions table of ``actors`` (the columns the writers read), rows shuffled."""
    rows = [
        {
            "scene_id": a["scene_id"],
            "track_id": a["track_id"],
            "mode": int(mode),
            "probability": float(probability),
            "x": future[:, 0].tolist(),
            "y": future[:, 1].tolist(),
            "category": a["category"],
            "fallback": a.get("fallback", ""),
        }
        for a in actors
        for mode, probability, future in zip(a["mode"], a["probability"], a["futures"], strict=True)
    ]
    rows = [rows[i] for i in rng.permutation(len(rows))]
    return pa.table({name: [row[name] for row in rows] for name in NEEDED})


def scored_of(table: pa.Table) -> dict[str, dict[str, str]]:
    """The scored tracks of ``table``'s scenarios: its tracks of category focal or scored."""
    scored: dict[str, dict[str, str]] = {}
    for scene, track, category in zip(
        *(table[column].to_pylist() for column in ("scene_id", "track_id", "category")),
        strict=True,
    ):
        tracks = scored.setdefault(scene, {})
        if category:
            tracks[track] = category
    return scored


def av2_actors(rng) -> list[dict]:
    """Eight scenarios, each a focal and a scored track, the focal ones with 6, 7, 30 and
    random mode counts, and one tied scenario."""
    actors = []
    for s, modes in enumerate([6, 7, 30, 6, None, None, None, None]):
        scene = f"scenario-{s:02d}"
        actors.append(actor(rng, scene, f"focal-{s}", "focal", AV2_STEPS, modes))
        actors.append(actor(rng, scene, f"scored-{s}", "scored", AV2_STEPS))
    tied = actor(rng, "scenario-tied", TIED_TRACK, "focal", AV2_STEPS, len(TIED_PROBABILITIES))
    tied["mode"] = np.arange(len(TIED_PROBABILITIES))
    tied["probability"] = np.array(TIED_PROBABILITIES)
    tied["futures"][6] = tied["gt"]
    return [*actors, tied]


def suite_inputs(actors: list[dict]):
    """``de [B, 30, T]``, ``log_probs``, ``mode_mask`` and ``order`` of ``actors``' modes."""
    de = torch.zeros(len(actors), MODE_SLOTS, len(actors[0]["gt"]), dtype=torch.float64)
    log_probs = torch.zeros(len(actors), MODE_SLOTS, dtype=torch.float64)
    mask = torch.zeros(len(actors), MODE_SLOTS, dtype=torch.bool)
    for b, a in enumerate(actors):
        modes = torch.from_numpy(a["mode"])
        de[b, modes] = torch.from_numpy(np.linalg.norm(a["futures"] - a["gt"], axis=-1))
        log_probs[b, modes] = torch.from_numpy(a["probability"]).log()
        mask[b, modes] = True
    return de, log_probs, mask, rank_modes(log_probs, mask)


def leaderboard_av2(trajectories, probabilities, gt, k: int) -> dict[str, float]:
    """The AV2 leaderboard's K = ``k`` values of one focal track from av2's functions: the
    min-FDE mode among the ``k`` most probable submitted ones, its ADE, its miss, its
    brier-FDE with the probabilities normalised over the ``k``."""
    top = np.argsort(-probabilities, kind="stable")[:k]
    trajectories, probabilities = trajectories[top], probabilities[top]
    best = int(np.argmin(av2_metrics.compute_fde(trajectories, gt)))
    return {
        f"min_ade_k{k}": av2_metrics.compute_ade(trajectories, gt)[best],
        f"min_fde_k{k}": av2_metrics.compute_fde(trajectories, gt)[best],
        f"miss_rate_k{k}": float(
            av2_metrics.compute_is_missed_prediction(trajectories, gt, 2.0)[best]
        ),
        f"brier_min_fde_k{k}": av2_metrics.compute_brier_fde(
            trajectories, gt, probabilities, normalize=True
        )[best],
    }


def test_av2_submission_reads_back_and_scores_as_the_av2_suite(tmp_path):
    rng = np.random.default_rng(0)
    actors = av2_actors(rng)
    table = predictions_table(rng, actors)
    path = write_av2_submission(table, tmp_path / "av2.parquet", scored=scored_of(table))

    submission = av2_submission.ChallengeSubmission.from_parquet(path)
    focal = [a for a in actors if a["category"] == "focal"]
    assert sorted(submission.predictions) == sorted(a["scene_id"] for a in focal)
    official = {}
    for a in focal:
        probabilities, tracks = submission.predictions[a["scene_id"]]
        assert list(tracks) == [a["track_id"]]
        trajectories = tracks[a["track_id"]]
        assert trajectories.shape == (6, AV2_STEPS, 2)
        assert math.isclose(probabilities.sum(), 1.0, rel_tol=1e-12)
        for k in (1, 6):
            for key, value in leaderboard_av2(trajectories, probabilities, a["gt"], k).items():
                official.setdefault(key, []).append(value)

    suite = Av2Suite(top_k=(1, 6)).values(*suite_inputs(focal))
    assert set(official) == set(suite)
    for key, values in suite.items():
        np.testing.assert_allclose(official[key], values.numpy(), atol=TOLERANCE, err_msg=key)


def test_av2_submission_breaks_probability_ties_by_the_lower_mode(tmp_path):
    rng = np.random.default_rng(1)
    tied = av2_actors(rng)[-1]
    table = predictions_table(rng, [tied])
    path = write_av2_submission(table, tmp_path / "av2.parquet", scored=scored_of(table))

    probabilities, tracks = av2_submission.ChallengeSubmission.from_parquet(path).predictions[
        "scenario-tied"
    ]
    submitted = {tuple(trajectory[-1]) for trajectory in tracks[TIED_TRACK]}
    assert submitted == {tuple(future[-1]) for future in tied["futures"][:6]}
    np.testing.assert_allclose(sorted(probabilities), [0.1 / 0.8] * 5 + [0.3 / 0.8])


def test_av2_submission_of_a_predictions_file_holds_the_k_most_probable_modes(tmp_path):
    rng = np.random.default_rng(2)
    focal = actor(rng, "scenario-a", "focal-a", "focal", AV2_STEPS, modes=3)
    table = predictions_table(rng, [focal])
    pq.write_table(table, tmp_path / "predictions.parquet")
    path = write_av2_submission(
        tmp_path / "predictions.parquet", tmp_path / "av2.parquet", scored=scored_of(table), modes=2
    )

    probabilities, tracks = av2_submission.ChallengeSubmission.from_parquet(path).predictions[
        "scenario-a"
    ]
    order = np.argsort(-focal["probability"])[:2]
    kept = focal["probability"][order]
    np.testing.assert_allclose(probabilities, kept / kept.sum())
    np.testing.assert_allclose(tracks["focal-a"], focal["futures"][order])


def test_multi_agent_worlds_of_tied_probability_come_back_whole(tmp_path):
    """Every mode of every track equally probable: from_parquet's unstable sort would mix the
    worlds of a scenario's tracks, unless their probabilities differ."""
    rng = np.random.default_rng(9)
    actors = [
        actor(rng, f"scenario-{s:02d}", f"{role}-{s}", role, AV2_STEPS, modes=6)
        for s in range(40)
        for role in ("focal", "scored", "scored")
    ]
    for i, a in enumerate(actors):
        a["track_id"] = f"{a['track_id']}-{i}"
        a["probability"] = np.full(6, 1 / 6)
    table = predictions_table(rng, actors)
    path = write_av2_multi_agent_submission(
        table, tmp_path / "multi.parquet", scored=scored_of(table)
    )

    read = av2_submission.ChallengeSubmission.from_parquet(path).predictions
    for a in actors:
        probabilities, tracks = read[a["scene_id"]]
        assert np.all(np.diff(probabilities) < 0)
        np.testing.assert_allclose(probabilities, 1 / 6, atol=1e-11)
        # world k is rank k: the lower mode first among equal probabilities
        np.testing.assert_array_equal(tracks[a["track_id"]], a["futures"])


def nuscenes_actors(rng) -> list[dict]:
    """Six samples, each two challenge instances (category "scored") with 10, 25, 30 and random
    mode counts and one context actor; ids as the nuScenes source writes them."""
    actors = []
    for s, modes in enumerate([10, 25, 30, None, None, None]):
        scene = f"scene-{103 + s // 2:04d}-{rng.bytes(16).hex()}"
        for category in ("scored", "scored", ""):
            instance = rng.bytes(16).hex()
            actors.append(actor(rng, scene, instance, category, NUSCENES_STEPS, modes, least=10))
    return actors


def test_nuscenes_submission_deserialises_and_scores_as_the_nuscenes_suite(tmp_path):
    rng = np.random.default_rng(3)
    actors = nuscenes_actors(rng)
    scored = [a for a in actors if a["category"] == "scored"]
    table = predictions_table(rng, actors)
    path = write_nuscenes_submission(table, tmp_path / "nuscenes.json", scored=scored_of(table))

    predictions = [
        nuscenes_classes.Prediction.deserialize(content) for content in json.loads(path.read_text())
    ]
    by_key = {(a["track_id"], a["scene_id"].rpartition("-")[2]): a for a in scored}
    assert sorted((p.instance, p.sample) for p in predictions) == sorted(by_key)
    submitted = [by_key[(p.instance, p.sample)] for p in predictions]
    k_to_report = [1, 5, 10]
    metrics = [
        nuscenes_metrics.MinADEK(k_to_report, [nuscenes_metrics.RowMean()]),
        nuscenes_metrics.MinFDEK(k_to_report, [nuscenes_metrics.RowMean()]),
        nuscenes_metrics.MissRateTopK(k_to_report, [nuscenes_metrics.RowMean()], tolerance=2.0),
    ]
    containers = {m.name: np.zeros((len(predictions), m.shape)) for m in metrics}
    for i, (prediction, a) in enumerate(zip(predictions, submitted, strict=True)):
        assert prediction.number_of_modes == 10
        assert math.isclose(prediction.probabilities.sum(), 1.0, rel_tol=1e-12)
        assert np.all(np.diff(prediction.probabilities) <= 0)
        for metric in metrics:
            containers[metric.name][i] = metric(a["gt"], prediction)

    suite = NuScenesSuite(top_k=k_to_report, off_road=False).values(*suite_inputs(submitted))
    names = {"MinADEK": "min_ade", "MinFDEK": "min_fde", "MissRateTopK_2.0": "miss_rate"}
    for metric in metrics:
        (aggregator,) = metric.aggregators
        means = aggregator(containers[metric.name])
        for j, k in enumerate(k_to_report):
            ours = suite[f"{names[metric.name]}_k{k}"].numpy()
            np.testing.assert_allclose(containers[metric.name][:, j], ours, atol=TOLERANCE)
            assert means[j] == pytest.approx(ours.mean(), abs=TOLERANCE)


def test_nuscenes_population_all_adds_the_context_actors(tmp_path):
    rng = np.random.default_rng(4)
    actors = nuscenes_actors(rng)
    table = predictions_table(rng, actors)
    path = write_nuscenes_submission(
        table, tmp_path / "all.json", scored=scored_of(table), modes=3, population="all"
    )

    predictions = json.loads(path.read_text())
    assert len(predictions) == len(actors)
    assert {len(p["probabilities"]) for p in predictions} == {3}


def small_columns(steps: int = AV2_STEPS, scene: str = "scenario-a") -> dict[str, list]:
    """A valid table as columns: in ``scene``, focal track ``focal-a`` (2 modes) and scored
    track ``scored-a`` (1 mode), futures of ``steps`` steps."""
    return {
        "scene_id": [scene] * 3,
        "track_id": ["focal-a", "focal-a", "scored-a"],
        "mode": [0, 1, 0],
        "probability": [0.6, 0.4, 1.0],
        "x": [[float(t) for t in range(steps)]] * 3,
        "y": [[0.0] * steps] * 3,
        "category": ["focal", "focal", "scored"],
        "fallback": ["", "", "stationary"],
    }


def changed(columns: dict[str, list], **changes) -> pa.Table:
    return pa.table({**columns, **changes})


NUSCENES_SCENE = "scene-0103-" + "ab" * 16


@pytest.mark.parametrize(
    ("make_table", "write", "options", "match"),
    [
        (
            lambda: pa.table({k: v for k, v in small_columns().items() if k != "category"}),
            write_av2_submission,
            {},
            r"missing columns \['category'\]",
        ),
        (
            lambda: changed(small_columns(), category=["focal", "focal", "focal"]),
            write_av2_submission,
            {},
            r"scenario scenario-a has 2 focal tracks \['focal-a', 'scored-a'\]",
        ),
        (
            lambda: changed(small_columns(), category=["scored"] * 3),
            write_av2_submission,
            {},
            "scenario scenario-a has 0 focal tracks",
        ),
        (
            lambda: changed(small_columns(), probability=[0.0, 0.0, 1.0]),
            write_av2_submission,
            {},
            "track focal-a of scenario scenario-a: no mode of positive probability",
        ),
        (
            lambda: changed(small_columns(), mode=[1, 1, 0]),
            write_av2_submission,
            {},
            "track focal-a of scenario scenario-a: a mode appears twice",
        ),
        (
            lambda: changed(small_columns(), probability=[math.nan, 0.4, 1.0]),
            write_av2_submission,
            {},
            r"track focal-a of scenario scenario-a: probability not in \[0, 1\]",
        ),
        (
            lambda: changed(small_columns(), y=[[0.0] * 59 + [math.nan]] * 3),
            write_av2_submission,
            {},
            "track focal-a of scenario scenario-a: non-finite coordinates",
        ),
        (lambda: pa.table(small_columns()), write_av2_submission, {"modes": 0}, "modes"),
        (lambda: pa.table(small_columns()), write_av2_submission, {"modes": 7}, "modes"),
        (
            lambda: pa.table(small_columns()),
            write_av2_multi_agent_submission,
            {"modes": 7},
            "modes must be a mode count from 1 to 6",
        ),
        (
            lambda: pa.table(small_columns(steps=59)),
            write_av2_submission,
            {},
            "track focal-a of scenario scenario-a: x has other .* data.future_steps=60",
        ),
        (lambda: pa.table(small_columns()), write_av2_submission, {"dt": 0.5}, "data.dt=0.1"),
        (
            lambda: pa.table(small_columns(NUSCENES_STEPS + 1, NUSCENES_SCENE)),
            write_nuscenes_submission,
            {},
            "data.future_steps=12",
        ),
        (
            lambda: pa.table(small_columns(NUSCENES_STEPS, NUSCENES_SCENE)),
            write_nuscenes_submission,
            {"dt": 0.1},
            "data.dt=0.5",
        ),
        (
            lambda: pa.table(small_columns(NUSCENES_STEPS, NUSCENES_SCENE)),
            write_nuscenes_submission,
            {"modes": 26},
            "modes must be a mode count from 1 to 25",
        ),
        (
            lambda: pa.table(small_columns(NUSCENES_STEPS, NUSCENES_SCENE)),
            write_nuscenes_submission,
            {"population": "focal"},
            "population must be one of",
        ),
        (
            lambda: pa.table(small_columns(NUSCENES_STEPS, "scene0103")),
            write_nuscenes_submission,
            {"modes": 1},
            "scenario 'scene0103' is not '<scene name>-<sample token>'",
        ),
        (
            lambda: changed(small_columns(NUSCENES_STEPS, NUSCENES_SCENE), category=[""] * 3),
            write_nuscenes_submission,
            {},
            r"no rows of category \('focal', 'scored'\)",
        ),
    ],
    ids=[
        "missing_column",
        "two_focal_tracks",
        "no_focal_track",
        "no_mode_with_probability",
        "repeated_mode",
        "nan_probability",
        "nan_coordinate",
        "modes_0",
        "modes_7",
        "multi_agent_modes_7",
        "av2_horizon",
        "av2_dt",
        "nuscenes_horizon",
        "nuscenes_dt",
        "modes_26",
        "unknown_population",
        "scenario_without_sample",
        "nothing_to_submit",
    ],
)
def test_bad_input_names_the_offender(tmp_path, make_table, write, options, match):
    table = make_table()
    scored = scored_of(table) if "category" in table.column_names else {}
    with pytest.raises(ValueError, match=match):
        write(table, tmp_path / "submission", scored=scored, **options)
    assert not (tmp_path / "submission").exists()


WRITERS = {
    "av2": (write_av2_submission, AV2_STEPS, 6, ("scenario-a", "scenario-b", "scenario-c")),
    "av2_multi_agent": (
        write_av2_multi_agent_submission,
        AV2_STEPS,
        6,
        ("scenario-a", "scenario-b", "scenario-c"),
    ),
    "nuscenes": (
        write_nuscenes_submission,
        NUSCENES_STEPS,
        10,
        tuple(f"scene-{103 + i:04d}-{c * 32}" for i, c in enumerate("abc")),
    ),
}
"""Each writer, its steps, its K and three scenario ids."""


def complete_submission(kind: str, rng) -> tuple[list[dict], dict[str, dict[str, str]]]:
    """The actors of a complete ``kind`` submission (two scenarios, a focal and a scored
    track each, K + 1 modes, so the writers pick K) and the scored tracks of a split of those
    two scenarios (nuScenes names no focal track: both are "scored" there)."""
    _, steps, k, scenes = WRITERS[kind]
    first = "scored" if kind == "nuscenes" else "focal"
    actors = [
        actor(rng, scene, f"{role}-{scene[-1]}", category, steps, modes=k + 1)
        for scene in scenes[:2]
        for role, category in (("focal", first), ("scored", "scored"))
    ]
    scored = {
        scene: {f"focal-{scene[-1]}": first, f"scored-{scene[-1]}": "scored"}
        for scene in scenes[:2]
    }
    return actors, scored


def drop_track(actors: list[dict], scored: dict, kind: str) -> tuple[list[dict], dict]:
    """Without the predictions of scenario b's scored track (the AV2 single-agent file
    submits the focal track only: without its focal track)."""
    track = "focal-b" if kind == "av2" else "scored-b"
    return [a for a in actors if a["track_id"] != track], scored


def add_scenario(actors: list[dict], scored: dict, kind: str) -> tuple[list[dict], dict]:
    """The split has a third scenario, not predicted."""
    third = WRITERS[kind][3][2]
    return actors, {**scored, third: {"focal-c": "focal", "scored-c": "scored"}}


def five_modes(actors: list[dict], scored: dict, kind: str) -> tuple[list[dict], dict]:
    """Scenario b's focal track has 5 modes."""
    (focal,) = [a for a in actors if a["track_id"] == "focal-b"]
    for key in ("mode", "probability", "futures"):
        focal[key] = focal[key][:5]
    return actors, scored


def a_nan(actors: list[dict], scored: dict, kind: str) -> tuple[list[dict], dict]:
    """A NaN in a mode of scenario b's focal track."""
    (focal,) = [a for a in actors if a["track_id"] == "focal-b"]
    focal["futures"][2, 7, 1] = math.nan
    return actors, scored


@pytest.mark.parametrize("kind", sorted(WRITERS))
@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            add_scenario,
            r"1 of the split's 3 scenarios have no prediction, the first: scenario {c}",
        ),
        (drop_track, r"1 of the 4 scored tracks have no prediction, the first: track scored-b "),
        (five_modes, r"1 of the 4 submitted tracks have other than K = {k} modes, the first: "),
        (a_nan, r"track focal-b of scenario {b}: non-finite coordinates \(1 of the"),
    ],
    ids=["missing_scenario", "missing_scored_track", "five_modes", "nan"],
)
def test_an_incomplete_submission_is_refused_naming_the_first_offender(
    tmp_path, kind, change, match
):
    write, _, k, scenes = WRITERS[kind]
    actors, scored = change(*complete_submission(kind, np.random.default_rng(5)), kind)
    if kind == "av2" and change is drop_track:
        match = "scenario scenario-b has 0 focal tracks"
    elif kind == "av2":  # the single-agent file holds focal tracks only
        match = match.replace("4 scored", "2 scored").replace("4 submitted", "2 submitted")
    table = predictions_table(np.random.default_rng(6), actors)
    path = tmp_path / "submission"
    with pytest.raises(ValueError, match=match.format(b=scenes[1], c=scenes[2], k=k)):
        write(table, path, scored=scored)
    assert not path.exists()
    if change is five_modes:
        with pytest.raises(ValueError, match=f"track focal-b of scenario {scenes[1]} with 5"):
            write(table, path, scored=scored)


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_a_complete_submission_holds_k_modes_of_every_scored_track(tmp_path, kind):
    write, _, k, _ = WRITERS[kind]
    actors, scored = complete_submission(kind, np.random.default_rng(7))
    path = write(predictions_table(np.random.default_rng(8), actors), tmp_path / "s", scored=scored)
    if kind == "nuscenes":
        written = {(p["instance"], len(p["probabilities"])) for p in json.loads(path.read_text())}
        assert written == {(a["track_id"], k) for a in actors}
        return
    read = av2_submission.ChallengeSubmission.from_parquet(path).predictions
    kept = {"focal"} if kind == "av2" else {"focal", "scored"}
    expected = {(s, t) for s, tracks in scored.items() for t, c in tracks.items() if c in kept}
    assert {(s, t) for s, (_, tracks) in read.items() for t in tracks} == expected
    assert {tracks[t].shape for _, (_, tracks) in read.items() for t in tracks} == {(k, 60, 2)}
