"""The one LightningModule that trains and evaluates every net."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import lightning as L
import torch
from torch import nn
from torchmetrics import MeanMetric, MinMetric

from ptnet.data.batch import Batch
from ptnet.data.geometry import from_frame
from ptnet.data.samples.population import PRIMARY, primary_and_secondary
from ptnet.losses.goal_modes import GoalModeLoss
from ptnet.metrics.accumulators import (
    FeasibilityMetrics,
    GoalMetrics,
    JerkMetrics,
    OffRoadRate,
    TrajectoryErrorMetrics,
)
from ptnet.metrics.leaderboards import Av2Suite, BenchmarkSuite
from ptnet.metrics.multi_agent import MultiAgentMetrics
from ptnet.metrics.speed_bands import DEFAULT_EDGES, SpeedBandMetrics
from ptnet.metrics.trajectory import nearest_goal, rank_modes
from ptnet.models.fallback import Fallbacks, fill_to_k
from ptnet.models.nets.ptnet import PTNet
from ptnet.models.prediction import Prediction


def off_road_modes(
    drivable_area, scene_ids: list[str], prediction: Prediction, batch: Batch, modes: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Which of each actor's top ``modes`` valid modes leave the drivable area (the test step
    passes the suite's K, the modes a submission holds: the devkit's ``OffRoadRate`` scores
    every submitted mode).

    Args:
        drivable_area: has ``off_road(scene_ids, world [B, M, T, 2], evaluated [B, M])``, e.g.
            :class:`ptnet.data.sources.nuscenes.drivable_area.NuScenesDrivableArea`.
        scene_ids: the scenario id of each of the ``B`` actors.
        prediction: trajectories in the actor frames.
        batch: the actors (``origin``, ``yaw`` place their frames in the map).
        modes: how many of the ranked modes to score.

    Returns:
        ``(off_road, evaluated)``, both ``[B, M]`` bool on the prediction's device.
    """
    top = rank_modes(prediction.log_probs, prediction.mode_mask)[:, :modes]
    evaluated = torch.zeros_like(prediction.mode_mask).scatter(
        1, top, prediction.mode_mask.gather(1, top)
    )
    world = from_frame(
        prediction.trajectories.detach().cpu().double().numpy(),
        batch.origin.cpu().double().numpy()[:, None, None],
        batch.yaw.cpu().double().numpy()[:, None, None],
    )
    off_road = drivable_area.off_road(scene_ids, world, evaluated.cpu().numpy())
    return torch.from_numpy(off_road).to(evaluated.device), evaluated


class TrajectoryModule(L.LightningModule):
    """Wraps a net (``Batch -> Prediction``) and its loss; logs the project's metrics.

    Args:
        net: the prediction net.
        loss: ``(Prediction, Batch) -> dict`` with a ``"loss"`` entry, or None for nets with
            nothing to train (the constant-velocity baseline).
        optimizer: a partial optimizer constructor taking the parameters.
        scheduler: a partial LR scheduler constructor taking the optimizer, or None.
        dt: seconds between future steps.
        future_steps: T.
        metrics: the benchmark suite of the top-k keys (the ``metrics=`` config group); None
            is :class:`~ptnet.metrics.leaderboards.Av2Suite`, the documented choice for the town
            (docs/metrics.md).
            Checkpoints are selected on its ``monitor`` key.
        population: the data's evaluation population (``data.samples.population``): the
            ``test/`` keys score its primary actors, and for ``"focal"`` the suite's keys of
            every evaluated actor (focal + scored) are logged as ``test/scored/<key>`` too,
            and the AV2 multi-agent benchmark's (:mod:`ptnet.metrics.multi_agent`, K = the
            suite's :attr:`~ptnet.metrics.leaderboards.BenchmarkSuite.modes` worlds per
            scenario) as ``test/multi_agent/<key>``.
        fallback: fallback reason -> predictor for the evaluated actors the model cannot
            serve (:mod:`ptnet.models.fallback`; None: its default policy), applied in
            validation, test and prediction.
        speed_bands: m/s, the edges of the current-speed bands of ``test/by_speed/<band>/<key>``
            (:mod:`ptnet.metrics.speed_bands`).

    Validation and test losses are those of the actors the model serves.
    """

    def __init__(
        self,
        net: nn.Module,
        loss: Callable[[Prediction, Batch], dict[str, torch.Tensor]] | None,
        optimizer: Callable | None,
        scheduler: Callable | None,
        dt: float,
        future_steps: int,
        metrics: BenchmarkSuite | None = None,
        population: str = "moving",
        fallback: dict[str, str] | None = None,
        speed_bands: Sequence[float] = DEFAULT_EDGES,
    ):
        super().__init__()
        self.save_hyperparameters(logger=False, ignore=["net", "loss", "metrics"])
        self.net = net
        self.loss = loss
        self.suite = metrics if metrics is not None else Av2Suite()
        self.fallbacks = Fallbacks(fallback, dt, future_steps, self.suite.modes)
        self.secondary = primary_and_secondary(population)[1]
        self.val_errors = TrajectoryErrorMetrics(dt, future_steps, self.suite)
        self.test_metrics = nn.ModuleDict(
            {
                "errors": TrajectoryErrorMetrics(dt, future_steps, self.suite),
                "feasibility": FeasibilityMetrics(dt=dt),
                "goals": GoalMetrics(),
                "jerk": JerkMetrics(dt=dt),
                "gt_feasibility": FeasibilityMetrics(dt=dt),
                "gt_jerk": JerkMetrics(dt=dt),
                "off_road": OffRoadRate(),
                "errors_secondary": TrajectoryErrorMetrics(dt, future_steps, self.suite),
                "filled": MeanMetric(),
                "by_speed": SpeedBandMetrics(speed_bands, dt, future_steps, self.suite),
            }
        )
        if population == "focal":
            self.test_metrics["multi_agent"] = MultiAgentMetrics(
                self.suite.modes, self.suite.miss_threshold
            )
        self.val_best = MinMetric()
        self.loss_means = nn.ModuleDict()  # "<stage>_<loss>" -> MeanMetric, see _log_losses
        self.drivable_area = None
        self.scene_ids: list[str] = []

    def setup(self, stage: str) -> None:
        """Let a net derive data-dependent constants (anchors, trajectory sets) from the
        training split before fitting: nets with such constants implement
        ``fit_to_data(datamodule)`` and keep the result in buffers, so checkpoints carry it."""
        datamodule = self.trainer.datamodule
        fit_to_data = getattr(self.net, "fit_to_data", None)
        if stage == "fit" and fit_to_data is not None and datamodule is not None:
            fit_to_data(datamodule)
        if self.suite.off_road and stage in ("fit", "test") and self.drivable_area is None:
            raise ValueError(
                "metrics.off_road=true scores the off-road rate on a drivable-area map, and none "
                "was handed in: call module.use_drivable_area(datamodule.drivable_area(), "
                "datamodule.scene_ids) before fitting or testing (ptnet.tasks.train does)"
            )

    def use_drivable_area(self, drivable_area, scene_ids: list[str]) -> None:
        """Score the off-road rate of ``metrics.off_road`` in test on ``drivable_area`` (has
        ``off_road(scene_ids, world [B, M, T, 2], evaluated [B, M])``, e.g.
        :class:`ptnet.data.sources.nuscenes.NuScenesDrivableArea`), with ``scene_ids[i]`` the
        scenario id of the actors whose ``batch.scene`` is ``i``."""
        self.drivable_area, self.scene_ids = drivable_area, list(scene_ids)

    @property
    def trainable(self) -> bool:
        """Whether the net has anything to train."""
        return self.loss is not None and any(p.requires_grad for p in self.net.parameters())

    def forward(self, batch: Batch) -> Prediction:
        """The net's predictions as evaluated: those of fallback actors replaced
        (``fallback``), near-duplicate modes merged (the suite's ``mode_separation``)."""
        return self.evaluated(self.net(batch), batch)[0]

    def evaluated(self, prediction: Prediction, batch: Batch) -> tuple[Prediction, torch.Tensor]:
        """``prediction`` (the net's) as scored and written: fallbacks applied, modes whose
        final positions lie within the suite's ``mode_separation`` of a more probable mode
        dropped (:meth:`Prediction.merge_near_duplicates`), and an actor still short of the
        suite's K ``modes`` filled (:func:`~ptnet.models.fallback.fill_to_k`). Also returns
        ``[B]`` bool: the actors that needed filler modes."""
        prediction = self.fallbacks(prediction, batch)
        prediction = prediction.merge_near_duplicates(self.suite.mode_separation)
        return fill_to_k(
            prediction,
            batch.current_speed,
            self.suite.modes,
            self.suite.mode_separation,
            self.hparams.dt,
            self.hparams.future_steps,
        )

    def model_step(self, batch: Batch) -> tuple[Prediction, dict[str, torch.Tensor]]:
        """The training step: predict, then score the loss. PTNet with the goal-mode loss
        rolls out only the goals the loss scores
        (:meth:`~ptnet.models.nets.ptnet.PTNet.decode`): the same loss and gradients as
        rolling out every goal, at a fraction of the rollout's cost."""
        if isinstance(self.net, PTNet) and isinstance(self.loss, GoalModeLoss):
            prediction = self.net(batch, rollout_goals=self.loss.scored_goals(batch))
        else:
            prediction = self.net(batch)
        losses = self.loss(prediction, batch) if self.loss is not None else {}
        return prediction, losses

    def evaluation_step(self, stage: str, batch: Batch) -> tuple[Prediction, torch.Tensor]:
        """Validation and test: the net's predictions as evaluated (:meth:`evaluated`), and
        which actors ``[B]`` the model serves; their loss is logged."""
        prediction = self.net(batch)
        served = ~self.fallbacks.used(batch)
        if self.loss is not None and bool(served.any()):
            served_batch = batch.select(served)
            self._log_losses(
                stage, self.loss(prediction.select(served), served_batch), served_batch
            )
        evaluated, filled = self.evaluated(prediction, batch)
        if stage == "test":
            self.test_metrics["filled"].update(filled[batch.population == PRIMARY].double())
        return evaluated, served

    def _log_losses(self, stage: str, losses: dict[str, torch.Tensor], batch: Batch) -> None:
        """Training losses per step and epoch; validation and test losses as actor-weighted
        means over the epoch, through a :class:`~torchmetrics.MeanMetric` per key so that they
        are exact under DDP whatever each rank's share of the actors (Lightning's own
        ``sync_dist`` averages the ranks' means)."""
        for name, value in losses.items():
            key = f"{stage}/{name}"
            if stage == "train":
                self.log(
                    key,
                    value,
                    on_step=True,
                    on_epoch=True,
                    prog_bar=name == "loss",
                    batch_size=len(batch),
                )
                continue
            slot = key.replace("/", "_")
            if slot not in self.loss_means:
                self.loss_means[slot] = MeanMetric().to(self.device)
            self.loss_means[slot].update(value.detach(), weight=len(batch))
            self.log(
                key,
                self.loss_means[slot],
                on_epoch=True,
                prog_bar=name == "loss",
                metric_attribute=f"loss_means.{slot}",
            )

    def _update_errors(
        self, metric: TrajectoryErrorMetrics, prediction: Prediction, batch: Batch
    ) -> None:
        metric.update(
            prediction.trajectories.double(),
            prediction.log_probs,
            prediction.mode_mask,
            batch.future_exact,
            batch.start_position,
            batch.start_heading,
        )

    def _where(self, batch_idx: int) -> str:
        return (
            f"epoch {self.current_epoch}, training batch {batch_idx} "
            f"(global step {self.global_step})"
        )

    def training_step(self, batch: Batch, batch_idx: int) -> torch.Tensor:
        _, losses = self.model_step(batch)
        loss = losses["loss"].detach()
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"non-finite training loss {loss.item()} at {self._where(batch_idx)}: "
                "training stopped before it reached the weights (check that batch's inputs)"
            )
        self._log_losses("train", losses, batch)
        self._batch_idx = batch_idx
        return losses["loss"]

    def on_after_backward(self) -> None:
        """Stop on a non-finite gradient, naming the batch and parameters, before the
        optimizer writes it into the weights (and a checkpoint)."""
        grads = [(n, p.grad) for n, p in self.net.named_parameters() if p.grad is not None]
        if not grads or bool(torch.stack([g.isfinite().all() for _, g in grads]).all()):
            return
        bad = [name for name, grad in grads if not bool(grad.isfinite().all())]
        raise FloatingPointError(
            f"non-finite gradient at {self._where(self._batch_idx)} in {len(bad)} parameter(s): "
            f"{', '.join(bad[:5])}{' ...' if len(bad) > 5 else ''}; training stopped before the "
            "optimizer step"
        )

    def validation_step(self, batch: Batch, batch_idx: int) -> None:
        prediction, _ = self.evaluation_step("val", batch)
        primary = batch.population == PRIMARY
        if bool(primary.any()):
            self._update_errors(self.val_errors, prediction.select(primary), batch.select(primary))

    def on_validation_epoch_end(self) -> None:
        values = self.val_errors.compute()
        self.val_errors.reset()
        self.log_dict({f"val/{k}": v for k, v in values.items()}, sync_dist=False)
        monitor = self.suite.monitor
        self.val_best(values[monitor])
        self.log(f"val/{monitor}_best", self.val_best.compute(), prog_bar=True)

    def test_step(self, batch: Batch, batch_idx: int) -> dict[str, Prediction]:
        everyone, served = self.evaluation_step("test", batch)
        metrics = self.test_metrics
        if self.secondary:
            self._update_errors(metrics["errors_secondary"], everyone, batch)
        if "multi_agent" in metrics:
            metrics["multi_agent"].update(
                everyone.trajectories,
                everyone.log_probs,
                everyone.mode_mask,
                batch.future_exact,
                batch.origin,
                batch.yaw,
                batch.scene,
            )
        primary = batch.population == PRIMARY
        if not bool(primary.any()):
            return {"prediction": everyone}
        prediction, batch, served = everyone.select(primary), batch.select(primary), served[primary]
        self._update_errors(metrics["errors"], prediction, batch)
        by_speed = metrics["by_speed"]
        for band, rows in by_speed.bands(batch.current_speed):
            self._update_errors(by_speed.errors[band], prediction.select(rows), batch.select(rows))
        metrics["feasibility"].update(
            prediction.trajectories,
            prediction.headings,
            prediction.mode_mask,
            batch.start_position,
            batch.start_heading,
        )
        metrics["gt_feasibility"].update(
            batch.future[:, None],
            batch.future_heading[:, None],
            torch.ones_like(prediction.mode_mask[:, :1]),
            batch.start_position,
            batch.start_heading,
        )
        if bool(served.any()):
            prediction_served, batch_served = prediction.select(served), batch.select(served)
            mode_goal = self._mode_goals(prediction_served, batch_served)
            self._update_goals(metrics["goals"], prediction_served, batch_served, mode_goal)
            for band, rows in by_speed.bands(batch_served.current_speed):
                self._update_goals(
                    by_speed.goals[band],
                    prediction_served.select(rows),
                    batch_served.select(rows),
                    mode_goal[rows],
                )
        metrics["jerk"].update(
            prediction.trajectories,
            prediction.log_probs,
            prediction.mode_mask,
            batch.start_position,
        )
        single = torch.ones_like(prediction.mode_mask[:, :1])
        metrics["gt_jerk"].update(
            batch.future[:, None],
            torch.zeros_like(single, dtype=batch.future.dtype),
            single,
            batch.start_position,
        )
        if self.drivable_area is not None:
            self._update_off_road(prediction, batch)
        return {"prediction": everyone}

    def _mode_goals(self, prediction: Prediction, batch: Batch) -> torch.Tensor:
        """``[B, M]`` the goal of each mode: the net's ``goal_index``, or for a net without
        goals and a filler mode of fill_to_k the goal path nearest the mode's end."""
        nearest = nearest_goal(prediction.trajectories[:, :, -1], batch.goal_paths, batch.goal_mask)
        if prediction.goal_index is None:
            return nearest
        return torch.where(prediction.goal_index >= 0, prediction.goal_index, nearest)

    def _update_goals(
        self, metric: GoalMetrics, prediction: Prediction, batch: Batch, mode_goal: torch.Tensor
    ) -> None:
        metric.update(
            prediction.trajectories,
            prediction.log_probs,
            prediction.mode_mask,
            mode_goal,
            batch.goal_match,
            batch.future,
        )

    def predict_step(self, batch: Batch, batch_idx: int) -> dict[str, torch.Tensor | None]:
        """What a prediction table needs of ``batch``, on the CPU: ``trajectories``
        ``[B, M, T, 2]`` (metres), ``headings`` ``[B, M, T]`` (radians) and ``speeds``
        ``[B, M, T]`` (m/s; None where the net predicts none), all in the actor frames;
        ``probabilities``, ``mode_mask`` and ``goal_index`` ``[B, M]`` (None for nets without
        goals; -1 for a fallback's mode); the actors' world pose ``origin`` ``[B, 2]``, ``yaw``
        ``[B]``, ``scene`` ``[B]``, and ``fallback`` ``[B]``: the actor's fallback reason where
        a fallback predictor predicted it, else 0."""
        prediction = self(batch)
        outputs = {
            "trajectories": prediction.trajectories,
            "headings": prediction.headings,
            "speeds": prediction.speeds,
            "probabilities": prediction.probabilities(),
            "mode_mask": prediction.mode_mask,
            "goal_index": prediction.goal_index,
            "origin": batch.origin,
            "yaw": batch.yaw,
            "scene": batch.scene,
            "fallback": torch.where(self.fallbacks.used(batch), batch.fallback, 0),
        }
        return {name: None if value is None else value.cpu() for name, value in outputs.items()}

    def _update_off_road(self, prediction: Prediction, batch: Batch) -> None:
        off_road, evaluated = off_road_modes(
            self.drivable_area,
            [self.scene_ids[i] for i in batch.scene.tolist()],
            prediction,
            batch,
            self.suite.modes,
        )
        self.test_metrics["off_road"].update(off_road, evaluated)

    def _test_prefix(self, name: str) -> str | None:
        """The key prefix of test metric ``name``'s values, or None where it is not scored."""
        if name == "errors_secondary":
            return f"test/{self.secondary}/" if self.secondary else None
        if name == "off_road":
            return "test/" if self.drivable_area is not None else None
        if name in ("multi_agent", "by_speed"):
            return f"test/{name}/"
        return "gt/" if name.startswith("gt_") else "test/"

    def on_test_epoch_end(self) -> None:
        values = {}
        for name, metric in self.test_metrics.items():
            prefix = self._test_prefix(name)
            if name == "filled":
                # the share of actors short of K distinct modes that got filler modes
                values[f"test/modes_filled_k{self.suite.modes}"] = metric.compute()
            elif prefix is not None:
                values |= {f"{prefix}{k}": v for k, v in metric.compute().items()}
            metric.reset()
        self.log_dict(values)

    def configure_optimizers(self):
        if not self.trainable:
            return None
        optimizer = self.hparams.optimizer(params=self.net.parameters())
        if self.hparams.scheduler is None:
            return optimizer
        scheduler = self.hparams.scheduler(optimizer=optimizer)
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"},
        }
