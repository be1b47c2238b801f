"""Accuracy by traffic: ``python -m ptnet.tasks.traffic_split ckpt_paths=[<a>,<b>] [data=...]``
(``conf/traffic_split.yaml``; what it measures: :mod:`ptnet.tools.traffic_split`). Prints the
table and writes ``traffic_split.json`` into the run's output dir."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig

from ptnet.checkpoint import load_checkpoint, use_checkpoint_samples
from ptnet.runtime import hydra_entry, open_task
from ptnet.tools import traffic_split as traffic

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> dict:
    """The most probable mode's ADE of every checkpoint of ``cfg.ckpt_paths`` per traffic
    group of the ``cfg.split`` actors; returns what the JSON holds."""
    open_task(cfg)
    paths = cfg.ckpt_paths
    if not isinstance(paths, ListConfig | list) or not paths:
        raise ValueError(f"ckpt_paths must be a non-empty list of checkpoint files, got {paths!r}")
    traffic.check_distances(cfg.radius, cfg.ahead_reach, cfg.ahead_lateral)
    names = [str(path) for path in paths]
    loaded = [load_checkpoint(path) for path in paths]
    stored = [config["data"] for _, config in loaded]
    use_checkpoint_samples(
        cfg.data, {**stored[0], "samples": traffic.shared_samples(stored, names)}
    )
    samples = instantiate(cfg.data).split_samples(cfg.split)
    served, fallbacks = traffic.served_actors(samples)
    errors = {
        name: traffic.most_probable_ade(module, samples, cfg.data.eval_batch_size)
        for name, (module, _) in zip(names, loaded, strict=True)
    }
    groups = traffic.traffic_groups(samples, cfg.radius, cfg.ahead_reach, cfg.ahead_lateral)
    rows = traffic.group_rows(errors, groups, served)
    result = {
        "checkpoints": names,
        "split": cfg.split,
        "settings": {
            "radius": cfg.radius,
            "ahead_reach": cfg.ahead_reach,
            "ahead_lateral": cfg.ahead_lateral,
        },
        "fallback_actors": fallbacks,
        "rows": rows,
    }
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "traffic_split.json").write_text(json.dumps(result, indent=1))
    print(
        f"most probable mode's ADE (m) by traffic, {cfg.split or 'every'} split; {fallbacks} "
        "actors a fallback predicts left out:"
    )
    print(traffic.format_table(rows, names))
    log.info("written to %s", output_dir / "traffic_split.json")
    return result


if __name__ == "__main__":
    hydra_entry("traffic_split", run)
