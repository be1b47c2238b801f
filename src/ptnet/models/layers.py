"""Generic building blocks."""

from __future__ import annotations

import itertools

import torch
from torch import Tensor, nn


class MLP(nn.Sequential):
    """``num_layers`` linear layers with LayerNorm + ReLU between them (none after the last)."""

    def __init__(self, in_dim: int, hidden_dim: int, out_dim: int, num_layers: int = 2):
        if num_layers < 1:
            raise ValueError(f"an MLP needs at least one layer, got {num_layers}")
        dims = [in_dim] + [hidden_dim] * (num_layers - 1) + [out_dim]
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
            layers.append(nn.Linear(a, b))
            if i < num_layers - 1:
                layers += [nn.LayerNorm(b), nn.ReLU()]
        super().__init__(*layers)

    def hidden(self, x: Tensor) -> Tensor:
        """The activations ``[..., hidden_dim]`` the last layer reads (``x`` itself for a
        one-layer MLP): ``self(x) == self[-1](self.hidden(x))``."""
        for layer in itertools.islice(self, len(self) - 1):
            x = layer(x)
        return x


def masked_mean(values: Tensor, mask: Tensor, dim: int) -> Tensor:
    """Mean of ``values`` over ``dim`` where ``mask`` (broadcastable, bool) is True; 0 where
    nothing is valid."""
    weights = mask.to(values.dtype)
    total = (values * weights).sum(dim)
    return total / weights.sum(dim).clamp_min(1.0)


def masked_log_softmax(logits: Tensor, mask: Tensor, dim: int = -1) -> Tensor:
    """Log-softmax over the entries where ``mask`` is True; ``-inf`` elsewhere."""
    return torch.log_softmax(logits.masked_fill(~mask, float("-inf")), dim=dim).masked_fill(
        ~mask, float("-inf")
    )
