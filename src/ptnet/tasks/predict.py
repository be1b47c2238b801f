"""Predictions from a trained checkpoint: a columnar file and a figure per scene.

``python predict.py ckpt_path=<checkpoint> [data=...]`` rebuilds the model from the
checkpoint's stored config (:mod:`ptnet.checkpoint`), builds the samples of the dataset with
the checkpoint's sample settings, predicts every actor sample (all splits, or
``predict.split``) through ``Trainer.predict`` (on a GPU when there is one) and writes, under
the run dir, ``predictions.parquet`` with one row per (actor, mode) in the world frame, and
``scenes/<scene id>.png`` for the first ``predict.max_figures`` scenes.
:func:`predict_scenarios` does the same for scenarios in memory and returns the table.

Columns: ``scene_id``, ``log_id``, ``track_id``, ``sample`` (row of the sample set), ``mode``,
``probability``, ``goal_index`` (-1 for nets without goals), ``x``, ``y``, ``heading``
(lists over the T future steps, metres and radians, world frame), ``speed`` (m/s, null for
nets that predict positions only), ``origin_x``, ``origin_y``, ``yaw`` (the actor's current
pose), ``category`` (``"focal"``, ``"scored"`` or ``""``: the track's role in its dataset,
:data:`~ptnet.data.samples.population.CATEGORIES`) and ``fallback`` (``""`` where the model
predicted the actor, else the reason a fallback predictor did:
:data:`~ptnet.contracts.fallback.FALLBACK_REASONS`). Invalid (padded) modes are left out.

The actors are the evaluated population of the data (``data.samples.population``) whether
their future is recorded or not, so a split whose futures are withheld is predicted too;
``predict.submission`` also writes the benchmark's submission file
(:mod:`ptnet.tasks.submission`).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import BasePredictionWriter
from omegaconf import DictConfig
from torch.utils.data import DataLoader

from ptnet.checkpoint import load_checkpoint, use_checkpoint_samples
from ptnet.contracts.fallback import FALLBACK_REASONS
from ptnet.data.datamodule import ordered_loader
from ptnet.data.geometry import from_frame, to_frame
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.population import CATEGORIES
from ptnet.data.samples.store import SampleSet
from ptnet.data.scenario import Scenario
from ptnet.lit_module import TrajectoryModule
from ptnet.runtime import hydra_entry, open_task
from ptnet.tasks.submission import (
    write_av2_multi_agent_submission,
    write_av2_submission,
    write_nuscenes_submission,
)
from ptnet.viz.plots import ActorPrediction, plot_scenes

log = logging.getLogger(__name__)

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
    "category",
    "fallback",
)
SUBMISSIONS = {
    "av2": ("submission_av2.parquet", write_av2_submission),
    "av2_multi_agent": ("submission_av2_multi_agent.parquet", write_av2_multi_agent_submission),
    "nuscenes": ("submission_nuscenes.json", write_nuscenes_submission),
}
"""``predict.submission`` -> the file written beside the predictions and its writer."""


def run_prediction(trainer: L.Trainer, module: TrajectoryModule, loader: DataLoader) -> None:
    """``trainer.predict`` into the trainer's :class:`PredictionWriter`, without Lightning's
    warning that it cannot infer batch indices: the writer numbers the samples itself, in the
    loader's fixed order."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Couldn't infer the batch indices")
        trainer.predict(module, dataloaders=loader, return_predictions=False)


class PredictionWriter(BasePredictionWriter):
    """Collects the outputs of :meth:`TrajectoryModule.predict_step` into the prediction
    table (module docstring), ``table`` once prediction ends; with an ``output_dir`` it also
    writes ``<output_dir>/predictions.parquet`` and the figures of the first ``max_figures``
    scenes (None: every scene) into ``<output_dir>/scenes/``.

    Args:
        samples: what the predict loader yields, in its order: its ``i``-th sample is row
            ``i`` of ``samples`` (see :func:`ordered_loader`).
    """

    def __init__(
        self, samples: SampleSet, output_dir: Path | None = None, max_figures: int | None = 0
    ):
        super().__init__(write_interval="batch")
        self.samples = samples
        self.output_dir = output_dir
        self.max_figures = max_figures
        self.columns: dict[str, list] = {}
        self.predicted = 0
        self.table = None

    def on_predict_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.world_size > 1:
            raise ValueError(
                f"prediction runs in one process ({trainer.world_size} here): the sample "
                f"column follows the loader's order; set trainer.devices=1"
            )
        self.columns = {name: [] for name in COLUMNS}
        self.predicted = 0

    def write_on_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        prediction: dict[str, torch.Tensor | None],
        batch_indices,
        batch,
        batch_idx: int,
        dataloader_idx: int,
    ) -> None:
        origin, yaw = prediction["origin"].double().numpy(), prediction["yaw"].double().numpy()
        world = from_frame(
            prediction["trajectories"].double().numpy(), origin[:, None, None], yaw[:, None, None]
        )
        headings, speeds, goals = (
            None if prediction[key] is None else prediction[key].numpy()
            for key in ("headings", "speeds", "goal_index")
        )
        probabilities = prediction["probabilities"].numpy()
        scenes = prediction["scene"].numpy()
        fallback = prediction["fallback"].numpy()
        categories = self.samples.tensors["category"]
        columns, start = self.columns, self.predicted
        for a, m in zip(*np.nonzero(prediction["mode_mask"].numpy()), strict=True):
            scene = int(scenes[a])
            columns["scene_id"].append(self.samples.scene_ids[scene])
            columns["log_id"].append(self.samples.log_ids[scene])
            columns["track_id"].append(self.samples.track_ids[start + a])
            columns["sample"].append(start + int(a))
            columns["mode"].append(int(m))
            columns["probability"].append(float(probabilities[a, m]))
            columns["goal_index"].append(-1 if goals is None else int(goals[a, m]))
            columns["x"].append(world[a, m, :, 0].tolist())
            columns["y"].append(world[a, m, :, 1].tolist())
            columns["heading"].append(
                [] if headings is None else (headings[a, m].astype(float) + yaw[a]).tolist()
            )
            columns["speed"].append(None if speeds is None else speeds[a, m].tolist())
            columns["origin_x"].append(float(origin[a, 0]))
            columns["origin_y"].append(float(origin[a, 1]))
            columns["yaw"].append(float(yaw[a]))
            columns["category"].append(CATEGORIES[int(categories[start + a])])
            columns["fallback"].append(FALLBACK_REASONS[int(fallback[a])])
        self.predicted += len(yaw)

    def on_predict_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.table = pa.table(self.columns)
        if self.output_dir is None:
            return
        self.output_dir.mkdir(parents=True, exist_ok=True)
        path = self.output_dir / "predictions.parquet"
        pq.write_table(self.table, path)
        scenes = self.output_dir / "scenes"
        figures = scene_figures(self.table, self.samples, scenes, self.max_figures)
        log.info(
            "predicted %d actors (%d rows) into %s; %d scene figures in %s",
            self.predicted,
            self.table.num_rows,
            path,
            len(figures),
            scenes,
        )


def predict_scenarios(
    module: TrajectoryModule,
    scenarios: Iterable[Scenario],
    data: Mapping,
    batch_size: int = 256,
    accelerator: str = "auto",
):
    """Predictions (a ``pyarrow.Table``, module docstring) for scenarios in memory, built with
    the sample settings the model was trained with: ``data`` is the ``"data"`` entry of the
    checkpoint's config (``samples``, ``history_steps``, ``future_steps``, ``dt``; see
    :func:`ptnet.checkpoint.load_checkpoint`).

    Only the history is used: the scenarios may end at their current step, and the evaluated
    population of the sample settings is predicted (``samples.population``, chosen from the
    history alone)."""
    samples = build_samples(
        list(scenarios),
        instantiate(data["samples"]),
        data["history_steps"],
        data["future_steps"],
        data["dt"],
        with_future=False,
    )
    writer = PredictionWriter(samples)
    trainer = L.Trainer(
        accelerator=accelerator,
        devices=1,
        logger=False,
        callbacks=[writer],
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    loader = ordered_loader(samples, batch_size)
    run_prediction(trainer, module, loader)
    return writer.table


def scene_figures(
    table, samples: SampleSet, directory: Path, max_figures: int | None
) -> list[Path]:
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


def run(cfg: DictConfig) -> Path:
    """Predictions of the evaluated actors of every split (or ``cfg.predict.split``) of
    ``cfg.data`` by the checkpoint ``cfg.ckpt_path``, with the checkpoint's model and sample
    settings; with ``cfg.predict.submission`` (``av2``, ``av2_multi_agent`` or ``nuscenes``)
    also the benchmark's submission file beside it, K modes per track (the checkpoint suite's
    :attr:`~ptnet.metrics.leaderboards.BenchmarkSuite.modes`), complete against the tracks
    the dataset's source lists for the split (``scored_tracks``). Returns the parquet file.

    Raises:
        ValueError: ``model=`` was given (the checkpoint names its model), the data's time
            grid is not the checkpoint's, the submission is unknown, its data source lists no
            scored tracks, or the submission would be incomplete
            (:func:`~ptnet.tasks.submission.check_complete`; predictions.parquet is written
            all the same).
    """
    if cfg.get("model") is not None:
        raise ValueError(
            "predict.py builds the model stored in the checkpoint (ckpt_path): drop model="
        )
    submission = cfg.predict.get("submission")
    if submission not in (None, *SUBMISSIONS):
        raise ValueError(
            f"predict.submission must be one of {list(SUBMISSIONS)} or null, got {submission!r}"
        )
    open_task(cfg)
    module, config = load_checkpoint(cfg.ckpt_path)
    use_checkpoint_samples(cfg.data, config["data"])
    datamodule = instantiate(cfg.data)
    samples = datamodule.split_samples(cfg.predict.split)
    output_dir = Path(cfg.paths.output_dir)
    writer = PredictionWriter(samples, output_dir, cfg.predict.max_figures)
    trainer = instantiate(cfg.trainer, callbacks=[writer], logger=False)
    loader = ordered_loader(samples, cfg.data.eval_batch_size)
    run_prediction(trainer, module, loader)
    path = output_dir / "predictions.parquet"
    if submission is not None:
        name, write = SUBMISSIONS[submission]
        written = write(
            path,
            output_dir / name,
            scored=scored_tracks(datamodule.source, cfg.predict.split, submission),
            modes=module.suite.modes,
            dt=cfg.data.dt,
        )
        log.info("submission written to %s", written)
    return path


def scored_tracks(source, split: str | None, submission: str) -> dict[str, dict[str, str]]:
    """The tracks the benchmark of ``submission`` scores in ``split`` (None: every split),
    from the data ``source``'s own listing (``scored_tracks``, e.g.
    :meth:`ptnet.data.sources.av2.Av2MotionSource.scored_tracks`).

    Raises:
        ValueError: the source lists none (it is no benchmark's dataset).
    """
    if not hasattr(source, "scored_tracks"):
        raise ValueError(
            f"predict.submission={submission} needs the benchmark's dataset, whose source lists "
            f"the tracks it scores (data=av2 or data=nuscenes); the data source "
            f"{source.name!r} lists none"
        )
    return source.scored_tracks(split)


if __name__ == "__main__":
    hydra_entry("predict", run)
