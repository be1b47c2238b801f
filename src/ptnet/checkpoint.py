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

import logging
from collections.abc import Mapping
from pathlib import Path

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from ptnet.lit_module import TrajectoryModule

log = logging.getLogger(__name__)

CONFIG_KEY = "config"
SAMPLE_KEYS = ("samples", "history_steps", "future_steps", "dt")
"""The ``data`` keys the features (and the horizon) depend on."""
GRID_KEYS = SAMPLE_KEYS[1:]
"""The time grid among them, which prediction data must share with the checkpoint."""
MOVED_MODULES = {
    "ptnet.data.paths.": "ptnet.data.goal_paths.",
    "ptnet.data.goal_paths.PathConfig": "ptnet.data.path_config.PathConfig",
    "ptnet.metrics.benchmarks.": "ptnet.metrics.leaderboards.",
}
"""Module prefixes (or whole names of moved classes) of ``_target_`` names in configs stored
before a module or class moved -> where the target lives now, applied in this order, so that
older checkpoints keep loading."""

SAMPLE_CONFIG = "ptnet.data.samples.config.SampleConfig"
"""The ``_target_`` of stored sample settings."""

REMOVED_SETTINGS = {
    "ptnet.metrics.leaderboards.NuScenesSuite": ("off_road_modes",),
    SAMPLE_CONFIG: ("off_map_distance",),
}
"""Settings of a ``_target_`` that stored configs may hold and it no longer takes: dropped on
load (``off_road_modes``: the off-road rate is over the suite's K modes now;
``off_map_distance``: the off-map test measures from lane and drivable areas now,
``off_map_margin``; its ``paths.search_radius`` is converted, :func:`_search_from_lane_areas`)."""
RENAMED_POPULATIONS = {"training": "moving"}
"""``population`` values stored before they were renamed -> their present name: ``training``
(the training actors, chosen with the future) became ``moving`` (chosen from the history)."""


def checkpoint_config(cfg: DictConfig) -> dict:
    """The resolved ``cfg.model`` and the :data:`SAMPLE_KEYS` of ``cfg.data`` (plain dicts)."""
    data = {"samples": OmegaConf.to_container(cfg.data.samples, resolve=True)}
    data |= {key: cfg.data[key] for key in GRID_KEYS}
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
    config = _with_moved_targets(config)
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


def _with_moved_targets(node):
    """``node`` (a stored config: dicts, lists, values) with every ``_target_`` under a
    :data:`MOVED_MODULES` prefix renamed to its module's present name, every
    :data:`RENAMED_POPULATIONS` ``population`` to its present one and the
    :data:`REMOVED_SETTINGS` of its target dropped."""
    if isinstance(node, list):
        return [_with_moved_targets(item) for item in node]
    if not isinstance(node, dict):
        return node
    moved = {key: _with_moved_targets(value) for key, value in node.items()}
    if moved.get("population") in RENAMED_POPULATIONS:
        moved["population"] = RENAMED_POPULATIONS[moved["population"]]
    for old, new in MOVED_MODULES.items():
        target = moved.get("_target_")
        if isinstance(target, str) and target.startswith(old):
            moved["_target_"] = new + target[len(old) :]
    if moved.get("_target_") == SAMPLE_CONFIG and "off_map_distance" in moved:
        _search_from_lane_areas(moved)
    for name in REMOVED_SETTINGS.get(moved.get("_target_"), ()):
        moved.pop(name, None)
    return moved


def _search_from_lane_areas(samples: dict) -> None:
    """A ``SampleConfig`` stored with ``off_map_distance`` (before lane areas) measured
    ``paths.search_radius`` from the lanes' centrelines; set it, in place, to the distance from
    a lane area of ``default_lane_width`` that is as far from the centreline (2 m -> 0.25 m on
    3.5 m lanes), so that the checkpoint's start lanes stay what they were on such lanes."""
    paths = samples.get("paths")
    if not isinstance(paths, dict) or "search_radius" not in paths:
        return
    half_width = 0.5 * float(samples.get("default_lane_width", 3.5))
    paths["search_radius"] = max(float(paths["search_radius"]) - half_width, 0.0)


def config_differences(ours, theirs, key: str) -> list[str]:
    """The leaf keys (dotted, below ``key``) where two plain configs differ."""
    if isinstance(ours, dict) and isinstance(theirs, dict):
        return [
            difference
            for name in sorted(ours.keys() | theirs.keys())
            for difference in config_differences(ours.get(name), theirs.get(name), f"{key}.{name}")
        ]
    return [] if ours == theirs else [key]


def use_checkpoint_samples(data: DictConfig, stored: Mapping) -> None:
    """Set ``data.samples`` to the checkpoint's (``stored``: the ``"data"`` entry of its
    config), logging the settings that differ from the data config's.

    Raises:
        ValueError: the data's time grid (``history_steps``, ``future_steps``, ``dt``) is not
            the checkpoint's: the features and the horizon depend on it.
    """
    grid = [f"data.{key}={data[key]} (checkpoint: {stored[key]})" for key in GRID_KEYS]
    if any(data[key] != stored[key] for key in GRID_KEYS):
        raise ValueError(
            f"the data's time grid is not the checkpoint's: {', '.join(grid)}; predict on "
            f"data with the grid the model was trained on"
        )
    own = OmegaConf.to_container(data.samples, resolve=True)
    changed = config_differences(own, stored["samples"], "data.samples")
    if changed:
        log.warning("the checkpoint's sample settings replace the data config's: %s", changed)
    with open_dict(data):
        data.samples = stored["samples"]
