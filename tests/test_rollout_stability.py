"""The Pure Pursuit rollout is stable at any lookahead and speed (the per-step lookahead floor).

Linearised about a straight path, one sim step of travel ``t`` against the lookahead ``L`` maps
the lateral and heading errors with eigenvalues ``(1 - r) +- i r``, ``r = t / L``: unstable for
``r > 1`` (above 40 m/s at L = 4 m and 0.1 s steps). The floor ``L_j = max(L, 2 t_hat_j)`` keeps
``r <= 1/2`` in both implementations.
"""

from __future__ import annotations

import logging

import pytest
import torch
from hydra.utils import instantiate

from ptnet.models.decoders import pure_pursuit
from ptnet.models.decoders.pure_pursuit import (
    DEFAULT_ACCEL_MARGIN,
    MIN_LOOKAHEAD_STEPS,
    pure_pursuit_rollout,
)
from tests.test_fast_actors import past_the_end
from tests.test_pure_pursuit import BOTH, K, polyline, straight_path
from tests.test_pure_pursuit_fused import assert_same, rollouts

LARGEST = 8.0 - DEFAULT_ACCEL_MARGIN
"""m/s^2, the largest command magnitude the default decoder executes."""

TOP_SPEED = 70.0
"""m/s, the fastest the grid's actors start or get."""

LANES = 24
"""Random lanes per lookahead of the grid."""

CURVED = 30
"""Points (metres) of a grid path's curved part, at most."""


def grid_lanes(seed: int, lookahead: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:data:`LANES` float64 lanes for ``lookahead`` (metres): paths ``[LANES, P, 2]`` from 5 m
    behind the actor, up to 1 m to its side, curved for up to :data:`CURVED` m at up to the
    curvature limit K (the first lanes at +-K) and then straight for ``max(4 L, 60 m)`` (four
    times the lookahead, or the floored one at 70 m/s) before they end (padded with their last
    point); commands ``[LANES, 60]`` within the bounds (held or drawn per step), the upward ones
    capped so that no actor gets faster than :data:`TOP_SPEED` in 6 s; initial speeds
    ``[LANES]`` from 0 to :data:`TOP_SPEED` m/s (the first lanes at both ends)."""
    generator = torch.Generator().manual_seed(seed)

    def uniform(low: float, high: float, *shape: int) -> torch.Tensor:
        return low + (high - low) * torch.rand(*shape, generator=generator, dtype=torch.float64)

    straight = round(max(4 * lookahead, 60.0))
    points = 6 + CURVED + straight
    curvature = uniform(-K, K, LANES)
    curvature[:4] = torch.tensor([K, -K, K, -K])
    curved = torch.randint(0, CURVED + 1, (LANES,), generator=generator)
    along = torch.arange(points)
    kappa = torch.where((along >= 5) & (along < 5 + curved[:, None]), curvature[:, None], 0.0)
    paths = polyline(kappa, back=5.0, lateral=0.0)
    paths = paths + torch.stack([torch.zeros(LANES), uniform(-1.0, 1.0, LANES)], -1)[:, None]
    ends = 5 + curved + straight
    paths = torch.where(
        along[None, :, None] > ends[:, None, None], paths[range(LANES), ends][:, None], paths
    )
    speed = uniform(0.0, TOP_SPEED, LANES)
    speed[:4] = torch.tensor([0.0, TOP_SPEED, TOP_SPEED, 0.0])
    highest = ((TOP_SPEED - speed) / 6.0).clamp(max=LARGEST)[:, None]
    fraction = uniform(0.0, 1.0, LANES, 60)
    fraction[::2] = fraction[::2, :1]  # even lanes hold one command
    commands = -LARGEST + (highest + LARGEST) * fraction
    return paths, commands, speed


GRID = [2.0, 3.0, 4.0, 6.5, 10.0, 14.0, 20.0]
"""Lookaheads (metres) of the grid, 2 to 20 m."""


@pytest.mark.parametrize("lookahead", GRID)
def test_past_the_paths_end_every_actor_keeps_to_its_extension(lookahead):
    """Over the grid (:func:`grid_lanes`): positions past the path's end within 1 m of its
    straight extension, finite gradients of every output, and the fused rollout equal to the
    reference (outputs to 1e-10, gradients to 1e-8 relative)."""
    paths, commands, speed = grid_lanes(seed=round(10 * lookahead), lookahead=lookahead)
    results = rollouts(paths, commands, speed, output_dt=0.1, lookahead=lookahead)
    for outputs, grads in results.values():
        assert all(bool(torch.isfinite(t).all()) for t in (*outputs, *grads))
        assert float(outputs.speeds.max()) <= TOP_SPEED
        past = [past_the_end(p, q) for p, q in zip(outputs.positions.detach(), paths, strict=True)]
        assert sum(len(d) > 0 for d in past) >= LANES // 3  # the fast half drives past the end
        worst = max(float(d.max()) for d in past if len(d))
        assert worst < 1.0, worst
    assert_same(results, paths)


HALF_STEP_GAIN = 0.5 * LARGEST * 0.1
"""m/s, the default trapezoidal step's speed bound above the step's starting speed."""


@BOTH
@pytest.mark.parametrize("speed", [40.0, 70.0])
def test_above_the_floors_speed_the_configured_lookahead_no_longer_matters(speed, implementation):
    """An actor 1 m to the side of a straight path holding its speed: lookaheads of 2 m, 4 m
    and the floor itself, ``2 (v + half_step_gain) sim_dt``, give the same rollout, which
    converges onto the path."""
    floor = MIN_LOOKAHEAD_STEPS * (speed + HALF_STEP_GAIN) * 0.1
    path = straight_path(back=5.0, length=500.0).double() + torch.tensor([0.0, 1.0]).double()
    results = [
        pure_pursuit_rollout(
            path,
            torch.zeros(60, dtype=torch.float64),
            torch.tensor(speed, dtype=torch.float64),
            output_dt=0.1,
            lookahead=lookahead,
            implementation=implementation,
        )
        for lookahead in (2.0, 4.0, floor)
    ]
    for result in results[:2]:
        for name, got, want in zip(result._fields, result, results[-1], strict=True):
            torch.testing.assert_close(got, want, rtol=0, atol=1e-12, msg=name)
    assert float((results[-1].positions[-10:, 1] - 1.0).abs().max()) < 1e-3


def one_fast_lane(lookahead: float, implementation: str = "fused"):
    """Two lanes on a straight path, holding 10 and 30 m/s, with ``lookahead`` metres."""
    return pure_pursuit_rollout(
        straight_path(),
        torch.zeros(2, 10),
        torch.tensor([10.0, 30.0]),
        output_dt=0.1,
        lookahead=lookahead,
        implementation=implementation,
    )


@BOTH
def test_the_floor_engaging_is_logged_once_per_process(implementation, caplog, monkeypatch):
    monkeypatch.setattr(pure_pursuit, "_floor_logged", False)
    with caplog.at_level(logging.INFO, logger=pure_pursuit.__name__):
        one_fast_lane(10.0, implementation)  # the floor engages above 49.6 m/s
        assert not caplog.records
        one_fast_lane(4.0, implementation)  # above 19.6 m/s: the second lane
        one_fast_lane(2.0, implementation)
    assert len(caplog.records) == 1
    assert "lookahead floor engaged on 1 of 2 rollout lanes" in caplog.records[0].getMessage()


@pytest.mark.parametrize("override", ["model.decoder.lookahead=0", "model.decoder.lookahead=-2"])
def test_a_lookahead_that_is_not_positive_is_refused_naming_the_setting(make_config, override):
    decoder = make_config("model=ptnet", override).model.decoder
    with pytest.raises(Exception, match="model.decoder.lookahead must be a finite distance > 0"):
        instantiate(decoder)
