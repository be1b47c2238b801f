"""The AV2 multi-agent metrics: worlds formed from ranked modes, scored per scenario to the values
av2's own ``compute_world_*`` functions give the same worlds, whatever batches the scenarios are
split over; collisions by av2's centre-distance rule, checked on hand-placed actors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ptnet.data.geometry import to_frame
from ptnet.metrics.multi_agent import (
    MultiAgentMetrics,
    actor_collisions,
    form_worlds,
    scene_pairs,
)

av2_metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")

K, STEPS, SLOTS = 6, 60, 9
TOLERANCE = 1e-9


def world_scenarios(seed: int) -> list[dict]:
    """Seven scenarios of 1 to 6 actors in city coordinates kilometres from the origin: each
    actor with 1 to 9 valid modes among 9 slots (ties in probability included), a ground truth
    and modes around it, straying late or early; in scenario 0 two actors drive side by side
    0.6 m apart in some modes, so that some worlds collide and others do not."""
    rng = np.random.default_rng(seed)
    scenarios = []
    for s, count in enumerate([2, 1, 6, 3, 4, 5, 2]):
        base = rng.uniform(-4000.0, 4000.0, 2)
        actors = []
        for a in range(count):
            start = base + rng.uniform(-30.0, 30.0, 2)
            heading = rng.uniform(-math.pi, math.pi)
            speed = rng.uniform(0.0, 15.0)
            t = 0.1 * np.arange(1, STEPS + 1)[:, None]
            gt = start + speed * t * [math.cos(heading), math.sin(heading)]
            gt = gt + rng.normal(0.0, 0.05, (STEPS, 2)).cumsum(0)
            valid = rng.random(SLOTS) < rng.uniform(0.2, 1.0)
            valid[rng.integers(SLOTS)] = True
            logits = rng.normal(0.0, 1.0, SLOTS)
            if a == 0:
                logits[:3] = 0.5  # tied modes
            # modes that stray late and modes that stray early: the lowest mean FDE and the
            # lowest mean ADE pick different worlds
            late = rng.normal(0.0, 1.5, (SLOTS, 1, 2)) * np.linspace(0.05, 1.0, STEPS)[:, None]
            early = rng.normal(0.0, 3.0, (SLOTS, 1, 2)) * np.linspace(1.0, 0.0, STEPS)[:, None]
            drift = np.where(np.arange(SLOTS)[:, None, None] % 2 == 1, early, late)
            actors.append(
                {
                    "origin": start,
                    "yaw": heading,
                    "gt": gt,
                    "modes": gt + drift + rng.normal(0.0, 0.05, (SLOTS, STEPS, 2)),
                    "log_probs": np.where(valid, logits, -np.inf),
                    "mask": valid,
                }
            )
        if s == 0:
            first, second = actors
            second["modes"] = first["modes"] + [0.0, 0.6]  # side by side: colliding worlds
            second["modes"][1::2] += [0.0, 3.0]  # ... but the odd slots keep apart
            second["mask"] = first["mask"].copy()
            second["log_probs"] = first["log_probs"].copy()
        scenarios.append({"id": f"scenario-{s}", "actors": actors})
    return scenarios


def reference_worlds(actor: dict) -> tuple[np.ndarray, np.ndarray]:
    """An actor's K world trajectories ``[K, T, 2]`` and mode log-probabilities ``[K]``,
    ranked by descending probability (the lower slot first among equal ones), the last valid
    mode repeated where it has fewer than K."""
    valid = np.flatnonzero(actor["mask"])
    ranked = valid[np.argsort(-actor["log_probs"][valid], kind="stable")]
    chosen = ranked[np.minimum(np.arange(K), len(ranked) - 1)]
    return actor["modes"][chosen], actor["log_probs"][chosen]


def reference_values(scenarios: list[dict]) -> dict[str, float]:
    """The metrics by av2's functions: per scenario the world probabilities (normalised
    product), the world of lowest ``compute_world_fde`` (the first of equal ones) and its
    values; means over scenarios."""
    values: dict[str, list[float]] = {}
    for scenario in scenarios:
        formed = [reference_worlds(actor) for actor in scenario["actors"]]
        worlds = np.stack([trajectories for trajectories, _ in formed])  # [M, K, T, 2]
        joint = np.sum([log_probs for _, log_probs in formed], axis=0)
        probabilities = np.exp(joint - joint.max())
        probabilities /= probabilities.sum()
        gt = np.stack([actor["gt"] for actor in scenario["actors"]])
        fde = av2_metrics.compute_world_fde(worlds, gt)
        best = int(np.argmin(fde))
        collisions = av2_metrics.compute_world_collisions(worlds)  # [M, K]
        scored = {
            "min_ade": av2_metrics.compute_world_ade(worlds, gt)[best],
            "min_fde": fde[best],
            "brier_min_fde": av2_metrics.compute_world_brier_fde(worlds, gt, probabilities)[best],
            "miss_rate": av2_metrics.compute_world_misses(worlds, gt)[:, best].mean(),
            "collision_rate": float(collisions[:, best].any()),
            "collision_rate_all_worlds": collisions.any(0).mean(),
            "actor_collision_rate": collisions[:, best].mean(),
        }
        for key, value in scored.items():
            values.setdefault(f"{key}_k{K}", []).append(float(value))
    return {key: float(np.mean(value)) for key, value in values.items()}


def actor_batches(scenarios: list[dict], seed: int, size: int = 5):
    """The actors in a random order (so scenarios straddle batches), in their actor frames:
    ``(trajectories, log_probs, mode_mask, gt, origin, yaw, scene)`` per batch of ``size``."""
    actors = [(s, actor) for s, scenario in enumerate(scenarios) for actor in scenario["actors"]]
    order = np.random.default_rng(seed).permutation(len(actors))
    for start in range(0, len(order), size):
        chosen = [actors[i] for i in order[start : start + size]]
        yield (
            torch.from_numpy(
                np.stack([to_frame(a["modes"], a["origin"], a["yaw"]) for _, a in chosen])
            ),
            torch.from_numpy(np.stack([a["log_probs"] for _, a in chosen])),
            torch.from_numpy(np.stack([a["mask"] for _, a in chosen])),
            torch.from_numpy(
                np.stack([to_frame(a["gt"], a["origin"], a["yaw"]) for _, a in chosen])
            ),
            torch.from_numpy(np.stack([a["origin"] for _, a in chosen])),
            torch.tensor([a["yaw"] for _, a in chosen], dtype=torch.float64),
            torch.tensor([10 * s for s, _ in chosen]),  # any ids shared within a scenario
        )


def test_world_metrics_equal_av2s_world_functions_however_scenarios_are_batched():
    scenarios = world_scenarios(0)
    expected = reference_values(scenarios)
    for seed in (1, 2):
        metric = MultiAgentMetrics(worlds=K)
        for batch in actor_batches(scenarios, seed):
            metric.update(*batch)
        values = metric.compute()
        for key, value in expected.items():
            assert values[key].item() == pytest.approx(value, abs=TOLERANCE), key
        padded = sum(int(a["mask"].sum()) < K for s in scenarios for a in s["actors"])
        assert values["padded_actors"].item() == padded > 0
        assert values["scenarios"].item() == len(scenarios)
    side_by_side = np.stack([reference_worlds(a)[0] for a in scenarios[0]["actors"]])
    assert 0 < av2_metrics.compute_world_collisions(side_by_side).any(0).mean() < 1


def test_an_actor_with_fewer_valid_modes_than_worlds_repeats_its_last_ranked_mode():
    log_probs = torch.tensor([[-1.0, -0.5, -3.0, -0.2], [-2.0, -1.0, -0.1, -0.3]])
    mask = torch.tensor([[True, True, False, False], [True, True, True, True]])
    modes, padded = form_worlds(log_probs, mask, 3)
    assert modes.tolist() == [[1, 0, 0], [2, 3, 1]]
    assert padded.tolist() == [True, False]


def test_scene_pairs_are_every_pair_of_one_scenario_once():
    scene = torch.tensor([7, 3, 7, 7, 3, 9])
    first, second = scene_pairs(scene)
    pairs = sorted(
        tuple(sorted(pair)) for pair in zip(first.tolist(), second.tolist(), strict=True)
    )
    assert pairs == [(0, 2), (0, 3), (1, 4), (2, 3)]


def test_centres_closer_than_one_metre_at_one_common_step_collide():
    """Three actors of one world going east on y = 0, 0.99 m and 2.5 m; a fourth in another
    scenario sits on the first one's path. At step 1 the second swerves to 0.99 m of the
    first, later it keeps 1.01 m."""
    steps = np.arange(1, 5, dtype=float)[:, None] * [1.0, 0.0]
    paths = np.stack([steps, steps + [0.0, 1.01], steps + [0.0, 2.5], steps])  # [4, T, 2]
    paths[1, 1, 1] = 0.99
    anchor = torch.tensor([[1000.0, 2000.0]] * 4, dtype=torch.float64)
    offsets = torch.from_numpy(paths - [1000.0, 2000.0])[:, None].float()  # one world
    collided = actor_collisions(torch.tensor([0, 0, 0, 1]), anchor, offsets)
    assert collided[:, 0].tolist() == [True, True, False, False]
    official = av2_metrics.compute_world_collisions(paths[:3, None])
    assert official[:, 0].tolist() == [True, True, False]


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"worlds": 0}, "worlds >= 1"),
        ({"worlds": 6, "miss_threshold": 0.0}, "miss_threshold > 0"),
        ({"worlds": 6, "collision_distance": -1.0}, "collision_distance > 0"),
    ],
)
def test_bad_settings_name_themselves(options, match):
    with pytest.raises(ValueError, match=match):
        MultiAgentMetrics(**options)


def test_no_update_gives_nan_and_an_actor_without_a_valid_mode_stops():
    assert math.isnan(MultiAgentMetrics(worlds=K).compute()[f"min_fde_k{K}"].item())
    with pytest.raises(ValueError, match="at least one valid mode"):
        form_worlds(torch.zeros(1, 3), torch.zeros(1, 3, dtype=torch.bool), K)
