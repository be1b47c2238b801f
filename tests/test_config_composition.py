"""The composed job configs (what ``python train.py --cfg job`` prints) match their snapshots.

Snapshots: ``tests/snapshots/job_config/<name>.yaml``, one per model x data option, experiment,
sweep and its quick variant (``sweep.py <name> --quick``). After an intended config change,
regenerate them and review the diff:
``PTNET_UPDATE_SNAPSHOTS=1 pytest tests/test_config_composition.py``.

A config matches its snapshot when the parsed values are equal and ``instantiate`` builds the
nested nodes in the same order (:func:`build_orders`); the order of the other keys may differ
(composing through ``defaults`` puts e.g. ``model.module`` before ``model.name``).
"""

from __future__ import annotations

import difflib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ptnet.runtime import config_dir
from ptnet.tasks.sweep import sweep_name, sweep_overrides
from tests.conftest import CONF_DIR

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOT_DIR = Path(__file__).parent / "snapshots" / "job_config"
UPDATE = os.environ.get("PTNET_UPDATE_SNAPSHOTS") == "1"
FAKE_ROOT = "/datasets/fake_root"
"""``data.root`` of the datasets in ``NEEDS_ROOT`` (composition never reads it)."""
NEEDS_ROOT = {"av2", "av2_sensor", "nuscenes"}


def _options(group: str) -> list[str]:
    """The options of ``group``."""
    return sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))


def _data_overrides(data: str) -> list[str]:
    return [f"data={data}", *([f"data.root={FAKE_ROOT}"] if data in NEEDS_ROOT else [])]


COMBINATIONS = {
    **{
        f"{model}__{data}": [f"model={model}", *_data_overrides(data)]
        for model in _options("model")
        for data in _options("data")
    },
    **{f"experiment__{name}": [f"experiment={name}"] for name in _options("experiment")},
    **{
        f"sweep__{sweep_name(name, quick)}": sweep_overrides(name, quick)
        for name in _options("sweep")
        for quick in (False, True)
    },
}


def job_config(overrides: list[str]) -> DictConfig:
    """The unresolved job config of ``train.yaml`` with ``overrides``."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="train", overrides=overrides)
    GlobalHydra.instance().clear()
    return cfg


def job_config_text(overrides: list[str]) -> str:
    """:func:`job_config` as the YAML text ``--cfg job`` prints."""
    return OmegaConf.to_yaml(job_config(overrides))


def build_orders(node: object, key: str, orders: dict[str, list[str]]) -> list[str]:
    """Record, for every ``_target_`` node under ``node``, its arguments that are nested nodes or
    interpolations, in key order; return the keys of the ``_target_`` nodes found.

    ``instantiate`` builds the arguments in key order and nets draw their initial weights in
    that order, so this order is behaviour; the order of literal arguments is not.
    """
    if not isinstance(node, dict | list):
        return []
    items = node.items() if isinstance(node, dict) else enumerate(node)
    targets, arguments = [], []
    for name, value in items:
        child = f"{key}.{name}" if key else str(name)
        targets += build_orders(value, child, orders)
        if isinstance(value, dict | list) or (isinstance(value, str) and "${" in value):
            arguments.append(child)
    if isinstance(node, dict) and "_target_" in node:
        orders[key] = arguments
        return [key, *targets]
    return targets


def _orders(text: str) -> dict[str, list[str]]:
    orders: dict[str, list[str]] = {}
    build_orders(yaml.safe_load(text), "", orders)
    return orders


@pytest.mark.parametrize("name", sorted(COMBINATIONS))
def test_composed_job_config_matches_its_snapshot(name):
    text = job_config_text(COMBINATIONS[name])
    path = SNAPSHOT_DIR / f"{name}.yaml"
    if UPDATE:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    expected = path.read_text()
    diff = "".join(
        difflib.unified_diff(
            expected.splitlines(keepends=True),
            text.splitlines(keepends=True),
            fromfile=str(path.relative_to(ROOT)),
            tofile="composed",
        )
    )
    hint = "(PTNET_UPDATE_SNAPSHOTS=1 regenerates the snapshots)"
    assert yaml.safe_load(text) == yaml.safe_load(expected), f"{hint}\n{diff}"
    assert _orders(text) == _orders(expected), f"instantiation order changed {hint}\n{diff}"


def test_every_snapshot_has_a_combination():
    assert sorted(p.stem for p in SNAPSHOT_DIR.glob("*.yaml")) == sorted(COMBINATIONS)


def test_train_cfg_job_prints_the_composed_config():
    printed = subprocess.run(
        [sys.executable, "train.py", "--cfg", "job", "model=goalnet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert printed == job_config_text(["model=goalnet"])


@pytest.mark.parametrize(
    "override, message, full_key",
    [
        ("data.samples.paths.max_paths=0", "max_paths must be >= 1, got 0", "data.samples.paths"),
        ("data.samples.min_motion=-1", "min_motion must be >= 0, got -1", "data.samples"),
    ],
)
def test_a_bad_nested_value_names_its_parameter_and_hydra_its_full_key(override, message, full_key):
    """The library names the parameter; Hydra's ``instantiate`` adds where it sits."""
    with pytest.raises(Exception) as error:
        instantiate(job_config([override]).data)
    lines = str(error.value).splitlines()
    assert f"ValueError('{message}')" in lines and lines[-1] == f"full_key: {full_key}"


@pytest.mark.parametrize(
    ("config", "overrides"),
    [("train", []), ("train", ["sweep=baselines"]), ("diagnose", []), ("bench", [])],
)
def test_every_entry_point_logs_to_its_entry_configs_name(config, overrides):
    """The tasks all start in ``ptnet.runtime.hydra_entry``, so Hydra's job name (the log
    file's, ``train.log``) comes from the entry config, not from the calling file."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config, overrides=overrides, return_hydra_config=True)
    assert cfg.hydra.job.name == config
