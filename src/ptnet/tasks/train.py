"""The training pipeline: ``run(cfg)`` reads as a straight line; ``python train.py [overrides]``
(or ``python -m ptnet.tasks.train``) runs it on ``conf/train.yaml``."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import lightning as L
import torch
from hydra.utils import instantiate
from lightning.pytorch.loggers import WandbLogger
from omegaconf import DictConfig, OmegaConf

from ptnet.checkpoint import StoreConfig, checkpoint_config
from ptnet.config_checks import check_fused_clipping
from ptnet.metrics.multi_agent import WORLD_FORMING
from ptnet.runtime import hydra_entry, open_task
from ptnet.tasks.protocol import protocol_lines, protocol_record
from ptnet.tasks.wandb_run import WANDB_LOGGER, run_id

log = logging.getLogger(__name__)


def _instantiate_all(group: DictConfig | None) -> list:
    return [instantiate(node) for node in (group or {}).values() if node is not None]


def _loggers(cfg: DictConfig) -> list:
    """The loggers of ``cfg.logger``; a wandb logger without an ``id`` gets the run dir's
    (:func:`ptnet.tasks.wandb_run.run_id`), so that a rerun in the same run dir
    (``ckpt_path=last``) continues the same wandb run."""
    loggers = []
    for node in (cfg.get("logger") or {}).values():
        if node is None:
            continue
        if node.get("_target_") == WANDB_LOGGER and node.get("id") is None:
            loggers.append(instantiate(node, id=run_id(Path(cfg.paths.output_dir))))
        else:
            loggers.append(instantiate(node))
    return loggers


def run(cfg: DictConfig) -> dict[str, float | str]:
    """Seed, build data, model, callbacks, loggers and trainer; fit (every checkpoint stores
    the run config, :mod:`ptnet.checkpoint`); test on the best checkpoint; write
    ``<output_dir>/test_metrics.json`` and return its content: the ``test/`` and ``gt/``
    metrics (floats), the ``population/`` counts of who they score (scenarios, actors per
    population, fallback uses per reason, evaluated actors without a recorded future), the
    ``protocol/`` entries of how they were obtained (:mod:`ptnet.tasks.protocol`, also in the
    run dir's ``summary.txt``) and ``metric_suite``, the name of the benchmark suite whose
    rules the top-k keys follow. A predict-only test split (no recorded futures) is not
    tested: ``test_split`` says so."""
    os.environ.setdefault("WANDB_MODE", "offline")
    output_dir = Path(cfg.paths.output_dir)
    finished = output_dir / "test_metrics.json"
    if cfg.get("skip_finished") and finished.exists():
        log.info("skipping a finished run: %s exists", finished)
        return json.loads(finished.read_text())
    L.seed_everything(cfg.seed, workers=True)
    output_dir.mkdir(parents=True, exist_ok=True)
    open_task(cfg)

    datamodule = instantiate(cfg.data)
    module = instantiate(cfg.model.module)
    callbacks = [*_instantiate_all(cfg.get("callbacks")), StoreConfig(checkpoint_config(cfg))]
    loggers = _loggers(cfg)
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    check_fused_clipping(
        bool(OmegaConf.select(cfg, "model.module.optimizer.fused", default=False)),
        str(trainer.precision),
        trainer.gradient_clip_val,
    )
    for logger in trainer.loggers:
        logger.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    datamodule.setup()  # builds or loads the sample cache; Lightning's own call is then a no-op
    if module.suite.off_road:
        module.use_drivable_area(datamodule.drivable_area(), datamodule.scene_ids)
    test_ckpt = cfg.get("ckpt_path")
    selected_on_val = module.trainable and cfg.get("fit", True)
    if selected_on_val:
        if "val" in datamodule.predict_only:
            raise ValueError(
                "the val split's evaluated actors have no recorded future, so no checkpoint "
                "can be selected on it: point the val split at data with futures"
            )
        trainer.fit(module, datamodule=datamodule, ckpt_path=test_ckpt, weights_only=False)
        best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
        test_ckpt = best or None
        log.info("testing %s", f"the best checkpoint {best}" if best else "the final weights")
    elif module.trainable:
        if test_ckpt is None:
            raise ValueError("fit=false tests a trained model: set ckpt_path=<checkpoint file>")
        log.info("fit=false: testing %s", test_ckpt)
    else:
        log.info("model %s has nothing to train: testing it as it is", type(module.net).__name__)
    metrics: dict[str, float | str] = {"metric_suite": module.suite.name}
    if "test" in datamodule.predict_only:
        metrics["test_split"] = (
            "predict-only: its evaluated actors have no recorded future; predict.py "
            "predicts them (predict.split=test)"
        )
        log.warning("no test metrics: the test split is predict-only")
    else:
        trainer.test(module, datamodule=datamodule, ckpt_path=test_ckpt, weights_only=False)
        metrics |= {
            name: float(value)
            for name, value in sorted(trainer.callback_metrics.items())
            if name.startswith(("test/", "gt/")) and torch.as_tensor(value).numel() == 1
        }
        counts = datamodule.population_counts("test")
        metrics |= {f"population/{key}": float(value) for key, value in counts.items()}
        log.info(
            "test population: %s", ", ".join(f"{key} {value}" for key, value in counts.items())
        )
        world_forming = WORLD_FORMING if "multi_agent" in module.test_metrics else None
        metrics |= protocol_record(datamodule, module.suite, selected_on_val, world_forming)
    if trainer.is_global_zero:
        finished.write_text(json.dumps(metrics, indent=2))
        (output_dir / "summary.txt").write_text("\n".join(protocol_lines(metrics)) + "\n")
        log.info("test metrics written to %s", finished)
    for logger in trainer.loggers:
        if isinstance(logger, WandbLogger):
            logger.experiment.finish()  # the process's next run (a sweep's) opens its own
    return metrics


if __name__ == "__main__":
    hydra_entry("train", run)
