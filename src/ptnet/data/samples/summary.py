"""What preprocessing read, kept and dropped, and why: :class:`PreprocessSummary`."""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields

from ptnet.data.path_config import PathCounts
from ptnet.data.samples.labels import LABEL_KINDS
from ptnet.data.scenario import Repair
from ptnet.metrics.feasibility import VIOLATION_KEYS

log = logging.getLogger(__name__)


def lane_label_share_on_map(
    counts: Mapping[str, int], on_lanes: bool = False
) -> tuple[int, float | None]:
    """From actor counts per label kind: the actors with a future that stays on the map (with
    ``on_lanes``: on the lanes, ``off_lane`` left out too), and the share of them with a lane
    label, lane changes included (None when there are none)."""
    left_out = ("no_future", "off_map", "off_lane") if on_lanes else ("no_future", "off_map")
    on_map = sum(counts[k] for k in LABEL_KINDS if k not in left_out)
    lane = counts["lane"] + counts["lane_change"]
    return on_map, (lane / on_map if on_map else None)


@dataclass
class PreprocessSummary:
    """What preprocessing read, kept and dropped, and why. Logged after every build.

    ``map_repairs`` maps the detail of each :class:`~ptnet.data.scenario.Repair` the converters
    reported to ``(kind, count)``; keyed by detail, a map file shared by many scenarios counts
    once. ``paths_without_lane_width`` counts the map paths (lane and lane-change paths) with a
    lane the map gives no width over the stretch their ``goal_lane_width`` averages, where
    ``default_lane_width`` stood in.
    """

    scenarios_read: int = 0
    scenarios_skipped: Counter = field(default_factory=Counter)
    skipped_names: list[str] = field(default_factory=list)
    actors_seen: int = 0
    actors_kept: int = 0
    actors_dropped: Counter = field(default_factory=Counter)
    paths: PathCounts = field(default_factory=PathCounts)
    map_free_labels: int = 0
    paths_without_lane_width: int = 0
    label_kinds: Counter = field(default_factory=Counter)
    ground_truth_checked: int = 0
    ground_truth_violations: Counter = field(default_factory=Counter)
    map_repairs: dict[str, tuple[str, int]] = field(default_factory=dict)
    interaction_paths: int = 0
    paths_with_leader: int = 0
    paths_with_conflict_area: int = 0
    paths_with_conflict: int = 0
    scenarios_without_intersections: int = 0
    scenarios_without_future: int = 0
    evaluated_scenarios: int = 0
    evaluated: Counter = field(default_factory=Counter)
    evaluated_without_future: int = 0
    evaluated_standing_served: int = 0
    fallbacks: Counter = field(default_factory=Counter)
    not_evaluated: Counter = field(default_factory=Counter)
    population_problems: Counter = field(default_factory=Counter)
    population_names: list[str] = field(default_factory=list)
    scene: Counter = field(default_factory=Counter)

    def merge(self, other: PreprocessSummary) -> None:
        """Add the counts of ``other`` (from another worker) into this summary: numbers are
        summed, counters and the path counts added, lists extended, the repairs united."""
        for item in fields(self):
            mine, theirs = getattr(self, item.name), getattr(other, item.name)
            if isinstance(mine, Counter):
                mine.update(theirs)
            elif isinstance(mine, PathCounts):
                mine.add(theirs)
            elif isinstance(mine, list):
                mine.extend(theirs)
            elif isinstance(mine, dict):
                mine.update(theirs)
            else:
                setattr(self, item.name, mine + theirs)

    def to_json(self) -> dict:
        """This summary as JSON values (for the cache's metadata; :meth:`from_json` reads it)."""
        out = {}
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, PathCounts):
                value = vars(value)
            elif isinstance(value, dict):
                value = {key: list(v) if isinstance(v, tuple) else v for key, v in value.items()}
            out[item.name] = value
        return out

    @classmethod
    def from_json(cls, values: Mapping) -> PreprocessSummary:
        """The summary :meth:`to_json` wrote.

        Raises:
            ValueError: a field is missing or unknown (metadata of another version).
        """
        summary = cls()
        names = {item.name for item in fields(cls)}
        if set(values) != names:
            raise ValueError(
                f"summary fields differ: missing {sorted(names - set(values))}, "
                f"unknown {sorted(set(values) - names)}"
            )
        for name in names:
            mine, value = getattr(summary, name), values[name]
            if isinstance(mine, Counter):
                value = Counter(value)
            elif isinstance(mine, PathCounts):
                value = PathCounts(**value)
            elif isinstance(mine, dict):
                value = {key: tuple(v) for key, v in value.items()}
            setattr(summary, name, value)
        return summary

    def add_repairs(self, repairs: Iterable[Repair]) -> None:
        """Note the map repairs of a scenario (a detail seen before is not counted again)."""
        for repair in repairs:
            self.map_repairs[repair.detail] = (repair.kind, repair.count)

    def note_population(self, scenario_id: str, problem: str) -> None:
        """Count (and name) a scenario whose evaluated population misses an actor."""
        self.population_problems[problem] += 1
        self.population_names.append(f"{scenario_id}: {problem}")

    def skip_scenario(self, name: str, reason: str) -> None:
        self.scenarios_skipped[reason] += 1
        self.skipped_names.append(f"{name}: {reason}")

    def lines(self) -> list[str]:
        repaired = Counter()
        for kind, count in self.map_repairs.values():
            repaired[kind] += count
        out = [
            f"scenarios read: {self.scenarios_read}, "
            f"skipped: {sum(self.scenarios_skipped.values())}"
            + "".join(f", {k}: {v}" for k, v in sorted(self.scenarios_skipped.items())),
            f"actors seen: {self.actors_seen}, kept: {self.actors_kept}"
            + "".join(f", dropped {k}: {v}" for k, v in sorted(self.actors_dropped.items())),
            f"map-based paths: {self.paths.map_paths} (lane changes: "
            f"{self.paths.lane_change_paths}, of them at junction exits: "
            f"{self.paths.exit_change_paths}; entry paths of actors without a start lane: "
            f"{self.paths.entry_paths}), capped: {self.paths.capped_paths}, "
            f"degenerate dropped: {self.paths.degenerate_paths}, actors with no lane nearby "
            f"(map-free path only): {self.paths.actors_without_lane}, "
            f"map-free labels: {self.map_free_labels}, map paths ending at the map's edge "
            f"within reach at the decoder's largest acceleration (extended straight): "
            f"{self.paths.map_edge_paths}",
            f"map paths with a lane of unknown width within reach (default_lane_width stands "
            f"in for it): {self.paths_without_lane_width} of {self.paths.map_paths}",
            self.label_line(),
            f"ground truth of {self.ground_truth_checked} moving actors violating the "
            "feasibility limits: "
            + ", ".join(
                f"{key} {self.ground_truth_violation_rate(key):.2%}"
                for key in (*VIOLATION_KEYS, "any")
            ),
            f"map elements dropped by the converter: {sum(repaired.values())}"
            + "".join(f", {k}: {v}" for k, v in sorted(repaired.items())),
        ]
        if self.interaction_paths:
            paths = self.interaction_paths
            out += [
                f"goal paths with an actor ahead (interaction features): {self.paths_with_leader}"
                f" of {paths} ({self.paths_with_leader / paths:.1%})",
                f"goal paths entering a junction conflict area: {self.paths_with_conflict_area}"
                f" of {paths} ({self.paths_with_conflict_area / paths:.1%}); with another actor"
                f" in it or entering it: {self.paths_with_conflict}"
                f" ({self.paths_with_conflict / paths:.1%})",
            ]
            if self.scenarios_without_intersections:
                out.append(
                    "scenarios whose map marks no intersection lanes (no conflict areas): "
                    f"{self.scenarios_without_intersections}"
                )
        if self.scene:
            out.append(self.scene_line())
        out.append(self.population_line())
        out += [f"skipped {name}" for name in self.skipped_names[:20]]
        if len(self.skipped_names) > 20:
            out.append(f"... and {len(self.skipped_names) - 20} more skipped scenarios")
        out += [f"evaluation: {name}" for name in self.population_names[:20]]
        if len(self.population_names) > 20:
            out.append(f"... and {len(self.population_names) - 20} more evaluation problems")
        details = sorted(self.map_repairs)
        out += [f"repaired {detail}" for detail in details[:20]]
        if len(details) > 20:
            out.append(f"... and {len(details) - 20} more repairs")
        return out

    def scene_line(self) -> str:
        """The scene context's counts (:func:`ptnet.data.samples.scene.scene_context`)."""
        scene = self.scene
        return (
            f"scene context: neighbours kept {scene['neighbours']}, beyond the cap "
            f"{scene['neighbours_beyond_cap']}; history steps of the kept neighbours unusable "
            f"(gaps, non-finite; masked) {scene['neighbour_steps_missing']}; steps of any "
            f"track not finite (zeroed and masked) {scene['neighbour_steps_not_finite']}; "
            f"actors with no neighbour and no lane in range {scene['actors_alone']}"
        )

    def population_line(self) -> str:
        """The evaluated actors by group, the fallback uses by reason, those without a
        recorded future, the tracks population ``moving`` left out by reason, and the
        population's problems."""
        groups = ", ".join(f"{k} {v}" for k, v in sorted(self.evaluated.items()) if k)
        fallbacks = ", ".join(f"{k} {v}" for k, v in sorted(self.fallbacks.items())) or "none"
        line = (
            f"evaluated: {groups or 'no actor'} in {self.evaluated_scenarios} scenarios; "
            f"fallback predictions: {fallbacks}; standing now, served by the model: "
            f"{self.evaluated_standing_served}; without a recorded future (predicted, not "
            f"scored): {self.evaluated_without_future} actors, "
            f"{self.scenarios_without_future} scenarios"
        )
        if self.not_evaluated:
            line += "; not evaluated (from the history): " + ", ".join(
                f"{k} {v}" for k, v in sorted(self.not_evaluated.items())
            )
        if self.population_problems:
            line += "; " + ", ".join(
                f"{k}: {v}" for k, v in sorted(self.population_problems.items())
            )
        return line

    def label_line(self) -> str:
        """Shares of the labelled actors by :data:`LABEL_KINDS`, and the lane-label share of
        the actors whose future stays on the map, and on the lanes."""
        total = sum(self.label_kinds[k] for k in LABEL_KINDS if k != "no_future")
        on_map, lane_share = lane_label_share_on_map(self.label_kinds)
        on_lanes, lane_share_on_lanes = lane_label_share_on_map(self.label_kinds, on_lanes=True)
        shares = ", ".join(
            f"{kind} {self.label_kinds[kind] / max(1, total):.1%}"
            for kind in LABEL_KINDS
            if kind != "no_future"
        )
        return (
            f"labels of {total} actors: {shares}; lane labels (lane changes included) of the "
            f"{on_map} whose future stays on the map: {lane_share or 0.0:.1%}, of the "
            f"{on_lanes} whose future stays on the lanes: {lane_share_on_lanes or 0.0:.1%}"
        )

    def ground_truth_violation_rate(self, key: str) -> float:
        """Share of checked ground-truth futures violating limit ``key`` (or ``"any"``)."""
        return self.ground_truth_violations[key] / max(1, self.ground_truth_checked)

    def log(self) -> None:
        for line in self.lines():
            log.info("preprocessing: %s", line)
