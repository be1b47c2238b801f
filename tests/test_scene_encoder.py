"""The scene encoder (:mod:`ptnet.models.encoders.scene`): relative poses only, masks honoured,
the nearest-key cut, an empty scene, and gradients everywhere."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch
from torch import nn

from ptnet.models.encoders.scene import RelativePoseAttention, SceneEncoder, relative_pose

B, N, H, L, S, G, P, D = 3, 5, 6, 7, 4, 2, 40, 16
T_FUTURE = 8


class _FixedGraph(nn.Module):
    """A stand-in goal graph: fixed actor, edge and goal embeddings."""

    hidden_dim = D

    def __init__(self):
        super().__init__()
        self.embeddings = nn.Parameter(torch.randn(1 + 2 * G, D))

    def forward(self, batch):
        e = self.embeddings
        return e[0].expand(B, D), e[1 : 1 + G].expand(B, G, D), e[1 + G :].expand(B, G, D)


def _batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    stations = torch.arange(P, dtype=torch.float32).expand(B, G, P)
    paths = torch.stack([stations, 0.1 * stations], -1)
    return SimpleNamespace(
        neighbours=10 * torch.randn(B, N, H, 5, generator=g),
        neighbour_valid=torch.rand(B, N, H, generator=g) > 0.3,
        neighbour_type=torch.randint(0, 6, (B, N), generator=g, dtype=torch.int8),
        lane_pieces=20 * torch.randn(B, L, S, 2, generator=g),
        lane_piece_valid=torch.rand(B, L, generator=g) > 0.3,
        goal_paths=paths,
        goal_stations=stations,
        goal_mask=torch.ones(B, G, dtype=torch.bool),
    )


def _encoder(**kwargs):
    torch.manual_seed(0)
    return SceneEncoder(_FixedGraph(), D, H - 1, S, heads=4, **kwargs)


def _rotate(pose, angle, shift):
    cos, sin = math.cos(angle), math.sin(angle)
    x, y = pose[..., 0], pose[..., 1]
    return torch.stack(
        [cos * x - sin * y + shift[0], sin * x + cos * y + shift[1], pose[..., 2] + angle], -1
    )


def test_attention_depends_on_relative_poses_only():
    torch.manual_seed(0)
    attention = RelativePoseAttention(D, 4)
    query, key = torch.randn(B, 3, D), torch.randn(B, 5, D)
    query_pose, key_pose = torch.randn(B, 3, 3) * 10, torch.randn(B, 5, 3) * 10
    mask = torch.rand(B, 5) > 0.2
    before = attention(query, query_pose, key, key_pose, mask)
    moved = attention(
        query,
        _rotate(query_pose, 0.7, (30.0, -5.0)),
        key,
        _rotate(key_pose, 0.7, (30.0, -5.0)),
        mask,
    )
    torch.testing.assert_close(before, moved, atol=1e-4, rtol=1e-4)
    pose = relative_pose(torch.tensor([0.0, 0.0, math.pi / 2]), torch.tensor([0.0, 10.0, 0.0]))
    torch.testing.assert_close(pose, torch.tensor([1.0, 0.0, 0.0, -1.0, 1.0]), atol=1e-6, rtol=0)


def test_masked_neighbours_and_lanes_change_nothing():
    encoder, batch = _encoder(), _batch()
    before = encoder(batch)
    batch.neighbours[~batch.neighbour_valid] = 1e4
    batch.lane_pieces[~batch.lane_piece_valid] = -1e4
    for a, b in zip(before, encoder(batch), strict=True):
        torch.testing.assert_close(a, b)


def test_a_key_beyond_the_nearest_is_not_seen():
    torch.manual_seed(0)
    attention = RelativePoseAttention(D, 4, nearest=2)
    query, key = torch.randn(1, 1, D), torch.randn(1, 3, D)
    query_pose = torch.zeros(1, 1, 3)
    key_pose = torch.tensor([[[1.0, 0, 0], [2.0, 0, 0], [50.0, 0, 0]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    before = attention(query, query_pose, key, key_pose, mask)
    key[0, 2] = 100.0
    torch.testing.assert_close(before, attention(query, query_pose, key, key_pose, mask))


@pytest.mark.parametrize("nearest", [None, 2])
def test_only_valid_queries_attend_with_the_outputs_of_attending_all(nearest):
    """A query mask updates the valid queries exactly as attending with every query does, and
    passes the masked ones unchanged; their gradients are those of the full attention."""
    torch.manual_seed(0)
    attention = RelativePoseAttention(D, 4, nearest=nearest)
    query = torch.randn(B, 4, D, requires_grad=True)
    key, key_pose = torch.randn(B, 5, D), torch.randn(B, 5, 3) * 10
    query_pose, key_mask = torch.randn(B, 4, 3) * 10, torch.rand(B, 5) > 0.2
    query_mask = torch.tensor([[True, False, True, True], [False] * 4, [True, True, False, True]])
    every = attention(query, query_pose, key, key_pose, key_mask)
    valid = attention(query, query_pose, key, key_pose, key_mask, query_mask)
    torch.testing.assert_close(valid[query_mask], every[query_mask])
    torch.testing.assert_close(valid[~query_mask], query[~query_mask])
    (grad_every,) = torch.autograd.grad(every[query_mask].square().sum(), query)
    (grad_valid,) = torch.autograd.grad(valid[query_mask].square().sum(), query)
    torch.testing.assert_close(grad_valid, grad_every)


def test_an_empty_scene_is_encoded_finite_with_finite_gradients():
    encoder, batch = _encoder(), _batch()
    batch.neighbour_valid[:] = False
    batch.lane_piece_valid[:] = False
    actor, edges, goals = encoder(batch)
    (actor.sum() + goals.sum()).backward()
    assert all(torch.isfinite(t).all() for t in (actor, edges, goals))
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in encoder.parameters())


def test_every_stage_gets_a_gradient():
    encoder, batch = _encoder(), _batch()
    actor, _, goals = encoder(batch)
    (actor.square().sum() + goals.square().sum()).backward()
    for name, parameter in encoder.named_parameters():
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name


def test_a_batch_without_scene_fields_is_refused_naming_the_setting():
    batch = _batch()
    batch.neighbours = None
    with pytest.raises(ValueError, match="data.samples.scene.enabled=true"):
        _encoder()(batch)
