"""The synthetic town as a scenario source for the DataModule."""

from __future__ import annotations

from collections.abc import Iterator

from ptnet.data.scenario import Scenario
from ptnet.data.synthetic.generate import SyntheticTownConfig, generate_scenarios


class SyntheticSource:
    """Scenarios of the seeded synthetic town (no download needed)."""

    name = "synthetic"

    def __init__(self, config: SyntheticTownConfig, seed: int = 0):
        self.config = config
        self.seed = seed

    def cache_key(self) -> str:
        return f"{self.config!r}|seed={self.seed}"

    def scenarios(self) -> Iterator[Scenario]:
        yield from generate_scenarios(self.config, self.seed)
