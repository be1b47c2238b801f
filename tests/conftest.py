"""Shared fixtures: Hydra-composed configs writing into a temporary folder, on the CPU."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hypothesis import settings
from omegaconf import DictConfig, open_dict

settings.register_profile("reproducible", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("PTNET_HYPOTHESIS_PROFILE", "reproducible"))
"""Property tests draw the same examples on every run (so a pass here is a pass in CI);
``PTNET_HYPOTHESIS_PROFILE=explore`` draws new random ones each run, to search for failures."""

CONF_DIR = str(Path(__file__).resolve().parents[1] / "conf")

TINY_DATA = [
    "data.source.config.num_logs=6",
    "data.source.config.log_duration=14",
    "data.source.config.vehicles_per_log=10",
    "data.val_fraction=0.2",
    "data.test_fraction=0.2",
    "data.batch_size=16",
]
"""Overrides for a town small enough to build in seconds."""


def compose_config(tmp_path: Path, overrides: list[str], config: str = "train") -> DictConfig:
    """The ``config`` (``conf/<config>.yaml``) with ``overrides``, outputs and cache under
    ``tmp_path``, on CPU."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name=config, overrides=overrides, return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        cfg.paths.root_dir = str(tmp_path)
        cfg.paths.output_dir = str(tmp_path / "run")
        cfg.paths.cache_dir = str(tmp_path / "cache")
        cfg.trainer.accelerator = "cpu"
        del cfg.hydra
    return cfg


@pytest.fixture
def make_config(tmp_path):
    def make(*overrides: str, tiny: bool = True, config: str = "train") -> DictConfig:
        return compose_config(tmp_path, [*(TINY_DATA if tiny else []), *overrides], config)

    yield make
    GlobalHydra.instance().clear()
