"""Wall time per named stage of a pipeline, measured by timing wrappers patched over the
functions of each stage for the duration of a ``with`` block (the benchmark's cost per stage).

A stage's time is exclusive: what a timed function spends inside another timed function is
counted to the inner one's stage only, so the stages add up to at most the wall time.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

_MISSING = object()


class StageClock:
    """Seconds per stage over every call made inside ``with clock:``.

    Args:
        stages: stage name -> the ``(owner, attribute)`` pairs whose calls it times (an owner
            is a module or a class; methods, class methods and functions are all timed).
    """

    def __init__(self, stages: Mapping[str, Sequence[tuple[Any, str]]]) -> None:
        self.stages = {name: tuple(targets) for name, targets in stages.items()}
        self.seconds = dict.fromkeys(self.stages, 0.0)
        self._inner: list[float] = []
        self._saved: list[tuple[Any, str, Any]] = []

    def _timed(self, stage: str, call: Callable) -> Callable:
        @functools.wraps(call)
        def timed(*args, **kwargs):
            self._inner.append(0.0)
            start = time.perf_counter()
            try:
                return call(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                self.seconds[stage] += elapsed - self._inner.pop()
                if self._inner:
                    self._inner[-1] += elapsed

        return timed

    def __enter__(self) -> StageClock:
        for stage, targets in self.stages.items():
            for owner, attribute in targets:
                self._saved.append((owner, attribute, vars(owner).get(attribute, _MISSING)))
                setattr(owner, attribute, self._timed(stage, getattr(owner, attribute)))
        return self

    def __exit__(self, *exc_info: object) -> None:
        for owner, attribute, original in reversed(self._saved):
            if original is _MISSING:
                delattr(owner, attribute)
            else:
                setattr(owner, attribute, original)
        self._saved.clear()

    def line(self, total_seconds: float, runs: int) -> str:
        """The milliseconds per run of each stage and of ``other`` (``total_seconds`` over
        ``runs`` runs less the stages), largest first."""
        shares = {**self.seconds, "other": max(0.0, total_seconds - sum(self.seconds.values()))}
        ranked = sorted(shares.items(), key=lambda item: -item[1])
        return ", ".join(f"{name} {1e3 * seconds / runs:.1f}" for name, seconds in ranked)


def av2_load_stages() -> dict[str, list[tuple[Any, str]]]:
    """The stages of an AV2 motion scenario's load, conversion and sample building: av2's
    parquet and map reads, our tracks, lane graph (centerlines, widths, boundaries, drivable
    areas) and scenario check, then the builder's lane index (lane areas), goal paths, labels
    and features."""
    from ptnet.data import scenario
    from ptnet.data.goal_paths import LaneIndex
    from ptnet.data.samples import builder
    from ptnet.data.sources.av2 import motion
    from ptnet.data.sources.av2.common import import_av2

    serialization = import_av2("datasets.motion_forecasting.scenario_serialization")
    sample_builder = builder.SampleBuilder
    return {
        "parquet read": [(serialization, "load_argoverse_scenario_parquet")],
        "map read": [(import_av2("map.map_api").ArgoverseStaticMap, "from_json")],
        "tracks": [(motion, "_motion_tracks")],
        "lane graph": [(motion, "lanes_from_map"), (motion, "drivable_areas_from_map")],
        "scenario check": [(scenario.Scenario, "__post_init__")],
        "lane index/areas": [(LaneIndex, "__init__")],
        "goal paths": [(builder, "goal_paths")],
        "labels": [(builder, "goal_labels")],
        "features": [
            (sample_builder, "_goal_features"),
            (sample_builder, "_edge_features"),
            (builder, "goal_frame"),
        ],
    }
