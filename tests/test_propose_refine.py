"""The propose-and-refine baseline (:mod:`ptnet.models.nets.propose_refine`) and its loss."""

from __future__ import annotations

import pytest
import torch

from ptnet.losses.propose_refine import ProposeRefineLoss
from ptnet.models.encoders.scene import SceneEncoder
from ptnet.models.nets.propose_refine import ProposeRefine, trajectory_basis
from tests.test_scene_encoder import T_FUTURE, B, D, H, S, _batch, _FixedGraph

DT = 0.1


def _net(modes=6):
    torch.manual_seed(0)
    encoder = SceneEncoder(_FixedGraph(), D, H - 1, S, heads=4)
    return ProposeRefine(encoder, D, T_FUTURE, DT, num_modes=modes, heads=4)


def _moving_batch(speed=10.0):
    batch = _batch()
    batch.current_speed = torch.full((B,), speed)
    return batch


def test_shapes_probabilities_and_finite_gradients():
    net, batch = _net(), _moving_batch()
    batch.future = torch.randn(B, T_FUTURE, 2).cumsum(1)
    prediction = net(batch)
    assert prediction.trajectories.shape == (B, 6, T_FUTURE, 2)
    assert prediction.proposals.shape == (B, 6, T_FUTURE, 2)
    steps = DT * torch.arange(1, T_FUTURE + 1)  # untrained: every mode coasts at 10 m/s
    coasting = torch.stack([10.0 * steps, torch.zeros(T_FUTURE)], -1)
    torch.testing.assert_close(prediction.proposals, coasting.expand(B, 6, -1, -1))
    losses = ProposeRefineLoss()(prediction, batch)
    torch.testing.assert_close(prediction.log_probs.exp().sum(-1), torch.ones(B))
    losses = ProposeRefineLoss()(prediction, batch)
    losses["loss"].backward()
    assert set(losses) == {"loss", "proposal", "refinement", "classification"}
    for name, parameter in net.named_parameters():
        if name.startswith("encoder.graph."):  # the stand-in graph's edges are not read
            continue
        assert parameter.grad is not None and torch.isfinite(parameter.grad).all(), name


def test_winner_takes_all_fits_two_futures_with_two_modes():
    """Two actors with the same scene and opposite futures: one mode each, ranked first."""
    net, batch = _net(modes=2), _moving_batch()
    for name in ("neighbours", "neighbour_valid", "neighbour_type", "lane_pieces"):
        value = getattr(batch, name)
        value[1:] = value[:1]
    batch.lane_piece_valid[1:] = batch.lane_piece_valid[:1]
    steps = torch.arange(1, T_FUTURE + 1, dtype=torch.float32)
    left = torch.stack([steps, 0.3 * steps], -1)
    batch.future = torch.stack([left, left * torch.tensor([1.0, -1.0]), left])
    loss_fn = ProposeRefineLoss()
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(300):
        optimizer.zero_grad()
        loss = loss_fn(net(batch), batch)["loss"]
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        prediction = net(batch)
    best = (prediction.trajectories - batch.future[:, None]).norm(dim=-1).mean(-1).min(-1)
    assert best.values.max() < 0.5, best.values  # every future has a mode within 0.5 m ADE


def test_the_basis_starts_at_zero_and_ends_on_the_last_control_point():
    """A partition of unity without the fixed first control point (the value now, zero): the
    rows rise from near zero to one, and the last step is the last control point itself."""
    basis = trajectory_basis(60, 13)
    assert basis.shape == (60, 13)
    rows = basis.sum(1)
    assert rows[0] < 0.5 and bool((rows.diff() >= -1e-6).all())
    torch.testing.assert_close(rows[-8:], torch.ones(8))
    torch.testing.assert_close(basis[-1], torch.eye(13)[-1])


def test_the_output_is_smooth_where_free_positions_jitter():
    """Random control points of a metre's scale: the jerk (third difference) is a small
    fraction of that of free per-step positions of the same scale."""
    torch.manual_seed(0)
    spline = torch.cat([torch.zeros(1, 2), trajectory_basis(60, 13) @ torch.randn(13, 2)])
    free = torch.cat([torch.zeros(1, 2), torch.randn(60, 2)])
    third = [p.diff(n=3, dim=0).abs().max() for p in (spline, free)]
    assert third[0] < 0.05 * third[1], third


def test_a_goal_graph_encoder_is_refused_naming_the_setting():
    with pytest.raises(ValueError, match="model/encoder=scene"):
        ProposeRefine(_FixedGraph(), D, T_FUTURE, DT)


def test_a_bad_loss_weight_is_refused_naming_it():
    with pytest.raises(ValueError, match="model.module.loss.proposal_weight"):
        ProposeRefineLoss(proposal_weight=-1.0)
