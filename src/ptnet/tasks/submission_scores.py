"""Scores of challenge submission files, computed by the benchmarks' own code against the
scenarios' futures: the check that a file :mod:`ptnet.tasks.submission` writes scores as our
metrics say (AV2 single- and multi-agent, nuScenes)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ptnet.data.sources.av2.common import import_av2
from ptnet.data.sources.nuscenes.source import KEYFRAME_DT
from ptnet.tasks.submission import NUSCENES_SECONDS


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


def score_av2_multi_agent_submission(path: str | Path, scenarios: str | Path) -> dict[str, float]:
    """The AV2 multi-agent benchmark's metrics of a multi-world submission file, computed by
    av2's own ``compute_world_*`` functions against the futures of the scenario parquets below
    ``scenarios``, for the K worlds submitted (``from_parquet`` orders them by probability).

    Per scenario: the world of lowest ``compute_world_fde`` (the first of equal ones, the
    leaderboard's best world, :mod:`ptnet.metrics.multi_agent`); its ``compute_world_ade``,
    ``compute_world_brier_fde`` (the submitted world probabilities) and the share of its
    actors that ``compute_world_misses`` (2 m) and ``compute_world_collisions`` (1 m) flag;
    whether any of its actors, and any actor of each world, collides. Returns
    ``min_ade_k{K}``, ``min_fde_k{K}``, ``brier_min_fde_k{K}``, ``miss_rate_k{K}``,
    ``collision_rate_k{K}``, ``collision_rate_all_worlds_k{K}`` and
    ``actor_collision_rate_k{K}``, means over the submitted scenarios.

    Raises:
        ValueError: a submitted scenario has no parquet below ``scenarios``, a submitted track
            is not in it or its future is not recorded at all 60 steps.
    """
    metrics = import_av2("datasets.motion_forecasting.eval.metrics")
    serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
    submission = import_av2("datasets.motion_forecasting.eval.submission")
    constants = import_av2("datasets.motion_forecasting.constants")
    files = _scenario_files(Path(scenarios))
    read = submission.ChallengeSubmission.from_parquet(Path(path))
    observed = constants.AV2_SCENARIO_OBS_TIMESTEPS
    steps = range(observed, constants.AV2_SCENARIO_TOTAL_TIMESTEPS)
    values: dict[str, list[float]] = {}
    for scenario_id, (probabilities, tracks) in sorted(read.predictions.items()):
        if scenario_id not in files:
            raise ValueError(f"{path}: scenario {scenario_id} has no parquet below {scenarios}")
        scenario = serialization.load_argoverse_scenario_parquet(files[scenario_id])
        futures = {
            track.track_id: {s.timestep: s.position for s in track.object_states}
            for track in scenario.tracks
        }
        truth = []
        for track_id in tracks:
            future = futures.get(track_id, {})
            if any(step not in future for step in steps):
                raise ValueError(
                    f"{files[scenario_id]}: submitted track {track_id}'s future is not "
                    f"recorded at every step {steps.start}..{steps.stop - 1}"
                )
            truth.append([future[step] for step in steps])
        worlds = np.stack([np.asarray(t, dtype=float) for t in tracks.values()])  # [M, K, T, 2]
        gt = np.asarray(truth, dtype=float)
        p = np.asarray(probabilities, dtype=float)
        world_fde = metrics.compute_world_fde(worlds, gt)
        best = int(np.argmin(world_fde))
        collided = metrics.compute_world_collisions(worlds)  # [M, K]
        scored = {
            "min_ade": metrics.compute_world_ade(worlds, gt)[best],
            "min_fde": world_fde[best],
            "brier_min_fde": metrics.compute_world_brier_fde(worlds, gt, p, normalize=True)[best],
            "miss_rate": metrics.compute_world_misses(worlds, gt)[:, best].mean(),
            "collision_rate": float(collided[:, best].any()),
            "collision_rate_all_worlds": collided.any(0).mean(),
            "actor_collision_rate": collided[:, best].mean(),
        }
        for key, value in scored.items():
            values.setdefault(f"{key}_k{len(p)}", []).append(float(value))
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
