"""Self-describing checkpoints: the run config a module is rebuilt from, stored at fit time.

Every checkpoint written by ``train.py`` holds, under :data:`CONFIG_KEY`, the resolved
``model`` node (interpolations such as ``${metrics}`` and ``${data.future_steps}`` filled in)
and the data settings the features depend on::

    {"model": {...}, "data": {"samples": {...}, "history_steps": 20, "future_steps": 60,
                              "dt": 0.1}}

so :func:`load_checkpoint` rebuilds the module without ``model=`` on the command line and
prediction builds its samples the way the model was trained.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ptnet.lit_module import TrajectoryModule

CONFIG_KEY = "config"
SAMPLE_KEYS = ("samples", "history_steps", "future_steps", "dt")
"""The ``data`` keys the features (and the horizon) depend on."""


def checkpoint_config(cfg: DictConfig) -> dict:
    """The resolved ``cfg.model`` and the :data:`SAMPLE_KEYS` of ``cfg.data`` (plain dicts)."""
    data = {"samples": OmegaConf.to_container(cfg.data.samples, resolve=True)}
    data |= {key: cfg.data[key] for key in SAMPLE_KEYS[1:]}
    return {"model": OmegaConf.to_container(cfg.model, resolve=True), "data": data}


class StoreConfig(L.Callback):
    """Writes ``config`` (see :func:`checkpoint_config`) into every checkpoint saved."""

    def __init__(self, config: dict):
        self.config = config

    def on_save_checkpoint(
        self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict
    ) -> None:
        checkpoint[CONFIG_KEY] = self.config


def load_checkpoint(ckpt_path: str | Path) -> tuple[TrajectoryModule, dict]:
    """The module stored in ``ckpt_path`` (built from its config, weights loaded, in eval
    mode) and that config (``{"model": ..., "data": ...}``, module docstring).

    Data-derived buffers (MultiPath anchors, CoverNet sets), which a fresh net holds empty,
    take the checkpoint's values.

    Raises:
        FileNotFoundError: no checkpoint there.
        ValueError: the checkpoint stores no config (written before checkpoints held one), or
            its weights do not fit the net that config builds now.
    """
    path = Path(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(f"ckpt_path: no checkpoint file at {path}")
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    config = checkpoint.get(CONFIG_KEY)
    if config is None:
        raise ValueError(
            f"checkpoint {path} stores no {CONFIG_KEY!r} entry (the resolved model config and "
            f"data.{', data.'.join(SAMPLE_KEYS)}), which checkpoints hold since they describe "
            f"themselves: retrain it to predict from it"
        )
    module = instantiate(config["model"]["module"])
    state, own = checkpoint["state_dict"], module.state_dict()
    for key, value in state.items():
        if key in own and own[key].numel() == 0 and value.numel() > 0:
            owner, _, name = key.rpartition(".")
            module.get_submodule(owner).register_buffer(name, value.clone())
    try:
        module.load_state_dict(state)
    except RuntimeError as error:
        raise ValueError(
            f"checkpoint {path}: its weights do not fit the net its stored config builds with "
            f"this version of ptnet (a feature layout that changed since, e.g. the interaction "
            f"columns); retrain it: {error}"
        ) from error
    return module.eval(), config
