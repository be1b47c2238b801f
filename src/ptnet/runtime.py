"""What every entry point does first: find the project's ``conf/``, start Hydra on a task's
``run(cfg)``, set the intra-op thread counts of torch and of the fused rollout's numba."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from ptnet.config_checks import require_count

log = logging.getLogger(__name__)

CONFIG_MARKER = Path("conf", "train.yaml")
"""The file that marks the project's config folder."""


def config_dir() -> Path:
    """The project's ``conf/`` folder: the nearest folder above this package holding
    :data:`CONFIG_MARKER` (the clone's, for the editable install the README's install gives).

    Raises:
        FileNotFoundError: no folder above holds one (a wheel install without the clone).
    """
    here = Path(__file__).resolve()
    for folder in here.parents:
        if (folder / CONFIG_MARKER).is_file():
            return folder / CONFIG_MARKER.parent
    raise FileNotFoundError(
        f"no {CONFIG_MARKER} in any folder above {here.parent}: ptnet's entry points read the "
        "configs of the project's clone; install it editable from there (pip install -e .)"
    )


def hydra_entry(config_name: str, run: Callable[[DictConfig], object]) -> None:
    """Run ``run`` as the Hydra application of ``conf/<config_name>.yaml``, parsing the command
    line's overrides (and Hydra's flags: ``--multirun``, ``--cfg job``, ...)."""

    def task(cfg: DictConfig) -> None:
        run(cfg)

    hydra.main(version_base="1.3", config_path=str(config_dir()), config_name=config_name)(task)()


def set_threads(threads: int | None) -> int:
    """Set torch's intra-op thread count (and numba's, for the fused Pure Pursuit rollout) to
    ``threads``, or keep torch's default (all cores) for None; returns the count in force."""
    if threads is not None:
        threads = require_count("threads", threads, 1, noun="thread count")
    count = torch.get_num_threads() if threads is None else threads
    try:
        import numba

        from ptnet.models.decoders import pure_pursuit_fused  # noqa: F401  (starts numba's threads)
    except ImportError:
        pass
    else:
        numba.set_num_threads(min(count, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(count)
    return torch.get_num_threads()


def open_task(cfg: DictConfig) -> int:
    """A task's opening: the thread counts of ``cfg.threads`` (null: all cores), logged;
    returns the count in force."""
    threads = cfg.get("threads")
    count = set_threads(threads)
    log.info("intra-op threads: %d (threads=%s)", count, threads)
    return count
