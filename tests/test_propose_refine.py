"""The propose-and-refine baseline (:mod:`ptnet.models.nets.propose_refine`) and its loss."""

from __future__ import annotations

import pytest
import torch

from ptnet.losses.propose_refine import ProposeRefineLoss
from ptnet.models.encoders.scene import SceneEncoder
from ptnet.models.nets.propose_refine import ProposeRefine
from tests.test_scene_encoder import T_FUTURE, B, D, H, S, _batch, _FixedGraph


def _net(modes=6):
    torch.manual_seed(0)
    encoder = SceneEncoder(_FixedGraph(), D, H - 1, S, heads=4)
    return ProposeRefine(encoder, D, T_FUTURE, num_modes=modes, heads=4)


def test_shapes_probabilities_and_finite_gradients():
    net, batch = _net(), _batch()
    batch.future = torch.randn(B, T_FUTURE, 2).cumsum(1)
    prediction = net(batch)
    assert prediction.trajectories.shape == (B, 6, T_FUTURE, 2)
    assert prediction.proposals.shape == (B, 6, T_FUTURE, 2)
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
    net, batch = _net(modes=2), _batch()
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


def test_a_goal_graph_encoder_is_refused_naming_the_setting():
    with pytest.raises(ValueError, match="model/encoder=scene"):
        ProposeRefine(_FixedGraph(), D, T_FUTURE)


def test_a_bad_loss_weight_is_refused_naming_it():
    with pytest.raises(ValueError, match="model.module.loss.proposal_weight"):
        ProposeRefineLoss(proposal_weight=-1.0)
