"""Synthetic town dataset: simulate logs, cut them into windows, emit :class:`Scenario` objects.

Every log is one town (log ``l`` uses town ``l % towns``) driven by ``vehicles_per_log`` simulated
vehicles plus ``parked_per_log`` parked ones, simulated once over ``warmup + log_duration``
seconds (the logs generated together at once, see :mod:`ptnet.data.sources.synthetic.simulation`).
Windows of ``history_steps + 1 + future_steps`` recording steps are cut every ``window_stride``
seconds; in each window the history steps (before ``current_index``) carry correlated tracker
noise while the current step and the future are the true motion. The output is a deterministic
function of ``(config, seed)``; log ``l`` depends only on the seed and ``l`` (not on
``num_logs``), so any subset of the logs can be generated on its own (``logs=``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ptnet.data.scenario import VEHICLE, Scenario, Track
from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.simulation import SimulatedLogs, simulate_logs
from ptnet.data.sources.synthetic.town import Town, build_town, readonly


def _seed_sequences(seed: int) -> tuple[np.random.SeedSequence, ...]:
    """Independent streams for towns, logs and observation noise."""
    return tuple(np.random.SeedSequence(seed).spawn(3))


def _children(
    sequence: np.random.SeedSequence, indices: Sequence[int]
) -> list[np.random.SeedSequence]:
    """Children ``indices`` of ``sequence``, the ones ``sequence.spawn(n)`` gives for any ``n``
    beyond them (child ``i`` depends on nothing but ``i``)."""
    return [
        np.random.SeedSequence(
            sequence.entropy, spawn_key=(*sequence.spawn_key, i), pool_size=sequence.pool_size
        )
        for i in indices
    ]


def _log_indices(config: SyntheticTownConfig, logs: Sequence[int] | None) -> list[int]:
    """``logs`` (default all ``config.num_logs``) as a list of distinct log indices.

    Raises:
        ValueError: if ``logs`` is empty, repeats a log or names one outside
            ``range(config.num_logs)``.
    """
    if logs is None:
        return list(range(config.num_logs))
    indices = [int(log) for log in logs]
    if not indices or len(set(indices)) < len(indices):
        raise ValueError(f"logs must be distinct log indices, at least one, got {indices}")
    outside = [log for log in indices if not 0 <= log < config.num_logs]
    if outside:
        raise ValueError(f"logs {outside} are outside range({config.num_logs}) (num_logs)")
    return indices


def simulate_town_logs(
    config: SyntheticTownConfig, seed: int, logs: Sequence[int] | None = None
) -> tuple[list[Town], SimulatedLogs]:
    """Build the towns and simulate the true motion of the logs ``logs`` (default all
    ``config.num_logs``, in that order) without observation noise.

    Returns the towns the logs use, by number (``Town.index``), and the logs, whose
    ``town_of_log`` indexes that list (all logs: it is the town number).

    Raises:
        ValueError: if ``logs`` is empty, repeats a log or names one outside
            ``range(config.num_logs)``.
    """
    town_seeds, log_seeds, _ = _seed_sequences(seed)
    indices = _log_indices(config, logs)
    town_numbers = sorted({log % config.towns for log in indices})
    towns = [
        build_town(t, config, np.random.default_rng(s))
        for t, s in zip(town_numbers, _children(town_seeds, town_numbers), strict=True)
    ]
    town_of_log = np.searchsorted(town_numbers, np.array(indices) % config.towns)
    rngs = [np.random.default_rng(s) for s in _children(log_seeds, indices)]
    return towns, simulate_logs(towns, town_of_log, rngs, config)


def _observation_noise(
    logs: SimulatedLogs, log_indices: Sequence[int], config: SyntheticTownConfig, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """AR(1) tracker noise for position ``[L, V, T, 2]`` (metres), heading ``[L, V, T]``
    (radians) and velocity ``[L, V, T, 2]`` (m/s) of the logs ``log_indices`` ``[L]``,
    stationary standard deviations from ``config`` (per-vehicle for position), scaled down for
    parked vehicles."""
    _, _, noise_seeds = _seed_sequences(seed)
    num_logs, vehicles, steps = logs.heading.shape
    white = np.empty((num_logs, vehicles, steps, 5))
    scale = np.empty((num_logs, vehicles, 5))
    for row, sequence in enumerate(_children(noise_seeds, log_indices)):
        rng = np.random.default_rng(sequence)
        white[row] = rng.standard_normal((vehicles, steps, 5))
        scale[row, :, :2] = rng.uniform(*config.position_noise, size=(vehicles, 1))
    scale[..., 2] = config.heading_noise
    scale[..., 3:] = config.velocity_noise
    scale[:, logs.parked] *= config.parked_noise_scale
    rho = config.noise_correlation
    noise = np.empty_like(white)
    noise[:, :, 0] = white[:, :, 0]
    innovation = np.sqrt(1.0 - rho**2)
    for t in range(1, steps):
        noise[:, :, t] = rho * noise[:, :, t - 1] + innovation * white[:, :, t]
    noise *= scale[:, :, None, :]
    return noise[..., :2], noise[..., 2], noise[..., 3:]


def generate_scenarios(
    config: SyntheticTownConfig, seed: int, logs: Sequence[int] | None = None
) -> list[Scenario]:
    """All windows of the logs ``logs`` (default all ``config.num_logs``) as scenarios, log by
    log in the order given, windows by start; deterministic in ``(config, seed)``, and a log's
    scenarios do not depend on which other logs are generated with it.

    Scenario ids are ``f"town{t}-log{l:04d}-w{w:02d}"``, log ids ``f"log{l:04d}"``; every
    scenario holds the whole town (lanes, stop signs) and all vehicles of its log (driven and
    parked, type ``"vehicle"``, all valid), ``current_index = history_steps`` and ``dt``.
    Positions are rear-axle midpoints; history steps carry noise, the rest is exact.

    Raises:
        ValueError: if ``logs`` is empty, repeats a log or names one outside
            ``range(config.num_logs)``.
    """
    log_indices = _log_indices(config, logs)
    towns, simulated = simulate_town_logs(config, seed, log_indices)
    position_noise, heading_noise, velocity_noise = _observation_noise(
        simulated, log_indices, config, seed
    )
    velocity = simulated.speed[..., None] * np.stack(
        [np.cos(simulated.heading), np.sin(simulated.heading)], -1
    )
    steps = config.window_starts[:, None] + np.arange(config.window_steps)
    history = (np.arange(config.window_steps) < config.history_steps)[None, :]

    def windows(true: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """``[L, V, T, ...]`` -> ``[L, W, V, window, ...]`` with noise in the history."""
        mask = history.reshape(history.shape + (1,) * (true.ndim - 3))
        cut = np.where(mask, true[:, :, steps] + noise[:, :, steps], true[:, :, steps])
        return readonly(np.moveaxis(cut, 2, 1))

    position = windows(simulated.position, position_noise)
    heading = windows(simulated.heading, heading_noise)
    heading = readonly(np.angle(np.exp(1j * heading)))
    velocity = windows(velocity, velocity_noise)
    valid = readonly(np.ones(config.window_steps, dtype=bool))
    ids = [f"v{v:03d}" for v in range(position.shape[2])]
    scenarios = []
    for row, (log, town_position) in enumerate(
        zip(log_indices, simulated.town_of_log, strict=True)
    ):
        town = towns[town_position]
        for w in range(len(config.window_starts)):
            tracks = [
                Track(
                    id=track_id,
                    type=VEHICLE,
                    position=position[row, w, v],
                    heading=heading[row, w, v],
                    velocity=velocity[row, w, v],
                    valid=valid,
                )
                for v, track_id in enumerate(ids)
            ]
            scenarios.append(
                Scenario(
                    id=f"town{town.index}-log{log:04d}-w{w:02d}",
                    log_id=f"log{log:04d}",
                    dt=config.dt,
                    current_index=config.history_steps,
                    lanes=dict(town.lanes),
                    tracks=tracks,
                    traffic_controls=list(town.traffic_controls),
                )
            )
    return scenarios


def moving_vehicle_samples(scenarios: list[Scenario], min_travel: float = 1.0) -> int:
    """Number of (vehicle, scenario) pairs with every step valid that move at least
    ``min_travel`` metres away from their current position within the future."""
    count = 0
    for scenario in scenarios:
        now = scenario.current_index
        for track in scenario.tracks:
            if not track.valid.all():
                continue
            travel = np.linalg.norm(track.position[now:] - track.position[now], axis=1).max()
            count += int(travel >= min_travel)
    return count
