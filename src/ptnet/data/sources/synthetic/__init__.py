"""Synthetic town dataset: procedural road networks, simulated traffic, scenarios.

``generate_scenarios(SyntheticTownConfig(), seed)`` returns a deterministic list of
:class:`~ptnet.data.scenario.Scenario` objects; ``python -m ptnet.data.sources.synthetic --logs N``
benchmarks it.
"""

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.generate import (
    generate_scenarios,
    moving_vehicle_samples,
    simulate_town_logs,
)
from ptnet.data.sources.synthetic.simulation import SimulatedLogs
from ptnet.data.sources.synthetic.town import Town, build_town

__all__ = [
    "SimulatedLogs",
    "SyntheticTownConfig",
    "Town",
    "build_town",
    "generate_scenarios",
    "moving_vehicle_samples",
    "simulate_town_logs",
]
