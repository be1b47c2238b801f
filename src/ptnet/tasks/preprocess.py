"""Build the sample cache of a data config and exit: ``python -m ptnet.tasks.preprocess
data=<option> [...]`` (``conf/preprocess.yaml``).

Builders started together (several ``python -m ptnet.tasks.preprocess``, sweep jobs, DDP ranks)
split the shards through the cache's claims (:mod:`ptnet.data.cache`). With
``array.tasks=N`` the shard builds run as an array of N jobs through submitit (Slurm, or local
subprocesses with ``array.cluster=local``): every task claims shards until none is left, the
launching process waits for them, builds whatever a failed task left and merges.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ptnet.config_checks import require_count
from ptnet.data.cache.layout import is_complete
from ptnet.runtime import hydra_entry, open_task

log = logging.getLogger(__name__)

CLUSTERS = ("slurm", "local")


def build_shards_task(data: dict, task: int) -> int:
    """One array task: build the shards of the data config ``data`` (a plain container) that
    no other builder holds; returns the task number."""
    logging.basicConfig(level=logging.INFO)
    datamodule = instantiate(OmegaConf.create(data), progress=False)
    datamodule.build_cache(merge=False)
    return task


def _run_array(cfg: DictConfig) -> None:
    """Submit ``cfg.array.tasks`` shard-building tasks and wait for all of them.

    Raises:
        RuntimeError: naming the tasks that failed.
    """
    import submitit

    array = cfg.array
    executor = submitit.AutoExecutor(folder=array.folder, cluster=array.cluster)
    parameters = dict(
        timeout_min=array.timeout_min, cpus_per_task=array.cpus_per_task, mem_gb=array.mem_gb
    )
    if array.cluster == "slurm":
        parameters |= dict(
            slurm_partition=array.partition, slurm_array_parallelism=array.parallelism
        )
    executor.update_parameters(name="ptnet-preprocess", **parameters)
    data = OmegaConf.to_container(cfg.data, resolve=True)
    jobs = executor.map_array(build_shards_task, [data] * array.tasks, range(array.tasks))
    log.info(
        "submitted %d shard-building tasks (%s, job %s); logs in %s",
        len(jobs),
        array.cluster,
        jobs[0].job_id,
        array.folder,
    )
    failed = []
    for job in jobs:
        try:
            job.result()
        except Exception as error:  # a task's failure is reported with the others'
            failed.append(f"task {job.task_id} (job {job.job_id}): {error}")
    if failed:
        raise RuntimeError(
            f"{len(failed)} of {len(jobs)} preprocessing tasks failed; rerun to finish the "
            "cache (built shards are kept): " + "; ".join(failed)
        )


def check_array(array: DictConfig) -> None:
    """Raises ValueError naming the first bad ``array`` setting."""
    require_count("array.tasks", array.tasks, 0, noun="task count")
    if array.cluster not in CLUSTERS:
        raise ValueError(f"array.cluster must be one of {list(CLUSTERS)}, got {array.cluster!r}")


def run(cfg: DictConfig) -> Path:
    """Build (or check) the sample cache of ``cfg.data``, through an array job with
    ``cfg.array.tasks`` tasks where it is set; returns the cache folder.

    Raises:
        ValueError: a bad ``array`` setting (named).
        RuntimeError: a worker or an array task failed (named).
    """
    check_array(cfg.array)
    open_task(cfg)
    tasks = cfg.array.tasks
    started = time.perf_counter()
    datamodule = instantiate(cfg.data)
    if tasks and not is_complete(datamodule.cache_path):
        _run_array(cfg)
    datamodule.build_cache()
    log.info(
        "sample cache complete in %s (%.1f s in this run)",
        datamodule.cache_path,
        time.perf_counter() - started,
    )
    return datamodule.cache_path


if __name__ == "__main__":
    hydra_entry("preprocess", run)
