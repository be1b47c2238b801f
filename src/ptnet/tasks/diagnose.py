"""The decoder floor of a data config: ``python -m ptnet.tasks.diagnose [split=test] [data=...]
[model.decoder.<key>=...]`` (``conf/diagnose.yaml``; what it measures:
:mod:`ptnet.tools.diagnosis.floor_report`)."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ptnet.data.samples.store import SampleSet
from ptnet.models.decoders.lateral_offset import OffsetProfile
from ptnet.models.decoders.map_free_path import CurvatureProfile
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.runtime import hydra_entry, open_task
from ptnet.tools.diagnosis import floor_report, manoeuvres

log = logging.getLogger(__name__)


def _samples(cfg: DictConfig) -> SampleSet:
    """The labelled (training) samples of ``cfg.data``, all of them or those of the split
    ``cfg.split``."""
    return instantiate(cfg.data).split_samples(cfg.get("split"), rows="training")


def _decoder(cfg: DictConfig) -> PurePursuitDecoder:
    if cfg.model.get("decoder") is None:
        raise ValueError(
            f"model={cfg.model.get('name')} has no model.decoder: the decoder floor needs a "
            "Pure Pursuit model (model=ptnet or model=ptnet_plus)"
        )
    decoder = instantiate(cfg.model.decoder).eval()
    if not math.isclose(decoder.output_dt, cfg.data.dt):
        raise ValueError(
            f"model.decoder.output_dt ({decoder.output_dt} s) must equal data.dt "
            f"({cfg.data.dt} s): the ground-truth profile is taken per data step"
        )
    return decoder


def _offset_profile(cfg: DictConfig) -> OffsetProfile | None:
    """The offset profile of ``model.lateral_offset`` to fit, or None for a model without
    lateral offsets (or with them disabled)."""
    settings = cfg.model.get("lateral_offset")
    if settings is None or not settings.enabled:
        return None
    return OffsetProfile(tuple(settings.stations), settings.allowance)


def _map_free_profile(cfg: DictConfig, decoder: PurePursuitDecoder) -> CurvatureProfile | None:
    """The curvature profile of ``model.map_free_path`` to fit, or None for a model with the
    fixed map-free arc (without the setting or with it disabled)."""
    settings = cfg.model.get("map_free_path")
    if settings is None or not settings.enabled:
        return None
    return CurvatureProfile(tuple(settings.stations), settings.max_curvature, decoder.max_curvature)


def run(cfg: DictConfig) -> dict:
    """Build the samples, measure the decoder floor per manoeuvre class, print the table and
    write ``diagnose.json`` / ``diagnose.txt`` and the figures (``label_audit.png``, and
    ``lane_misses.png`` where a future on the lanes follows no lane path) into
    ``cfg.paths.output_dir``; returns the JSON content."""
    open_task(cfg)
    decoder = _decoder(cfg)
    samples = _samples(cfg)
    offsets = _offset_profile(cfg)
    map_free = _map_free_profile(cfg, decoder)
    family = floor_report.map_free_family(map_free)
    actors = floor_report.actor_diagnostics(
        decoder, samples, cfg.data.eval_batch_size, offsets, map_free
    )
    rows = floor_report.floor_rows(actors, tuple(cfg.model.module.speed_bands))
    if rows["all"]["labelled"] == 0:
        log.warning(
            "none of the %d actors has a labelled goal path (goal_match & goal_mask): the "
            "decoder floor is undefined; check data.samples (match_allowance, match_heading)",
            len(samples),
        )
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    per_log = floor_report.log_label_shares(samples)
    audit = floor_report.audit_figure(
        samples, cfg.audit_samples, cfg.seed, output_dir / "label_audit.png"
    )
    log.info("label audit figure of %d samples: %s", cfg.audit_samples, audit)
    misses = floor_report.lane_misses(samples)
    if misses:
        drawn = floor_report.audit_figure(
            samples,
            cfg.audit_samples,
            cfg.seed,
            output_dir / "lane_misses.png",
            among=[miss["sample"] for miss in misses],
        )
        log.info(
            "futures that stay on the lanes but follow no lane path: %d (reasons: %s); up to "
            "%d of them drawn in %s, all listed under lane_misses in diagnose.json",
            len(misses),
            ", ".join(
                f"{reason} {sum(m['reason'] == reason for m in misses)}"
                for reason in floor_report.LANE_MISS_KINDS
            ),
            cfg.audit_samples,
            drawn,
        )
    report = {
        "split": cfg.get("split"),
        "profile": "a_t = (v_t - v_{t-1}) / dt, v_0 = current speed",
        "decoder": OmegaConf.to_container(cfg.model.decoder, resolve=True),
        "lateral_offset": (
            None
            if offsets is None
            else OmegaConf.to_container(cfg.model.lateral_offset, resolve=True)
        ),
        "map_free_path": {
            "family": family,
            "description": floor_report.MAP_FREE_FAMILIES[family],
            "settings": (
                None
                if map_free is None
                else OmegaConf.to_container(cfg.model.map_free_path, resolve=True)
            ),
        },
        "thresholds": {name: getattr(manoeuvres, name) for name in floor_report.THRESHOLDS},
        "rows": rows,
        "logs": per_log,
        "lane_misses": misses,
    }
    table = (
        floor_report.format_table(rows, family) + "\n\n" + floor_report.format_log_shares(per_log)
    )
    print(table)
    (output_dir / "diagnose.json").write_text(json.dumps(report, indent=2))
    (output_dir / "diagnose.txt").write_text(table + "\n")
    log.info("decoder floor written to %s", output_dir / "diagnose.json")
    return report


if __name__ == "__main__":
    hydra_entry("diagnose", run)
