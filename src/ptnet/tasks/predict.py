"""Predictions from a trained checkpoint: a columnar file and a figure per scene.

``python train.py task=predict ckpt_path=<checkpoint> [data=...] [model=...]`` predicts every
actor sample of the dataset (all splits, or ``predict.split``) and writes, under the run dir,
``predictions.parquet`` with one row per (actor, mode) in the world frame, and
``scenes/<scene id>.png`` for the first ``predict.max_figures`` scenes.
:func:`predict_scenarios` does the same for scenarios in memory and returns the table.

Columns: ``scene_id``, ``log_id``, ``track_id``, ``sample`` (row of the sample set), ``mode``,
``probability``, ``goal_index`` (-1 for nets without goals), ``x``, ``y``, ``heading``
(lists over the T future steps, metres and radians, world frame), ``speed`` (m/s, null for
nets that predict positions only), ``origin_x``, ``origin_y``, ``yaw`` (the actor's current
pose). Invalid (padded) modes are left out.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from ptnet.data.batch import Batch
from ptnet.data.geometry import from_frame, to_frame
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.store import SampleSet
from ptnet.data.scenario import Scenario
from ptnet.lit_module import TrajectoryModule
from ptnet.threads import set_threads
from ptnet.viz.plots import ActorPrediction, plot_scenes

log = logging.getLogger(__name__)


def load_module(cfg: DictConfig, ckpt_path: str | Path) -> TrajectoryModule:
    """The model of ``cfg.model`` with the weights of ``ckpt_path``.

    Raises:
        FileNotFoundError: no checkpoint there.
        ValueError: the checkpoint was built with other model settings (another net, other
            sizes); the message lists what differs.
    """
    path = Path(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(f"ckpt_path: no checkpoint file at {path}")
    module = instantiate(cfg.model.module)
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    stored_net = checkpoint.get("net_class")
    own_net = type(module.net).__name__
    if stored_net is not None and stored_net != own_net:
        raise ValueError(
            f"checkpoint {path} holds a {stored_net}, but model={cfg.model.name} builds a "
            f"{own_net}: pass the model= the checkpoint was trained with"
        )
    state, own = checkpoint["state_dict"], module.state_dict()
    for key, value in state.items():  # data-derived buffers (anchors, sets) start empty
        if key in own and own[key].numel() == 0 and value.numel() > 0:
            owner, _, name = key.rpartition(".")
            module.get_submodule(owner).register_buffer(name, value.clone())
    own = module.state_dict()
    problems = [f"missing {key}" for key in sorted(own.keys() - state.keys())]
    problems += [f"unexpected {key}" for key in sorted(state.keys() - own.keys())]
    problems += [
        f"{key}: checkpoint {tuple(state[key].shape)} vs model {tuple(own[key].shape)}"
        for key in sorted(own.keys() & state.keys())
        if state[key].shape != own[key].shape
    ]
    if problems:
        raise ValueError(
            f"checkpoint {path} was built with other model settings than model="
            f"{cfg.model.name} here ({len(problems)} difference(s): {'; '.join(problems[:6])}"
            f"{' ...' if len(problems) > 6 else ''}); pass the settings it was trained with"
        )
    module.load_state_dict(state)
    return module.eval()


def prediction_table(module: TrajectoryModule, samples: SampleSet, batch_size: int = 256):
    """Predict every sample of ``samples``; returns a ``pyarrow.Table`` (module docstring)."""
    import pyarrow as pa

    columns: dict[str, list] = {name: [] for name in COLUMNS}
    for start in range(0, len(samples), batch_size):
        index = torch.arange(start, min(start + batch_size, len(samples)))
        batch = Batch.from_tensors(samples.tensors, index).trim_goals()
        with torch.no_grad():
            prediction = module.net(batch)
        origin, yaw = batch.origin.double().numpy(), batch.yaw.double().numpy()
        world = from_frame(
            prediction.trajectories.double().numpy(), origin[:, None, None], yaw[:, None, None]
        )
        headings = None if prediction.headings is None else prediction.headings.double().numpy()
        speeds = None if prediction.speeds is None else prediction.speeds.numpy()
        probabilities = prediction.probabilities().numpy()
        goals = None if prediction.goal_index is None else prediction.goal_index.numpy()
        scenes = batch.scene.numpy()
        for a, m in zip(*np.nonzero(prediction.mode_mask.numpy()), strict=True):
            scene = int(scenes[a])
            columns["scene_id"].append(samples.scene_ids[scene])
            columns["log_id"].append(samples.log_ids[scene])
            columns["track_id"].append(samples.track_ids[start + a])
            columns["sample"].append(start + int(a))
            columns["mode"].append(int(m))
            columns["probability"].append(float(probabilities[a, m]))
            columns["goal_index"].append(-1 if goals is None else int(goals[a, m]))
            columns["x"].append(world[a, m, :, 0].tolist())
            columns["y"].append(world[a, m, :, 1].tolist())
            columns["heading"].append(
                [] if headings is None else (headings[a, m] + yaw[a]).tolist()
            )
            columns["speed"].append(None if speeds is None else speeds[a, m].tolist())
            columns["origin_x"].append(float(origin[a, 0]))
            columns["origin_y"].append(float(origin[a, 1]))
            columns["yaw"].append(float(yaw[a]))
    return pa.table(columns)


COLUMNS = (
    "scene_id",
    "log_id",
    "track_id",
    "sample",
    "mode",
    "probability",
    "goal_index",
    "x",
    "y",
    "heading",
    "speed",
    "origin_x",
    "origin_y",
    "yaw",
)


def predict_scenarios(
    module: TrajectoryModule,
    scenarios: Iterable[Scenario],
    samples: SampleConfig,
    history_steps: int,
    future_steps: int,
    dt: float,
):
    """Predictions (a ``pyarrow.Table``, module docstring) for scenarios in memory, built with
    the sample settings the model was trained with (``cfg.data.samples`` and the time grid).

    Only the history is used: the scenarios may end at their current step, and every actor of
    a predicted type with a complete history is predicted (parked ones too)."""
    sample_set = build_samples(
        list(scenarios), samples, history_steps, future_steps, dt, with_future=False
    )
    return prediction_table(module, sample_set)


def scene_figures(table, samples: SampleSet, directory: Path, max_figures: int) -> list[Path]:
    """One figure per scene (up to ``max_figures``): lanes, histories, ground truth, modes."""
    directory.mkdir(parents=True, exist_ok=True)
    rows = table.to_pydict()
    by_scene: dict[str, dict[int, list[int]]] = {}
    for row, (scene, sample) in enumerate(zip(rows["scene_id"], rows["sample"], strict=True)):
        by_scene.setdefault(scene, {}).setdefault(sample, []).append(row)
    scene_index = {name: i for i, name in enumerate(samples.scene_ids)}
    paths = []
    for scene, actors in list(by_scene.items())[:max_figures]:
        drawn = []
        for sample, modes in actors.items():
            origin = samples.tensors["origin"][sample].double().numpy()
            yaw = float(samples.tensors["yaw"][sample])
            world = np.stack([np.stack([rows["x"][r], rows["y"][r]], -1) for r in modes])
            local = to_frame(world, origin, yaw)
            drawn.append(
                ActorPrediction(
                    origin=origin,
                    yaw=yaw,
                    history=samples.tensors["history"][sample].numpy(),
                    future=samples.tensors["future"][sample].numpy(),
                    trajectories=local,
                    probabilities=np.array([rows["probability"][r] for r in modes]),
                    accelerations=None,
                    gt_speed=samples.tensors["future_speed"][sample].numpy(),
                    current_speed=float(samples.tensors["current_speed"][sample]),
                )
            )
        name = "".join(c if c.isalnum() or c in "-_" else "_" for c in scene)
        lanes = samples.scene_lanes[scene_index[scene]]
        paths.append(plot_scenes([(scene, lanes, drawn)], directory / f"{name}.png"))
    return paths


def run_predict(cfg: DictConfig) -> Path:
    """The ``task=predict`` job: predictions of every sample (or ``cfg.predict.split``) of
    ``cfg.data`` by the checkpoint ``cfg.ckpt_path``; returns the parquet file."""
    import pyarrow.parquet as pq

    if cfg.get("ckpt_path") in (None, "last"):
        raise ValueError("task=predict needs ckpt_path=<checkpoint file>")
    log.info("intra-op threads: %d", set_threads(cfg.get("threads")))
    module = load_module(cfg, cfg.ckpt_path)
    datamodule = instantiate(cfg.data)
    datamodule.setup()
    samples = datamodule.sample_set
    split = cfg.predict.get("split")
    if split is not None:
        if split not in datamodule.split_indices:
            raise ValueError(f"predict.split must be train, val, test or null, got {split!r}")
        samples = samples.subset(datamodule.split_indices[split])
    table = prediction_table(module, samples, batch_size=cfg.data.eval_batch_size)
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / "predictions.parquet"
    pq.write_table(table, path)
    figures = scene_figures(table, samples, output_dir / "scenes", cfg.predict.max_figures)
    log.info(
        "predicted %d actors (%d rows) into %s; %d scene figures in %s",
        len(samples),
        table.num_rows,
        path,
        len(figures),
        output_dir / "scenes",
    )
    return path
