"""Does a model use the interaction features? ``python -m ptnet.tasks.interaction_check
ckpt_path=<checkpoint>`` (``conf/interaction_check.yaml``; the checks:
:mod:`ptnet.tools.interaction_check`)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig

from ptnet.checkpoint import load_checkpoint, use_checkpoint_samples
from ptnet.runtime import hydra_entry, open_task
from ptnet.tools import interaction_check as checks

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> dict:
    """Both checks (:mod:`ptnet.tools.interaction_check`) of ``cfg.ckpt_path``; returns what
    the JSON holds."""
    open_task(cfg)
    module, config = load_checkpoint(cfg.ckpt_path)
    data = config["data"]
    if not data["samples"].get("interaction"):
        raise ValueError(
            f"{cfg.ckpt_path} was trained without the interaction features "
            "(data.samples.interaction=false): there is nothing to check"
        )
    check = cfg.check
    rows, profiles = checks.standing_car_check(
        module, data, list(check.speeds), check.past_accel, check.gap, data["dt"]
    )
    use_checkpoint_samples(cfg.data, data)
    samples = instantiate(cfg.data).split_samples(check.split, rows="training")
    hidden = checks.hidden_leader_check(
        module,
        samples,
        cfg.data.eval_batch_size,
        check.slow_leader,
        check.near_leader,
        data["samples"]["leader_reach"],
    )
    output_dir = Path(cfg.paths.output_dir)
    figure = checks.plot_profiles(
        profiles, max(check.speeds), data["dt"], output_dir / "standing_car.png"
    )
    capped = getattr(module.net, "leader_cap", None) is not None
    result = {
        "checkpoint": str(cfg.ckpt_path),
        "leader_cap": capped,
        "standing_car": rows,
        "leader_hidden": hidden,
    }
    (output_dir / "interaction_check.json").write_text(json.dumps(result, indent=1))
    cap = "with the leader cap" if capped else "without a leader cap"
    print(f"standing car {check.gap:g} m ahead (most probable mode per branch; {cap}):")
    print(checks.format_table(rows))
    print(f"\nleader hidden, {check.split or 'all'} split: {json.dumps(hidden, indent=1)}")
    print(f"\nfigure: {figure}")
    return result


if __name__ == "__main__":
    hydra_entry("interaction_check", run)
