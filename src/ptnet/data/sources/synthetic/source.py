"""The synthetic town as a scenario source for the DataModule."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from ptnet.data.scenario import Scenario
from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.generate import generate_scenarios

_generated: dict[str, list[Scenario]] = {}
"""The town of this process, by cache key: generated once (it is simulated for all logs at
once), then served log by log."""


class SyntheticSource:
    """Scenarios of the seeded synthetic town (no download needed); one record per log."""

    name = "synthetic"

    def __init__(self, config: SyntheticTownConfig, seed: int = 0):
        self.config = config
        self.seed = seed

    def cache_key(self) -> str:
        return f"{self.config!r}|seed={self.seed}"

    def files(self) -> list[Path]:
        return []

    def records(self) -> list[str]:
        return [f"log{log:04d}" for log in range(self.config.num_logs)]

    def load(self, record: str) -> Iterator[Scenario]:
        key = self.cache_key()
        if key not in _generated:
            _generated.clear()
            _generated[key] = generate_scenarios(self.config, self.seed)
        yield from (s for s in _generated[key] if s.log_id == record)

    def splits(self) -> None:
        return None
