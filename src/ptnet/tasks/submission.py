"""Challenge submission files from a predictions table, written by the benchmarks' own classes.

The table is the one :mod:`ptnet.tasks.predict` writes (one row per actor and valid mode, the
world frame), with its ``category`` (``"focal"``, ``"scored"`` or ``""``) and ``fallback``
columns. An actor is a (``scene_id``, ``track_id``) pair; its modes are ranked by
:func:`~ptnet.metrics.trajectory.rank_modes` (descending probability, the lower ``mode`` first
among equal ones), the first ones are submitted in that order, and their probabilities are
divided by their sum.

* :func:`write_av2_submission`: the Argoverse 2 motion-forecasting parquet through
  ``ChallengeSubmission.to_parquet`` (av2 0.3.6, ``av2/datasets/motion_forecasting/eval/
  submission.py``): the focal track of each scenario, its ``top_k`` best modes ``[K, 60, 2]``
  in the city frame. ``ChallengeSubmission.__post_init__`` requires trajectories of shape
  ``(K, AV2_SCENARIO_PRED_TIMESTEPS, 2)``, K probabilities per scenario (shared by its tracks:
  here the focal one's) and those summing to 1 (``np.isclose``), hence the normalisation over
  the K submitted modes. It takes any K >= 1, so an actor with fewer than ``top_k`` modes is
  written with all its modes, unpadded. The class sets no upper bound; the leaderboard scores
  K = 6, so ``top_k`` may not exceed :data:`AV2_MAX_MODES`. ``from_parquet`` sorts the rows by
  probability again, in no fixed order among equal ones (which changes no metric: tied modes
  carry the same probability).
* :func:`write_nuscenes_submission`: the nuScenes prediction challenge JSON, a list of
  ``Prediction(instance, sample, prediction [M, 12, 2], probabilities [M]).serialize()``
  (nuscenes-devkit 1.2, ``nuscenes/eval/prediction/data_classes.py``: ``Prediction.is_valid``
  allows at most ``MAX_NUMBER_OF_MODES`` = 25 modes; ``compute_metrics.py`` scores them against
  the 6 s future in the global frame). The devkit needs no normalisation (it only ranks the
  probabilities) and ranks with ``np.argsort`` flipped (``metrics.rank_metric_over_top_k_modes``),
  whose order of equal probabilities is the sort's own: where a tie straddles a k, its top k can
  differ from the project's.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from numbers import Integral
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import torch

from ptnet.data.sources.av2.common import import_av2
from ptnet.data.sources.base import install_hint
from ptnet.data.sources.nuscenes.source import KEYFRAME_DT
from ptnet.metrics.trajectory import rank_modes

log = logging.getLogger(__name__)

AV2_MAX_MODES = 6
"""Modes the AV2 leaderboard scores per focal track (its K = 6 metrics)."""

NUSCENES_SECONDS = 6
"""The nuScenes challenge's horizon (``"seconds"`` of the devkit's predict_2020_icra.json)."""

POPULATIONS = {"scored": ("focal", "scored"), "all": None}
"""nuScenes ``population`` -> the categories submitted (None: every row)."""

NEEDED = ("scene_id", "track_id", "mode", "probability", "x", "y", "category", "fallback")
"""The columns of the predictions table the writers read."""


class Submitted(NamedTuple):
    """One actor's submitted modes, most probable first."""

    scene_id: str
    track_id: str
    fallback: str
    trajectories: np.ndarray
    """``[K, T, 2]`` metres, world frame."""
    probabilities: np.ndarray
    """``[K]``, summing to 1."""


def _open(table: pa.Table | str | Path) -> tuple[pa.Table, str]:
    """The table (read from its parquet file if a path) and the name its errors give it.

    Raises:
        ValueError: a needed column is missing or holds nulls.
    """
    name = "predictions table" if isinstance(table, pa.Table) else str(table)
    if not isinstance(table, pa.Table):
        table = pq.read_table(table)
    missing = [column for column in NEEDED if column not in table.column_names]
    if missing:
        raise ValueError(f"{name}: missing columns {missing} (see ptnet.tasks.predict)")
    nulls = [column for column in NEEDED if table[column].null_count]
    if nulls:
        raise ValueError(f"{name}: null values in columns {nulls}")
    return table, name


def _check_dt(name: str, dt: float | None, step: float) -> None:
    if dt is not None and not np.isclose(dt, step):
        raise ValueError(f"{name}: dt={dt} s, the challenge needs data.dt={step} s")


def _check_count(setting: str, value: int, limit: int) -> int:
    """``value`` as an int, if it is a mode count from 1 to ``limit``."""
    if isinstance(value, bool) or not isinstance(value, Integral) or not 1 <= value <= limit:
        raise ValueError(f"{setting} must be a mode count from 1 to {limit}, got {value!r}")
    return int(value)


def ranked_modes(
    table: pa.Table,
    name: str,
    categories: tuple[str, ...] | None,
    max_modes: int,
    future_steps: int,
) -> list[Submitted]:
    """The first ``max_modes`` ranked modes of every actor of ``table`` (checked by
    :func:`_open`, errors naming it ``name``) whose ``category`` is in ``categories`` (None:
    every actor), in the order actors first appear.

    Raises:
        ValueError: no row is selected; a future has other than ``future_steps`` steps; an
            actor repeats a mode, has a non-finite coordinate, a probability outside [0, 1] or
            no mode of positive probability.
    """
    if categories is not None:
        table = table.filter(pc.is_in(table["category"], pa.array(categories)))
    if table.num_rows == 0:
        raise ValueError(f"{name}: no rows of category {categories}")
    scenes, tracks = table["scene_id"].to_pylist(), table["track_id"].to_pylist()

    def refuse(rows: np.ndarray, problem: str) -> None:
        if rows.size:
            scene, track = scenes[rows[0]], tracks[rows[0]]
            raise ValueError(f"{name}: track {track} of scenario {scene}: {problem}")

    for axis in ("x", "y"):
        steps = pc.list_value_length(table[axis]).to_numpy(zero_copy_only=False)
        refuse(
            np.flatnonzero(steps != future_steps),
            f"{axis} has other than the challenge's {future_steps} future steps; predict with "
            f"data.future_steps={future_steps}",
        )
    xy = np.stack(
        [
            pc.list_flatten(table[axis]).to_numpy().reshape(table.num_rows, future_steps)
            for axis in ("x", "y")
        ],
        -1,
    )
    probability = table["probability"].to_numpy().astype(float)
    mode = table["mode"].to_numpy().astype(int)
    refuse(np.flatnonzero(mode < 0), "a negative mode index")
    refuse(np.flatnonzero(~np.isfinite(xy).all((1, 2))), "non-finite coordinates")
    refuse(np.flatnonzero(~((probability >= 0) & (probability <= 1))), "probability not in [0, 1]")
    actors: dict[tuple[str, str], int] = {}
    actor = np.array(
        [actors.setdefault(key, len(actors)) for key in zip(scenes, tracks, strict=True)]
    )
    count = np.zeros((len(actors), mode.max() + 1), dtype=int)
    np.add.at(count, (actor, mode), 1)
    refuse(np.flatnonzero(count[actor, mode] > 1), "a mode appears twice")
    mask = count > 0
    probabilities = np.zeros(mask.shape)
    probabilities[actor, mode] = probability
    row = np.zeros(mask.shape, dtype=int)
    row[actor, mode] = np.arange(table.num_rows)
    # rank_modes compares values only: probabilities rank as their logarithms do.
    order = rank_modes(torch.from_numpy(probabilities), torch.from_numpy(mask)).numpy()
    order = order[:, :max_modes]
    valid = np.take_along_axis(mask, order, 1)
    ranked = np.take_along_axis(probabilities, order, 1) * valid
    total = ranked.sum(1)
    refuse(np.flatnonzero(total[actor] <= 0), "no mode of positive probability")
    rows = np.take_along_axis(row, order, 1)
    fallback = table["fallback"].to_pylist()
    return [
        Submitted(*key, fallback[rows[a, 0]], xy[rows[a, valid[a]]], ranked[a, valid[a]] / total[a])
        for a, key in enumerate(actors)
    ]


def _log_written(path: Path, submitted: list[Submitted]) -> None:
    fallbacks = Counter(actor.fallback for actor in submitted if actor.fallback)
    log.info(
        "wrote %d actors to %s (%d predicted by a fallback: %s)",
        len(submitted),
        path,
        sum(fallbacks.values()),
        dict(fallbacks),
    )


def write_av2_submission(
    table: pa.Table | str | Path, path: str | Path, top_k: int = 6, dt: float | None = None
) -> Path:
    """Write the AV2 motion-forecasting submission of ``table`` (a predictions table or its
    parquet file) to ``path``: per scenario its focal track's ``top_k`` most probable modes
    ``[K, 60, 2]`` (city frame, metres), probabilities normalised over them (module
    docstring). ``dt``: the table's step in seconds (the checkpoint's ``data.dt``), checked
    when given (the table does not record it).

    Raises:
        ValueError: ``top_k`` is not in 1..6; a scenario has no focal track or several; the
            futures are not 60 steps at 0.1 s; bad rows (:func:`ranked_modes`).
    """
    constants = import_av2("datasets.motion_forecasting.constants")
    submission = import_av2("datasets.motion_forecasting.eval.submission")
    top_k = _check_count("top_k", top_k, AV2_MAX_MODES)
    table, name = _open(table)
    _check_dt(name, dt, 1 / constants.AV2_SCENARIO_STEP_HZ)
    focal: dict[str, set[str]] = {scene: set() for scene in table["scene_id"].to_pylist()}
    for scene, track, category in zip(
        *(table[column].to_pylist() for column in ("scene_id", "track_id", "category")),
        strict=True,
    ):
        if category == "focal":
            focal[scene].add(track)
    for scene, tracks in focal.items():
        if len(tracks) != 1:
            raise ValueError(
                f"{name}: scenario {scene} has {len(tracks)} focal tracks {sorted(tracks)}, "
                f"the AV2 submission needs exactly one"
            )
    submitted = ranked_modes(table, name, ("focal",), top_k, constants.AV2_SCENARIO_PRED_TIMESTEPS)
    path = Path(path)
    submission.ChallengeSubmission(
        predictions={
            actor.scene_id: (actor.probabilities, {actor.track_id: actor.trajectories})
            for actor in submitted
        }
    ).to_parquet(path)
    _log_written(path, submitted)
    return path


def write_nuscenes_submission(
    table: pa.Table | str | Path,
    path: str | Path,
    max_modes: int = 25,
    population: str = "scored",
    dt: float | None = None,
) -> Path:
    """Write the nuScenes prediction challenge submission of ``table`` (a predictions table or
    its parquet file) to ``path``: a JSON list with one serialised devkit ``Prediction`` per
    actor, its ``max_modes`` most probable modes ``[M, 12, 2]`` (global frame, metres) first,
    probabilities normalised over them.

    Scenario ids are ``"<scene name>-<sample token>"`` and track ids instance tokens
    (:mod:`ptnet.data.sources.nuscenes.source`). ``population``: ``"scored"``, the actors of
    category ``"focal"`` or ``"scored"`` (the challenge's instances: nuScenes names no focal
    track); ``"all"``, every actor of the table. ``dt``: the table's step in seconds, checked
    when given (the table does not record it).

    Raises:
        ValueError: ``max_modes`` is not in 1..25; ``population`` is unknown; the futures are not
            12 steps at 0.5 s; a scenario id holds no sample token; bad rows
            (:func:`ranked_modes`).
    """
    try:
        from nuscenes.eval.prediction.data_classes import MAX_NUMBER_OF_MODES, Prediction
    except ImportError as error:
        raise ImportError(
            f"the nuScenes submission needs nuscenes-devkit ({error}); {install_hint('nuscenes')}"
        ) from error
    max_modes = _check_count("max_modes", max_modes, MAX_NUMBER_OF_MODES)
    if population not in POPULATIONS:
        raise ValueError(f"population must be one of {list(POPULATIONS)}, got {population!r}")
    table, name = _open(table)
    _check_dt(name, dt, KEYFRAME_DT)
    future_steps = round(NUSCENES_SECONDS / KEYFRAME_DT)
    submitted = ranked_modes(table, name, POPULATIONS[population], max_modes, future_steps)
    predictions = []
    for actor in submitted:
        scene, _, sample = actor.scene_id.rpartition("-")
        if not scene or not sample:
            raise ValueError(
                f"{name}: scenario {actor.scene_id!r} is not '<scene name>-<sample token>'"
            )
        prediction = Prediction(actor.track_id, sample, actor.trajectories, actor.probabilities)
        predictions.append(prediction.serialize())
    path = Path(path)
    path.write_text(json.dumps(predictions))
    _log_written(path, submitted)
    return path


def _scenario_files(root: Path) -> dict[str, Path]:
    """Scenario id -> ``scenario_<id>.parquet`` of every scenario folder below ``root`` (a
    split folder, or a dataset folder holding split folders)."""
    return {path.parent.name: path for path in sorted(root.rglob("scenario_*.parquet"))}


def score_av2_submission(
    path: str | Path, scenarios: str | Path, top_k: tuple[int, ...] = (1, 6)
) -> dict[str, float]:
    """The AV2 leaderboard's metrics of a submission file, computed by av2's own metric
    functions against the futures of the scenario parquets below ``scenarios`` (e.g. the
    test folder with its released futures, or an export's withheld futures).

    Per scenario and k: the first k submitted modes (``ChallengeSubmission.from_parquet``
    orders them by probability), ``compute_fde``; the min-FDE mode (the first of equal
    errors); its ``compute_ade``, ``compute_is_missed_prediction`` (2 m) and
    ``compute_brier_fde(normalize=True)``. Returns ``min_ade_k{k}``, ``min_fde_k{k}``,
    ``miss_rate_k{k}`` and ``brier_min_fde_k{k}``, means over the submitted scenarios.

    Raises:
        ValueError: a submitted scenario has no parquet below ``scenarios``, or its focal
            track's future is not recorded at all 60 steps.
    """
    metrics = import_av2("datasets.motion_forecasting.eval.metrics")
    serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
    submission = import_av2("datasets.motion_forecasting.eval.submission")
    constants = import_av2("datasets.motion_forecasting.constants")
    files = _scenario_files(Path(scenarios))
    read = submission.ChallengeSubmission.from_parquet(Path(path))
    values: dict[str, list[float]] = {}
    observed = constants.AV2_SCENARIO_OBS_TIMESTEPS
    for scenario_id, (probabilities, tracks) in sorted(read.predictions.items()):
        if scenario_id not in files:
            raise ValueError(f"{path}: scenario {scenario_id} has no parquet below {scenarios}")
        scenario = serialization.load_argoverse_scenario_parquet(files[scenario_id])
        [focal] = [t for t in scenario.tracks if t.track_id == scenario.focal_track_id]
        future = {s.timestep: s.position for s in focal.object_states if s.timestep >= observed}
        steps = range(observed, constants.AV2_SCENARIO_TOTAL_TIMESTEPS)
        if any(step not in future for step in steps):
            raise ValueError(
                f"{files[scenario_id]}: focal track {focal.track_id}'s future is not recorded "
                f"at every step {steps.start}..{steps.stop - 1}"
            )
        truth = np.array([future[step] for step in steps], dtype=float)
        trajectories = np.asarray(tracks[scenario.focal_track_id], dtype=float)
        for k in top_k:
            forecasts, p = trajectories[:k], np.asarray(probabilities[:k], dtype=float)
            best = int(np.argmin(metrics.compute_fde(forecasts, truth)))
            scored = {
                "min_ade": metrics.compute_ade(forecasts, truth)[best],
                "min_fde": metrics.compute_fde(forecasts, truth)[best],
                "miss_rate": metrics.compute_is_missed_prediction(forecasts, truth)[best],
                "brier_min_fde": metrics.compute_brier_fde(forecasts, truth, p, True)[best],
            }
            for name, value in scored.items():
                values.setdefault(f"{name}_k{k}", []).append(float(value))
    return {key: float(np.mean(value)) for key, value in values.items()}


def score_nuscenes_submission(
    path: str | Path, root: str | Path, version: str, top_k: tuple[int, ...] = (1, 5, 10)
) -> dict[str, float]:
    """The nuScenes prediction challenge's metrics of a submission file, by the devkit's own
    ``compute_metrics`` (``MinADEK``, ``MinFDEK``, ``MissRateTopK`` at 2 m, each averaged over
    the predictions by ``RowMean``) against the futures of the nuScenes tables at ``root`` /
    ``version``. Returns ``min_ade_k{k}``, ``min_fde_k{k}`` and ``miss_rate_k{k}``."""
    from nuscenes import NuScenes
    from nuscenes.eval.prediction import metrics
    from nuscenes.eval.prediction.compute_metrics import compute_metrics
    from nuscenes.eval.prediction.config import PredictionConfig
    from nuscenes.prediction import PredictHelper

    ks = list(top_k)
    names = {"MinADEK": "min_ade", "MinFDEK": "min_fde", "MissRateTopK_2.0": "miss_rate"}
    config = PredictionConfig(
        [
            metrics.MinADEK(ks, [metrics.RowMean()]),
            metrics.MinFDEK(ks, [metrics.RowMean()]),
            metrics.MissRateTopK(ks, [metrics.RowMean()], tolerance=2.0),
        ],
        seconds=NUSCENES_SECONDS,
        frequency=round(1 / KEYFRAME_DT),
    )
    helper = PredictHelper(NuScenes(version, dataroot=str(root), verbose=False))
    computed = compute_metrics(json.loads(Path(path).read_text()), helper, config)
    return {
        f"{names[metric]}_k{k}": float(value)
        for metric, aggregated in computed.items()
        for k, value in zip(ks, aggregated["RowMean"], strict=True)
    }
