"""The decoder-floor diagnostic that ``python -m ptnet.tasks.diagnose`` runs.

Executes every actor's ground-truth acceleration profile with the model's Pure Pursuit decoder
along each of its labelled goal paths (:mod:`ptnet.tools.diagnosis.decoder_floor`) and reports, per
ground-truth manoeuvre class (:mod:`ptnet.tools.diagnosis.manoeuvres`), the share of actors, the
share of each label kind (:data:`LABEL_GROUPS`; the JSON also by the finer sample ``label_kind``)
and the floor ADE / FDE (mean and 90th percentile, metres, over the labelled actors of the class)
and its cross-track share, then the same floor with fitted lateral offsets (the profile of
``model.lateral_offset`` fitted to the ground truth per labelled path; skipped for a model
without lateral offsets), plus an ``all`` row and a ``lane_labelled`` row (actors with a lane
or lane-change label), then one row per band of the actors' current speed (``speed <band>``, the
bands of ``test/by_speed/``, :mod:`ptnet.metrics.speed_bands`): whether the decoder can follow
the futures of fast actors is what their floor says.
Then, per log, the shares of the label kinds and the lane-label share of the actors whose future
stays on the map; ``label_audit.png``, ``audit_samples`` random samples with their goal paths
and labels; and the *lane misses* (:func:`lane_misses`), the futures that stay on the lanes but
follow no lane path, listed in the JSON and drawn (up to ``audit_samples``) in
``lane_misses.png``, so that what keeps a log's lane-label share down can be looked at. The
map-free labels' floors are those of the map-free path family the model uses
(:data:`MAP_FREE_FAMILIES`): the fixed arc, or with a learned map-free path the family's member
fitted to the ground truth. Prints the tables and writes ``diagnose.json``, ``diagnose.txt``
and the figures into the run's output dir.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from ptnet.data.batch import Batch
from ptnet.data.samples.labels import LABEL_KINDS
from ptnet.data.samples.store import SampleSet
from ptnet.data.samples.summary import lane_label_share_on_map
from ptnet.metrics.speed_bands import DEFAULT_EDGES, band_index, band_names, check_edges
from ptnet.models.decoders.lateral_offset import OffsetProfile
from ptnet.models.decoders.map_free_path import CurvatureProfile
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.tools.diagnosis.decoder_floor import DecoderFloor, decoder_floor, fitted_offset_floor
from ptnet.tools.diagnosis.manoeuvres import MANOEUVRES, classify_manoeuvres
from ptnet.viz.plots import LabelledSample, plot_label_audit

log = logging.getLogger(__name__)

SPEED_ROW = "speed "
"""The prefix of the rows of a current-speed band (:func:`floor_rows`)."""

LABEL_GROUPS = ("lane", "lane_change", "map_free", "none")
"""The report's label columns: a lane path of the actor's own lanes, a lane-change path, the
map-free path (for any of its reasons in :data:`~ptnet.data.samples.labels.LABEL_KINDS`), no label
(samples built without a future)."""


def label_groups(label_kind: torch.Tensor) -> torch.Tensor:
    """Sample ``label_kind`` ``[N]`` (indices into ``LABEL_KINDS``) -> indices into
    :data:`LABEL_GROUPS`."""
    named = {"lane": "lane", "lane_change": "lane_change", "no_future": "none"}
    lookup = torch.tensor([LABEL_GROUPS.index(named.get(kind, "map_free")) for kind in LABEL_KINDS])
    return lookup[label_kind.long()]


THRESHOLDS = (
    "TURN_HEADING",
    "LANE_CHANGE_LATERAL",
    "LANE_CHANGE_HEADING",
    "STOP_SPEED",
    "MOVING_SPEED",
)
"""Names of the manoeuvre thresholds of :mod:`ptnet.tools.diagnosis.manoeuvres`, reported in the
JSON."""


MAP_FREE_FAMILIES = {
    "fixed_arc": "the sample's fixed map-free arc",
    "learned": "the learned map-free path (curvature profile) fitted to the ground truth",
}
"""The map-free path families whose floor the map-free labels get, by name."""


def map_free_family(map_free: CurvatureProfile | None) -> str:
    """The :data:`MAP_FREE_FAMILIES` name of a model with ``map_free`` (None: the fixed arc)."""
    return "fixed_arc" if map_free is None else "learned"


FLOOR_FIELDS = DecoderFloor._fields
"""Per-actor floor values: ``ade``, ``fde``, ``cte``, ``cte_share``; with fitted offsets the same
with a ``fit_`` prefix."""


def actor_diagnostics(
    decoder: PurePursuitDecoder,
    samples: SampleSet,
    batch_size: int,
    offsets: OffsetProfile | None = None,
    map_free: CurvatureProfile | None = None,
) -> dict[str, torch.Tensor]:
    """Per actor ``[N]``: manoeuvre class, current speed (m/s), label kind and the floor's
    :data:`FLOOR_FIELDS` (NaN when unlabelled), with ``offsets`` also those of the floor with
    fitted offsets (prefixed ``fit_``), in batches of ``batch_size`` actors; with ``map_free``
    (the model's learned map-free path) the map-free labels' floors are its fitted member's."""
    names = ["manoeuvre", "speed", "label", "label_kind", *FLOOR_FIELDS]
    if offsets is not None:
        names += [f"fit_{name}" for name in FLOOR_FIELDS]
    parts: dict[str, list[torch.Tensor]] = {name: [] for name in names}
    for start in range(0, len(samples), batch_size):
        rows = slice(start, start + batch_size)
        batch = Batch.from_tensors(samples.tensors, rows)
        kind = samples.tensors["label_kind"][rows].long()
        kinds = label_groups(kind)
        parts["label"].append(kinds)
        parts["label_kind"].append(kind)
        parts["speed"].append(batch.current_speed)
        parts["manoeuvre"].append(
            classify_manoeuvres(
                batch.future,
                batch.future_heading,
                batch.future_speed,
                batch.current_speed,
                kinds == LABEL_GROUPS.index("map_free"),
            )
        )
        for name, value in decoder_floor(decoder, batch, map_free)._asdict().items():
            parts[name].append(value)
        if offsets is not None:
            fitted = fitted_offset_floor(decoder, offsets, batch, map_free=map_free)
            for name, value in fitted._asdict().items():
                parts[f"fit_{name}"].append(value)
    return {name: torch.cat(values) for name, values in parts.items()}


def _mean_p90(values: torch.Tensor) -> tuple[float | None, float | None]:
    values = values[~values.isnan()].double()
    if len(values) == 0:
        return None, None
    return float(values.mean()), float(torch.quantile(values, 0.9))


def floor_summary(actors: dict[str, torch.Tensor], rows: torch.Tensor, prefix: str = "") -> dict:
    """Mean and 90th percentile of the floor ADE and FDE, mean CTE and mean CTE share of the
    actors ``rows`` (of the floor named by ``prefix``, "" or "fit_")."""
    ade_mean, ade_p90 = _mean_p90(actors[f"{prefix}ade"][rows])
    fde_mean, fde_p90 = _mean_p90(actors[f"{prefix}fde"][rows])
    return {
        "ade_mean": ade_mean,
        "ade_p90": ade_p90,
        "fde_mean": fde_mean,
        "fde_p90": fde_p90,
        "cte_mean": _mean_p90(actors[f"{prefix}cte"][rows])[0],
        "cte_share": _mean_p90(actors[f"{prefix}cte_share"][rows])[0],
    }


def summary_row(actors: dict[str, torch.Tensor], rows: torch.Tensor) -> dict:
    """The report line of the actors selected by ``rows`` ``[N]`` (bool) among ``actors``."""
    count = int(rows.sum())
    kinds = actors["label"][rows]
    fine = actors["label_kind"][rows]
    row = {
        "actors": count,
        "share": count / len(rows),
        "label_share": {
            group: (int((kinds == i).sum()) / count if count else 0.0)
            for i, group in enumerate(LABEL_GROUPS)
        },
        "label_kind_share": {
            kind: (int((fine == i).sum()) / count if count else 0.0)
            for i, kind in enumerate(LABEL_KINDS)
        },
        "labelled": int((kinds != LABEL_GROUPS.index("none")).sum()),
        **floor_summary(actors, rows),
    }
    if "fit_ade" in actors:
        row["fitted_offsets"] = floor_summary(actors, rows, "fit_")
    return row


def floor_rows(
    actors: dict[str, torch.Tensor], speed_edges: tuple[float, ...] = DEFAULT_EDGES
) -> dict[str, dict]:
    """Report rows: one per manoeuvre class, then ``all`` and ``lane_labelled``, then (where
    ``actors`` has their ``speed``) ``speed <band>`` for the bands between ``speed_edges``
    (m/s)."""
    classes = actors["manoeuvre"]
    rows = {name: summary_row(actors, classes == i) for i, name in enumerate(MANOEUVRES)}
    rows["all"] = summary_row(actors, torch.ones_like(actors["label"], dtype=torch.bool))
    lane = torch.tensor([LABEL_GROUPS.index("lane"), LABEL_GROUPS.index("lane_change")])
    rows["lane_labelled"] = summary_row(actors, torch.isin(actors["label"], lane))
    if "speed" in actors:
        edges = check_edges(speed_edges)
        band = band_index(actors["speed"], edges)
        for i, name in enumerate(band_names(edges)):
            rows[f"{SPEED_ROW}{name}"] = summary_row(actors, band == i)
    return rows


def format_table(rows: dict[str, dict], family: str = "fixed_arc") -> str:
    """The report rows as a fixed-width text table (shares in percent, errors in metres),
    headed by the map-free path ``family`` (a :data:`MAP_FREE_FAMILIES` name) the map-free
    labels' floors are of."""

    def number(value: float | None) -> str:
        return "-" if value is None else f"{value:.3f}"

    def percent(value: float | None) -> str:
        return "-" if value is None else f"{100 * value:.0f}%"

    header = (
        f"{'class':<14}{'actors':>8}{'share':>8}{'lane':>8}{'lane-chg':>9}{'map-free':>9}"
        f"{'none':>7}"
        f"{'ADE':>8}{'ADE p90':>9}{'FDE':>8}{'FDE p90':>9}{'CTE%':>6}"
        f"{'fit ADE':>9}{'fit FDE':>9}{'CTE%':>6}"
    )
    lines = [f"map-free labels: {MAP_FREE_FAMILIES[family]} ({family})", header, "-" * len(header)]
    speed_rows = [name for name in rows if name.startswith(SPEED_ROW)]
    for name, row in rows.items():
        if name == "all" or speed_rows[:1] == [name]:
            lines.append("-" * len(header))
        shares = row["label_share"]
        fitted = row.get("fitted_offsets", {})
        lines.append(
            f"{name:<14}{row['actors']:>8}{100 * row['share']:>7.1f}%"
            f"{100 * shares['lane']:>7.1f}%{100 * shares['lane_change']:>8.1f}%"
            f"{100 * shares['map_free']:>8.1f}%{100 * shares['none']:>6.1f}%"
            f"{number(row['ade_mean']):>8}"
            f"{number(row['ade_p90']):>9}{number(row['fde_mean']):>8}{number(row['fde_p90']):>9}"
            f"{percent(row['cte_share']):>6}"
            f"{number(fitted.get('ade_mean')):>9}{number(fitted.get('fde_mean')):>9}"
            f"{percent(fitted.get('cte_share')):>6}"
        )
    return "\n".join(lines)


def log_label_shares(samples: SampleSet) -> dict[str, dict]:
    """Per log: its actors, the share of each sample ``label_kind``, and the lane-label share
    (lane changes included) of the actors whose future stays on the map."""
    logs = samples.sample_logs()
    kinds = samples.tensors["label_kind"].numpy()
    shares = {}
    for log_id in sorted(set(logs)):
        mine = kinds[logs == log_id]
        counts = {kind: int((mine == i).sum()) for i, kind in enumerate(LABEL_KINDS)}
        shares[str(log_id)] = {
            "actors": len(mine),
            "label_kind_share": {kind: count / len(mine) for kind, count in counts.items()},
            "lane_label_share_on_map": lane_label_share_on_map(counts)[1],
            "lane_label_share_on_lanes": lane_label_share_on_map(counts, on_lanes=True)[1],
        }
    return shares


LANE_MISS_KINDS = ("no_lane", "heading", "lateral")
"""The label kinds of the futures that stay on the lanes but follow no lane path: the ones
the per-log lane-label share of the futures on the lanes counts against."""


def lane_misses(samples: SampleSet) -> list[dict]:
    """Every sample whose future stays on the lanes and follows no lane path
    (:data:`LANE_MISS_KINDS`): its index, log, scene, track, reason and current speed (m/s)."""
    tensors = samples.tensors
    kinds = tensors["label_kind"].numpy()
    missed = np.flatnonzero(np.isin(kinds, [LABEL_KINDS.index(k) for k in LANE_MISS_KINDS]))
    logs = samples.sample_logs()
    scenes = tensors["scene"].numpy()
    return [
        {
            "sample": int(i),
            "log": str(logs[i]),
            "scene": samples.scene_ids[scenes[i]],
            "track": samples.track_ids[i],
            "reason": LABEL_KINDS[kinds[i]],
            "speed": round(float(tensors["current_speed"][i]), 2),
        }
        for i in missed
    ]


def audit_figure(
    samples: SampleSet, count: int, seed: int, path: Path, among: list[int] | None = None
) -> Path:
    """:func:`~ptnet.viz.plots.plot_label_audit` of ``count`` random samples (seeded), drawn
    from the sample indices ``among`` (None: every sample)."""
    pool = torch.arange(len(samples)) if among is None else torch.tensor(among, dtype=torch.long)
    generator = torch.Generator().manual_seed(seed)
    chosen = pool[torch.randperm(len(pool), generator=generator)[:count]].sort().values
    logs = samples.sample_logs()
    tensors = samples.tensors
    panels = []
    for i in chosen.tolist():
        valid = tensors["goal_mask"][i].numpy()
        panels.append(
            LabelledSample(
                title=f"{logs[i]} #{i}: {LABEL_KINDS[int(tensors['label_kind'][i])]}",
                history=tensors["history"][i].numpy(),
                future=tensors["future"][i].numpy(),
                paths=tensors["goal_paths"][i].numpy()[valid],
                labelled=tensors["goal_match"][i].numpy()[valid],
                map_free=tensors["goal_is_map_free"][i].numpy()[valid],
                lane_change=tensors["goal_is_lane_change"][i].numpy()[valid],
            )
        )
    return plot_label_audit(panels, path)


def format_log_shares(per_log: dict[str, dict], limit: int = 20) -> str:
    """Per log (the first ``limit``): actors, lane-label share of the futures on the map and
    of those on the lanes, and the map-free reasons, as text."""
    reasons = [k for k in LABEL_KINDS if k not in ("lane", "lane_change", "no_future")]
    lines = [
        f"{'log':<40}{'actors':>7}{'lane on map':>12}{'on lanes':>10}"
        + "".join(f"{r:>9}" for r in reasons)
    ]
    for log_id, row in list(per_log.items())[:limit]:
        cells = []
        for key, width in (("lane_label_share_on_map", 12), ("lane_label_share_on_lanes", 10)):
            share = row[key]
            cells.append(
                f"{100 * share:>{width - 1}.1f}%" if share is not None else "-".rjust(width)
            )
        lines.append(
            f"{log_id[-40:]:<40}{row['actors']:>7}"
            + "".join(cells)
            + "".join(f"{100 * row['label_kind_share'][r]:>8.1f}%" for r in reasons)
        )
    if len(per_log) > limit:
        lines.append(f"... and {len(per_log) - limit} more logs (all in diagnose.json)")
    return "\n".join(lines)
