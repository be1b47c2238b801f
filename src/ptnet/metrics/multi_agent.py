"""The Argoverse 2 multi-agent (multi-world) benchmark: a scenario is scored as K *worlds*, joint
futures of all its scored actors (the focal and scored tracks) with one probability each.

**Worlds.** World k holds every scored actor's rank-k mode (:func:`form_worlds`, ranks by
:func:`~ptnet.metrics.trajectory.rank_modes`). An actor with fewer than K valid modes repeats
its last valid ranked mode, with that mode's probability, in the worlds it has no mode for; the
metrics count such actors (``padded_actors``) and a submission refuses them
(:mod:`ptnet.tasks.submission`).

**World probabilities** (:func:`world_log_probabilities`): the normalised product of the
actors' mode probabilities, ``p_k = prod_a p_a(k) / sum_j prod_a p_a(j)``. The nets predict
every actor on its own, so under that independence the product is the probability of the joint
future; normalised over the K worlds formed it is a distribution over what is submitted. The
focal track's probabilities alone would ignore how sure the model is of the other actors. Since
each actor's probabilities fall with the rank, so do the worlds': world 0 is the most probable.

**Metrics** (:func:`scenario_metrics`), by av2 0.3.6's ``compute_world_*``
(``av2/datasets/motion_forecasting/eval/metrics.py``) and the leaderboard's rule that the
*best world* of a scenario is the one with the lowest mean FDE, for every metric
(argoverse/av2-api#154); the first of equal worlds here:

* ``min_fde_k{K}``: the best world's mean FDE over its actors (``compute_world_fde``);
* ``min_ade_k{K}``: the best world's mean ADE (``compute_world_ade``; not the lowest ADE);
* ``brier_min_fde_k{K}``: ``compute_world_brier_fde`` of the best world, its mean FDE plus
  ``(1 - p)^2`` with ``p`` its probability;
* ``miss_rate_k{K}``: the share of the best world's actors whose FDE exceeds
  ``miss_threshold`` (``compute_world_misses``' column of that world);
* collisions, by the rule of ``compute_world_collisions``: an actor collides in a world when
  its centre comes closer than ``collision_distance`` (1 m, av2's ``collision_threshold_m``) to
  another actor's centre of that world at the same step (every actor has all T steps). AV2
  motion forecasting records no box sizes, so centres are all there is; two cars (about 1.8 m
  wide) with centres within 1 m overlap whatever their headings.
  ``collision_rate_k{K}``: the share of scenarios whose best world has a collision;
  ``collision_rate_all_worlds_k{K}``: the share of all worlds (K per scenario) with one;
  ``actor_collision_rate_k{K}``: the share of the best world's actors that collide (av2's
  actorCR).

Every rate and error is a mean over scenarios, each scenario weighing the same (a scenario's
actor shares first, then their mean; were the leaderboard to pool actors over scenarios,
``miss_rate`` and ``actor_collision_rate`` would differ where scenarios have different actor
counts). Displacements are in metres.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from ptnet.metrics.trajectory import displacement_errors, rank_modes

AV2_COLLISION_DISTANCE = 1.0
"""Metres: av2's ``compute_world_collisions`` default ``collision_threshold_m``."""

WORLD_FORMING = (
    "marginal: world k is every focal and scored track's rank-k mode, its probability the "
    "normalised product of theirs"
)
"""How the worlds are formed from the marginal predictions (recorded as
``protocol/world_forming``)."""

PAIR_CHUNK = 4096
"""Actor pairs whose distances are computed at once (``[4096, K, T, 2]`` float64)."""


def form_worlds(log_probs: Tensor, mode_mask: Tensor, worlds: int) -> tuple[Tensor, Tensor]:
    """Each actor's mode in each of ``worlds`` (K) worlds: world k takes its rank-k mode, or
    its last valid ranked mode where it has fewer than k + 1.

    Args:
        log_probs: ``[B, M]`` mode log-probabilities.
        mode_mask: ``[B, M]`` bool, the valid modes (every actor needs one).
        worlds: K >= 1.

    Returns:
        ``(modes [B, K] long, padded [B] bool)``: the mode indices, and which actors have
        fewer than K valid modes.

    Raises:
        ValueError: ``worlds`` < 1, or an actor has no valid mode.
    """
    if worlds < 1:
        raise ValueError(f"worlds must be >= 1, got {worlds}")
    valid = mode_mask.sum(-1)
    if bool((valid == 0).any()):
        raise ValueError("every actor needs at least one valid mode (a mode_mask row is all False)")
    order = rank_modes(log_probs, mode_mask)
    rank = torch.arange(worlds, device=valid.device)[None]
    rank = torch.minimum(rank, valid[:, None] - 1)
    return order.gather(1, rank), valid < worlds


def world_log_probabilities(actor_log_probs: Tensor, scene: Tensor, scenes: int) -> Tensor:
    """``[S, K]`` log-probabilities of the worlds of ``scenes`` scenarios: per scenario, the
    normalised product of its actors' probabilities (module docstring).

    Args:
        actor_log_probs: ``[A, K]`` each actor's log-probability in each world (its mode's).
        scene: ``[A]`` long, each actor's scenario, in ``0 .. scenes - 1``.
    """
    joint = actor_log_probs.new_zeros(scenes, actor_log_probs.shape[1])
    joint.index_add_(0, scene, actor_log_probs)
    return joint.log_softmax(-1)


def scene_pairs(scene: Tensor) -> tuple[Tensor, Tensor]:
    """Every unordered pair of actors of one scenario: indices ``(i [P], j [P])`` into
    ``scene [A]`` with ``scene[i] == scene[j]`` and ``i != j``, each pair once."""
    order = scene.argsort(stable=True)
    _, counts = scene[order].unique_consecutive(return_counts=True)
    starts = torch.repeat_interleave(counts.cumsum(0) - counts, counts)
    local = torch.arange(len(scene), device=scene.device) - starts
    partners = torch.repeat_interleave(counts, counts) - local - 1
    first = torch.repeat_interleave(torch.arange(len(scene), device=scene.device), partners)
    offset = torch.arange(len(first), device=scene.device) - torch.repeat_interleave(
        partners.cumsum(0) - partners, partners
    )
    return order[first], order[first + 1 + offset]


def actor_collisions(
    scene: Tensor, anchor: Tensor, offsets: Tensor, distance: float = AV2_COLLISION_DISTANCE
) -> Tensor:
    """``[A, K]`` bool: the actor comes closer than ``distance`` metres to another actor of its
    scenario in the same world at the same step (av2's ``compute_world_collisions``).

    Args:
        scene: ``[A]`` long, each actor's scenario.
        anchor: ``[A, 2]`` float64 metres, a world position of each actor.
        offsets: ``[A, K, T, 2]`` metres, its world positions minus ``anchor``.
        distance: metres.
    """
    collided = torch.zeros(offsets.shape[:2], dtype=torch.long, device=offsets.device)
    first, second = scene_pairs(scene)
    for start in range(0, len(first), PAIR_CHUNK):
        i, j = first[start : start + PAIR_CHUNK], second[start : start + PAIR_CHUNK]
        gap = (anchor[i] - anchor[j])[:, None, None] + (offsets[i] - offsets[j]).double()
        close = (torch.linalg.vector_norm(gap, dim=-1).amin(-1) < distance).long()  # [P, K]
        collided.index_add_(0, i, close)
        collided.index_add_(0, j, close)
    return collided > 0


def scenario_metrics(
    scene: Tensor,
    ade: Tensor,
    fde: Tensor,
    actor_log_probs: Tensor,
    collided: Tensor,
    miss_threshold: float,
) -> dict[str, Tensor]:
    """Per-scenario values ``[S]`` of the keys of the module docstring (without ``_k{K}``),
    the scenarios in the order of ``scene.unique()``.

    Args:
        scene: ``[A]`` long, each actor's scenario id.
        ade / fde: ``[A, K]`` metres, each actor's ADE and FDE in each world.
        actor_log_probs: ``[A, K]`` its log-probability in each world.
        collided: ``[A, K]`` bool, :func:`actor_collisions`.
        miss_threshold: metres.
    """
    _, index = scene.unique(return_inverse=True)
    scenes = int(index.max()) + 1
    actors = torch.zeros(scenes, dtype=ade.dtype, device=ade.device)
    actors.index_add_(0, index, torch.ones_like(ade[:, 0]))

    def scene_mean(values: Tensor) -> Tensor:
        total = values.new_zeros(scenes, *values.shape[1:]).index_add_(0, index, values)
        return total / actors.view(-1, *[1] * (values.ndim - 1))

    world_fde, world_ade = scene_mean(fde), scene_mean(ade)
    best = world_fde.argmin(-1, keepdim=True)  # the first of equal worlds
    probability = world_log_probabilities(actor_log_probs, index, scenes).exp().gather(1, best)
    min_fde = world_fde.gather(1, best)
    actor_best = best[index]
    world_collided = scene_mean(collided.to(ade.dtype)) > 0
    return {
        "min_ade": world_ade.gather(1, best)[:, 0],
        "min_fde": min_fde[:, 0],
        "brier_min_fde": (min_fde + (1.0 - probability).square())[:, 0],
        "miss_rate": scene_mean((fde.gather(1, actor_best) > miss_threshold).to(ade.dtype))[:, 0],
        "collision_rate": world_collided.gather(1, best)[:, 0].to(ade.dtype),
        "collision_rate_all_worlds": world_collided.to(ade.dtype).mean(-1),
        "actor_collision_rate": scene_mean(collided.gather(1, actor_best).to(ade.dtype))[:, 0],
    }


class MultiAgentMetrics(Metric):
    """The AV2 multi-agent benchmark's metrics (module docstring), collected per actor and
    computed per scenario at the end, so a scenario may be split over batches (and ranks).

    ``compute()`` returns ``min_ade_k{K}``, ``min_fde_k{K}``, ``brier_min_fde_k{K}``,
    ``miss_rate_k{K}``, ``collision_rate_k{K}``, ``collision_rate_all_worlds_k{K}``,
    ``actor_collision_rate_k{K}`` (means over scenarios), ``scenarios`` and ``padded_actors``
    (the actors with fewer than K valid modes).

    Per actor it keeps ``[K]`` ADEs, FDEs and log-probabilities in float64 (exact, as the
    benchmark's own code) and its K world trajectories for the collisions as float32 offsets
    from its float64 position (``K T 8`` bytes: 2.9 kB at K = 6, T = 60; float32 resolves
    0.02 mm at 200 m, far below the 1 m of a collision).

    Args:
        worlds: K, the worlds per scenario (the suite's :attr:`modes`).
        miss_threshold: metres.
        collision_distance: metres.
        kwargs: passed to :class:`torchmetrics.Metric`.
    """

    full_state_update = False
    higher_is_better = False
    is_differentiable = False

    def __init__(
        self,
        worlds: int,
        miss_threshold: float = 2.0,
        collision_distance: float = AV2_COLLISION_DISTANCE,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if worlds < 1 or not miss_threshold > 0 or not collision_distance > 0:
            raise ValueError(
                f"need worlds >= 1, miss_threshold > 0 and collision_distance > 0 (metres), got "
                f"{worlds}, {miss_threshold}, {collision_distance}"
            )
        self.worlds = int(worlds)
        self.miss_threshold = float(miss_threshold)
        self.collision_distance = float(collision_distance)
        for name in ("scene", "ade", "fde", "log_probs", "anchor", "offsets", "padded"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    @property
    def result_keys(self) -> tuple[str, ...]:
        names = (
            "min_ade",
            "min_fde",
            "brier_min_fde",
            "miss_rate",
            "collision_rate",
            "collision_rate_all_worlds",
            "actor_collision_rate",
        )
        return (*(f"{name}_k{self.worlds}" for name in names), "scenarios", "padded_actors")

    def update(
        self,
        trajectories: Tensor,
        log_probs: Tensor,
        mode_mask: Tensor,
        gt: Tensor,
        origin: Tensor,
        yaw: Tensor,
        scene: Tensor,
    ) -> None:
        """
        Args:
            trajectories: ``[B, M, T, 2]`` metres, actor frames.
            log_probs / mode_mask: ``[B, M]``, as in
                :class:`~ptnet.metrics.accumulators.TrajectoryErrorMetrics`.
            gt: ``[B, T, 2]`` metres, the ground-truth futures in the actor frames (float64
                for exact errors).
            origin: ``[B, 2]`` metres, yaw: ``[B]`` radians: the actor frames in the world.
            scene: ``[B]`` long, each actor's scenario (any id shared by its actors).
        """
        if trajectories.ndim != 4 or tuple(gt.shape) != (
            trajectories.shape[0],
            *trajectories.shape[2:],
        ):
            raise ValueError(
                f"need trajectories [B, M, T, 2] and gt [B, T, 2], got "
                f"{tuple(trajectories.shape)} and {tuple(gt.shape)}"
            )
        modes, padded = form_worlds(log_probs, mode_mask, self.worlds)
        index = modes[:, :, None, None].expand(-1, -1, *trajectories.shape[2:])
        chosen = trajectories.gather(1, index).double()  # [B, K, T, 2]
        de = displacement_errors(chosen, gt.double())
        yaw = yaw.double()[:, None, None]
        c, s = yaw.cos(), yaw.sin()
        x, y = chosen[..., 0], chosen[..., 1]
        offsets = torch.stack([c * x - s * y, s * x + c * y], -1)
        self.scene.append(scene.long())
        self.ade.append(de.mean(-1))
        self.fde.append(de[..., -1])
        self.log_probs.append(log_probs.gather(1, modes).double())
        self.anchor.append(origin.double())
        self.offsets.append(offsets.float())
        self.padded.append(padded)

    def compute(self) -> dict[str, Tensor]:
        """The keys of :attr:`result_keys` (float64 scalars; NaN before any update)."""
        if len(self.scene) == 0:
            return {key: torch.tensor(torch.nan, dtype=torch.float64) for key in self.result_keys}
        scene = dim_zero_cat(self.scene)
        collided = actor_collisions(
            scene, dim_zero_cat(self.anchor), dim_zero_cat(self.offsets), self.collision_distance
        )
        values = scenario_metrics(
            scene,
            dim_zero_cat(self.ade),
            dim_zero_cat(self.fde),
            dim_zero_cat(self.log_probs),
            collided,
            self.miss_threshold,
        )
        results = {f"{name}_k{self.worlds}": value.mean() for name, value in values.items()}
        count = torch.tensor(float(len(values["min_fde"])), dtype=torch.float64)
        padded = dim_zero_cat(self.padded).sum().to(torch.float64)
        return results | {"scenarios": count, "padded_actors": padded}
