"""Challenge submission files from a predictions table, written by the benchmarks' own classes.

The table is the one :mod:`ptnet.tasks.predict` writes (one row per actor and valid mode, the
world frame), with its ``category`` (``"focal"``, ``"scored"`` or ``""``) and ``fallback``
columns. An actor is a (``scene_id``, ``track_id``) pair; its modes are ranked by
:func:`~ptnet.metrics.trajectory.rank_modes` (descending probability, the lower ``mode`` first
among equal ones), the first K are submitted in that order, and their probabilities are
divided by their sum. K (``modes``) is the checkpoint suite's
:attr:`~ptnet.metrics.leaderboards.BenchmarkSuite.modes`, its largest k.

**Complete or nothing.** Every writer takes the tracks the benchmark scores in every scenario
of the predicted split (:data:`ScoredTracks`, listed from the dataset itself, e.g.
:meth:`ptnet.data.sources.av2.Av2MotionSource.scored_tracks`) and, before writing anything,
refuses (``ValueError`` naming the first offender and the counts) a submission that misses a
scenario or a scored track, holds an actor with other than K modes (a net or fallback
predictor that gives fewer: the leaderboards score K = 6 or 10 modes, and the multi-agent
worlds need a rank-k mode of every track) or a non-finite coordinate.

* :func:`write_av2_submission`: the Argoverse 2 motion-forecasting parquet through
  ``ChallengeSubmission.to_parquet`` (av2 0.3.6, ``av2/datasets/motion_forecasting/eval/
  submission.py``): the focal track of each scenario, its K best modes ``[K, 60, 2]`` in the
  city frame. ``ChallengeSubmission.__post_init__`` requires trajectories of shape
  ``(K, AV2_SCENARIO_PRED_TIMESTEPS, 2)``, K probabilities per scenario (shared by its tracks:
  here the focal one's) and those summing to 1 (``np.isclose``), hence the normalisation over
  the K submitted modes. The class sets no upper bound; the leaderboard scores K = 6, so K may
  not exceed :data:`AV2_MAX_MODES`. ``from_parquet`` sorts the rows by probability again, in
  no fixed order among equal ones (which changes no metric: tied modes carry the same
  probability).
* :func:`write_av2_multi_agent_submission`: the AV2 multi-agent (multi-world) challenge's
  parquet, through the same class: every focal and scored track of each scenario, K worlds,
  world k holding each track's rank-k mode, with one probability per world shared by the
  scenario's tracks: the normalised product of the tracks' mode probabilities
  (:mod:`ptnet.metrics.multi_agent`, whose ``test/multi_agent/`` metrics it reproduces). Here
  ties matter: ``from_parquet`` sorts all rows by probability with pandas' default, unstable
  sort and then groups them by track, so worlds of equal probability could come back in
  another order for each track, mixing worlds. Each world's probability therefore gets
  ``(K - 1 - k) * TIE_BREAK`` (:data:`TIE_BREAK`, 1e-12) before the normalisation: strictly
  decreasing, and within 1e-11 of the metrics' value.
* :func:`write_nuscenes_submission`: the nuScenes prediction challenge JSON, a list of
  ``Prediction(instance, sample, prediction [K, 12, 2], probabilities [K]).serialize()``
  (nuscenes-devkit 1.2, ``nuscenes/eval/prediction/data_classes.py``: ``Prediction.is_valid``
  allows at most ``MAX_NUMBER_OF_MODES`` = 25 modes; ``compute_metrics.py`` scores them against
  the 6 s future in the global frame). K is the suite's largest k, 10: the challenge reports
  k = 1, 5, 10, and its ``OffRoadRate`` is over every submitted mode, as the suite's
  ``off_road_rate`` is over these K. The devkit needs no normalisation (it only ranks the
  probabilities) and ranks with ``np.argsort`` flipped (``metrics.rank_metric_over_top_k_modes``),
  whose order of equal probabilities is the sort's own: where a tie straddles a k, its top k can
  differ from the project's.

The benchmarks' own scores of these files: :mod:`ptnet.tasks.submission_scores`.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import torch

from ptnet.config_checks import require_count
from ptnet.data.sources.av2.common import import_av2
from ptnet.data.sources.base import install_hint
from ptnet.data.sources.nuscenes.source import KEYFRAME_DT
from ptnet.metrics.multi_agent import world_log_probabilities
from ptnet.metrics.trajectory import rank_modes

log = logging.getLogger(__name__)

AV2_MAX_MODES = 6
"""Modes the AV2 leaderboards score per track (their K = 6 metrics)."""

NUSCENES_MODES = 10
"""The nuScenes challenge's largest k (``k_to_report`` 1, 5, 10 of predict_2020_icra.json)."""

TIE_BREAK = 1e-12
"""Added ``K - 1 - k`` times to world k's probability in the multi-agent submission (module
docstring)."""

ScoredTracks = Mapping[str, Mapping[str, str]]
"""Scenario id -> track id -> its category (``"focal"`` or ``"scored"``,
:data:`~ptnet.data.samples.population.CATEGORIES`): every track a benchmark scores in every
scenario of a split."""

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
            raise ValueError(
                f"{name}: track {track} of scenario {scene}: {problem} ({rows.size} of the "
                f"{len(scenes)} rows); no file written"
            )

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


def check_complete(
    submitted: list[Submitted], scored: Mapping[str, Collection[str]], modes: int, name: str
) -> None:
    """Refuse an incomplete submission (module docstring): ``submitted`` must hold every
    scenario and track of ``scored`` (scenario id -> the track ids to submit), every actor
    with exactly ``modes`` modes. Errors name ``name``, the first offender in ``scored``'s
    order (or ``submitted``'s) and the counts.

    Raises:
        ValueError: a scenario or a track is missing, or an actor has other than ``modes``
            modes.
    """
    present: dict[str, set[str]] = {}
    for actor in submitted:
        present.setdefault(actor.scene_id, set()).add(actor.track_id)
    missing = [scene for scene in scored if scene not in present]
    if missing:
        raise ValueError(
            f"{name}: {len(missing)} of the split's {len(scored)} scenarios have no prediction, "
            f"the first: scenario {missing[0]}; no file written (predict every scenario of the "
            f"split: check summary.txt for skipped scenarios)"
        )
    lost = [
        (scene, track)
        for scene, tracks in scored.items()
        for track in tracks
        if track not in present[scene]
    ]
    if lost:
        total = sum(len(tracks) for tracks in scored.values())
        scene, track = lost[0]
        raise ValueError(
            f"{name}: {len(lost)} of the {total} scored tracks have no prediction, the first: "
            f"track {track} of scenario {scene}; no file written (is it observed at the "
            f"current step? see summary.txt)"
        )
    short = [actor for actor in submitted if len(actor.probabilities) != modes]
    if short:
        actor = short[0]
        raise ValueError(
            f"{name}: {len(short)} of the {len(submitted)} submitted tracks have other than "
            f"K = {modes} modes, the first: track {actor.track_id} of scenario "
            f"{actor.scene_id} with {len(actor.probabilities)} valid modes"
            f"{f' (fallback {actor.fallback})' if actor.fallback else ''}; no file written "
            f"(predict with a net that gives every actor K modes, and map the fallback reasons "
            f"to model: model.module.fallback)"
        )


def world_probabilities(actors: list[Submitted]) -> np.ndarray:
    """``[K]`` probabilities of the K worlds of one scenario's ``actors`` (each with K modes):
    the normalised product of their rank-k probabilities
    (:func:`~ptnet.metrics.multi_agent.world_log_probabilities`), each world k raised by
    ``(K - 1 - k)`` :data:`TIE_BREAK` and normalised again, so that they strictly decrease
    (module docstring)."""
    with np.errstate(divide="ignore"):  # a mode of probability 0 has log-probability -inf
        log_probs = torch.from_numpy(np.log(np.stack([a.probabilities for a in actors])))
    scene = torch.zeros(len(actors), dtype=torch.long)
    probabilities = world_log_probabilities(log_probs, scene, 1)[0].exp().numpy()
    worlds = len(probabilities)
    probabilities = probabilities + TIE_BREAK * np.arange(worlds - 1, -1, -1)
    return probabilities / probabilities.sum()


def _log_written(path: Path, submitted: list[Submitted]) -> None:
    fallbacks = Counter(actor.fallback for actor in submitted if actor.fallback)
    log.info(
        "wrote %d actors to %s (%d predicted by a fallback: %s)",
        len(submitted),
        path,
        sum(fallbacks.values()),
        dict(fallbacks),
    )


def _tracks_of(scored: ScoredTracks, categories: tuple[str, ...]) -> dict[str, list[str]]:
    """Scenario id -> its tracks of ``scored`` whose category is in ``categories``."""
    return {
        scene: [track for track, category in tracks.items() if category in categories]
        for scene, tracks in scored.items()
    }


def write_av2_submission(
    table: pa.Table | str | Path,
    path: str | Path,
    *,
    scored: ScoredTracks,
    modes: int = AV2_MAX_MODES,
    dt: float | None = None,
) -> Path:
    """Write the AV2 motion-forecasting submission of ``table`` (a predictions table or its
    parquet file) to ``path``: per scenario its focal track's ``modes`` (K) most probable modes
    ``[K, 60, 2]`` (city frame, metres), probabilities normalised over them (module
    docstring). ``scored``: the benchmark's tracks of the split, of which the focal ones must
    all be submitted. ``dt``: the table's step in seconds (the checkpoint's ``data.dt``),
    checked when given (the table does not record it).

    Raises:
        ValueError: ``modes`` is not in 1..6; a scenario has no focal track or several; the
            futures are not 60 steps at 0.1 s; bad rows (:func:`ranked_modes`); an incomplete
            submission (:func:`check_complete`). No file is written then.
    """
    constants = import_av2("datasets.motion_forecasting.constants")
    submission = import_av2("datasets.motion_forecasting.eval.submission")
    modes = require_count("modes", modes, 1, AV2_MAX_MODES, "mode count")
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
    submitted = ranked_modes(table, name, ("focal",), modes, constants.AV2_SCENARIO_PRED_TIMESTEPS)
    check_complete(submitted, _tracks_of(scored, ("focal",)), modes, name)
    path = Path(path)
    submission.ChallengeSubmission(
        predictions={
            actor.scene_id: (actor.probabilities, {actor.track_id: actor.trajectories})
            for actor in submitted
        }
    ).to_parquet(path)
    _log_written(path, submitted)
    return path


def write_av2_multi_agent_submission(
    table: pa.Table | str | Path,
    path: str | Path,
    *,
    scored: ScoredTracks,
    modes: int = AV2_MAX_MODES,
    dt: float | None = None,
) -> Path:
    """Write the AV2 multi-agent (multi-world) submission of ``table`` (a predictions table or
    its parquet file) to ``path``: per scenario ``modes`` (K) worlds, world k holding every
    focal and scored track's rank-k mode ``[60, 2]`` (city frame, metres), with one
    probability per world (:func:`world_probabilities`; module docstring). ``scored``: the
    benchmark's tracks of the split, all of which must be submitted. ``dt`` as in
    :func:`write_av2_submission`.

    Raises:
        ValueError: ``modes`` is not in 1..6; the futures are not 60 steps at 0.1 s; bad rows
            (:func:`ranked_modes`); an incomplete submission (:func:`check_complete`). No file
            is written then.
    """
    constants = import_av2("datasets.motion_forecasting.constants")
    submission = import_av2("datasets.motion_forecasting.eval.submission")
    modes = require_count("modes", modes, 1, AV2_MAX_MODES, "mode count")
    table, name = _open(table)
    _check_dt(name, dt, 1 / constants.AV2_SCENARIO_STEP_HZ)
    submitted = ranked_modes(
        table, name, ("focal", "scored"), modes, constants.AV2_SCENARIO_PRED_TIMESTEPS
    )
    check_complete(submitted, _tracks_of(scored, ("focal", "scored")), modes, name)
    scenes: dict[str, list[Submitted]] = {}
    for actor in submitted:
        scenes.setdefault(actor.scene_id, []).append(actor)
    path = Path(path)
    submission.ChallengeSubmission(
        predictions={
            scene: (
                world_probabilities(actors),
                {actor.track_id: actor.trajectories for actor in actors},
            )
            for scene, actors in scenes.items()
        }
    ).to_parquet(path)
    _log_written(path, submitted)
    return path


def write_nuscenes_submission(
    table: pa.Table | str | Path,
    path: str | Path,
    *,
    scored: ScoredTracks,
    modes: int = NUSCENES_MODES,
    population: str = "scored",
    dt: float | None = None,
) -> Path:
    """Write the nuScenes prediction challenge submission of ``table`` (a predictions table or
    its parquet file) to ``path``: a JSON list with one serialised devkit ``Prediction`` per
    actor, its ``modes`` (K) most probable modes ``[K, 12, 2]`` (global frame, metres) first,
    probabilities normalised over them.

    Scenario ids are ``"<scene name>-<sample token>"`` and track ids instance tokens
    (:mod:`ptnet.data.sources.nuscenes.source`). ``scored``: the challenge's instances of the
    split, all of which must be submitted. ``population``: ``"scored"``, the actors of category
    ``"focal"`` or ``"scored"`` (the challenge's instances: nuScenes names no focal track);
    ``"all"``, every actor of the table (each with K modes too). ``dt``: the table's step in
    seconds, checked when given (the table does not record it).

    Raises:
        ValueError: ``modes`` is not in 1..25; ``population`` is unknown; the futures are not
            12 steps at 0.5 s; a scenario id holds no sample token; bad rows
            (:func:`ranked_modes`); an incomplete submission (:func:`check_complete`). No file
            is written then.
    """
    try:
        from nuscenes.eval.prediction.data_classes import MAX_NUMBER_OF_MODES, Prediction
    except ImportError as error:
        raise ImportError(
            f"the nuScenes submission needs nuscenes-devkit ({error}); {install_hint('nuscenes')}"
        ) from error
    modes = require_count("modes", modes, 1, MAX_NUMBER_OF_MODES, "mode count")
    if population not in POPULATIONS:
        raise ValueError(f"population must be one of {list(POPULATIONS)}, got {population!r}")
    table, name = _open(table)
    _check_dt(name, dt, KEYFRAME_DT)
    future_steps = round(NUSCENES_SECONDS / KEYFRAME_DT)
    submitted = ranked_modes(table, name, POPULATIONS[population], modes, future_steps)
    check_complete(submitted, _tracks_of(scored, ("focal", "scored")), modes, name)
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
