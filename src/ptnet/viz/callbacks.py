"""Test-stage figures as a Lightning callback: saved in the run dir and logged to wandb."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
from lightning.pytorch.loggers import WandbLogger

from ptnet.data.batch import Batch
from ptnet.viz.plots import ActorPrediction, plot_acceleration_profiles, plot_scenes

log = logging.getLogger(__name__)


class ScenePlotCallback(L.Callback):
    """Collects the predictions of the first ``num_scenes`` test scenes and draws them.

    Writes ``test_scenes.png`` (lanes, history, ground truth, the ``max_modes`` most probable
    modes with their probabilities) and, for nets that predict acceleration profiles,
    ``test_accelerations.png``.
    """

    def __init__(
        self,
        output_dir: str,
        num_scenes: int = 4,
        max_actors_per_scene: int = 12,
        max_modes: int = 6,
    ):
        self.output_dir = Path(output_dir)
        self.num_scenes = num_scenes
        self.max_actors_per_scene = max_actors_per_scene
        self.max_modes = max_modes
        self.scenes: dict[int, list[ActorPrediction]] = {}

    def on_test_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.scenes = {}

    def on_test_batch_end(
        self, trainer, pl_module, outputs, batch: Batch, batch_idx: int, dataloader_idx: int = 0
    ) -> None:
        if len(self.scenes) >= self.num_scenes and all(
            len(v) >= self.max_actors_per_scene for v in self.scenes.values()
        ):
            return
        prediction = outputs["prediction"]
        probabilities = prediction.probabilities().detach().cpu().numpy()
        trajectories = prediction.trajectories.detach().cpu().numpy()
        mask = prediction.mode_mask.cpu().numpy()
        accelerations = (
            None
            if prediction.accelerations is None
            else prediction.accelerations.detach().cpu().numpy()
        )
        scenes = batch.scene.cpu().numpy()
        for i, scene in enumerate(scenes):
            scene = int(scene)
            if scene not in self.scenes:
                if len(self.scenes) >= self.num_scenes:
                    continue
                self.scenes[scene] = []
            actors = self.scenes[scene]
            if len(actors) >= self.max_actors_per_scene:
                continue
            order = probabilities[i].argsort()[::-1]
            valid = order[mask[i][order]][: self.max_modes]
            actors.append(
                ActorPrediction(
                    origin=batch.origin[i].cpu().numpy().astype(float),
                    yaw=float(batch.yaw[i]),
                    history=batch.history[i].cpu().numpy(),
                    future=batch.future[i].cpu().numpy(),
                    trajectories=trajectories[i][valid],
                    probabilities=probabilities[i][valid],
                    accelerations=None if accelerations is None else accelerations[i][valid],
                    gt_speed=batch.future_speed[i].cpu().numpy(),
                    current_speed=float(batch.current_speed[i]),
                )
            )

    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero or not self.scenes:
            return
        self.output_dir.mkdir(parents=True, exist_ok=True)
        datamodule = trainer.datamodule
        scenes = [
            (datamodule.sample_set.scene_ids[s], datamodule.scene_lanes(s), actors)
            for s, actors in self.scenes.items()
        ]
        figures = {"test/scenes": plot_scenes(scenes, self.output_dir / "test_scenes.png")}
        actors = [a for _, _, group in scenes for a in group]
        if any(a.accelerations is not None for a in actors):
            figures["test/accelerations"] = plot_acceleration_profiles(
                actors, datamodule.dt, self.output_dir / "test_accelerations.png"
            )
        for key, path in figures.items():
            log.info("figure written to %s", path)
            for logger in trainer.loggers:
                if isinstance(logger, WandbLogger):
                    logger.log_image(key=key, images=[str(path)])
