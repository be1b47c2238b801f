"""A free-form propose-and-refine net on the scene encoder: the strongest free-form baseline here.

Written from the descriptions of QCNet (Zhou et al. 2023: mode queries, a proposal stage and a
refinement stage anchored on the proposals, relative-pose attention) and MTR (Shi et al.
2022: learned mode queries); no code copied. For each actor:

1. **Mode queries.** K learned query embeddings plus the actor's embedding attend to the scene
   memory of :meth:`ptnet.models.encoders.scene.SceneEncoder.encode_scene` (the actor, its
   neighbours and the lane pieces, each with its pose) from the actor's pose, then to each
   other, so the modes see the scene and spread.
2. **Proposal.** An MLP maps each query to a trajectory ``[T, 2]`` (metres, from the actor):
   the constant-velocity extrapolation plus a smooth displacement, a cubic B-spline of
   ``controls`` control points over the horizon (:func:`trajectory_basis`). The last layers
   start at zero, so every mode starts as the constant-velocity extrapolation; a step-by-step
   position output (the first version here) left the trajectories jittery (376 m/s^3 mean jerk
   on the town, every trajectory over the curvature limit).
3. **Refinement.** Each proposal is embedded and its query attends to the scene again, this
   time from the proposal's end pose (its last point and direction), so what lies where the
   mode ends informs it; an MLP adds to the (detached) proposal's control points and gives
   the mode's logit.

Trained winner-takes-all (:class:`ptnet.losses.propose_refine.ProposeRefineLoss`): the mode
closest to the future regresses, in both stages, and a classification loss ranks it first.
Free-form: nothing ties the trajectories to the road or bounds their curvature or acceleration
(the feasibility metrics show it); the output is only smooth in time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from ptnet.config_checks import require_at_least
from ptnet.data.batch import Batch
from ptnet.data.features import FEATURE_SCALE
from ptnet.models.encoders.scene import RelativePoseAttention, SceneEncoder
from ptnet.models.layers import MLP
from ptnet.models.prediction import Prediction


@dataclass
class ProposeRefinePrediction(Prediction):
    """A :class:`Prediction` (the refined modes) that also carries the proposals its loss
    regresses.

    Attributes:
        proposals: ``[B, K, T, 2]`` the proposal stage's trajectories, metres.
    """

    proposals: Tensor | None = None


class ProposeRefine(nn.Module):
    """K mode queries, a proposal and a refinement stage (module docstring).

    Args:
        encoder: the scene encoder (its :meth:`~SceneEncoder.encode_scene` memory).
        hidden_dim: the encoder's embedding size.
        future_steps: T, predicted steps per mode.
        dt: seconds per future step.
        num_modes: K, modes per actor.
        heads: attention heads of the decoder's attention stages (their core's implementation
            the encoder's, ``model.encoder.implementation``).
        controls: control points per mode of the displacement spline
            (:func:`trajectory_basis`), at least 1; capped at T.
    """

    def __init__(
        self,
        encoder: SceneEncoder,
        hidden_dim: int,
        future_steps: int,
        dt: float,
        num_modes: int = 6,
        heads: int = 4,
        controls: int = 13,
    ):
        super().__init__()
        require_at_least("model.num_modes", num_modes, 1)
        require_at_least("data.future_steps", future_steps, 1)
        require_at_least("model.module.net.controls", controls, 1)
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        if not hasattr(encoder, "encode_scene"):
            raise ValueError(
                "model=propose_refine attends to the scene memory: it needs model/encoder=scene"
            )
        self.encoder = encoder
        self.future_steps = future_steps
        self.dt = dt
        self.controls = min(controls, future_steps)
        self.register_buffer(
            "basis", trajectory_basis(future_steps, self.controls), persistent=False
        )
        self.mode_queries = nn.Parameter(0.1 * torch.randn(num_modes, hidden_dim))
        stage = functools.partial(
            RelativePoseAttention, hidden_dim, heads, implementation=encoder.implementation
        )
        self.propose_scene, self.propose_modes = stage(), stage()
        self.proposal = _zero_last_layer(MLP(hidden_dim, hidden_dim, 2 * self.controls))
        self.embed_proposal = MLP(2 * future_steps, hidden_dim, hidden_dim)
        self.refine_scene, self.refine_modes = stage(), stage()
        self.refinement = _zero_last_layer(MLP(hidden_dim, hidden_dim, 2 * self.controls))
        self.score = MLP(hidden_dim, hidden_dim, 1)

    def forward(self, batch: Batch) -> ProposeRefinePrediction:
        """``batch`` -> the refined trajectories ``[B, K, T, 2]`` (metres), their
        log-probabilities ``[B, K]``, an all-True mode mask and the proposals."""
        actor, _, _, memory, memory_pose, memory_mask = self.encoder.encode_scene(batch)
        b, k = len(actor), len(self.mode_queries)
        queries = actor[:, None] + self.mode_queries[None]  # [B, K, D]
        origin = queries.new_zeros(b, k, 3)
        all_modes = torch.ones(b, k, dtype=torch.bool, device=actor.device)
        queries = self.propose_scene(queries, origin, memory, memory_pose, memory_mask)
        queries = self.propose_modes(queries, origin, queries, origin, all_modes)
        coasting = self._coasting(batch.current_speed)  # [B, 1, T, 2]
        controls = FEATURE_SCALE * self.proposal(queries).unflatten(-1, (self.controls, 2))
        proposals = coasting + self.basis @ controls
        anchor = proposals.detach()
        end_pose = _end_pose(anchor)
        refined = queries + self.embed_proposal(anchor.flatten(-2) / FEATURE_SCALE)
        refined = self.refine_scene(refined, end_pose, memory, memory_pose, memory_mask)
        refined = self.refine_modes(refined, end_pose, refined, end_pose, all_modes)
        controls = controls.detach() + FEATURE_SCALE * self.refinement(refined).unflatten(
            -1, (self.controls, 2)
        )
        trajectories = coasting + self.basis @ controls
        logits = self.score(refined)[..., 0]
        return ProposeRefinePrediction(
            trajectories=trajectories,
            log_probs=torch.log_softmax(logits, dim=-1),
            mode_mask=all_modes,
            proposals=proposals,
        )

    def _coasting(self, speed: Tensor) -> Tensor:
        """``[B, 1, T, 2]`` the constant-velocity positions (metres) of actors moving at
        ``speed [B]`` (m/s) along their heading, the actor frame's x axis."""
        times = self.dt * torch.arange(1, self.future_steps + 1, device=speed.device)
        along = speed[:, None] * times.to(speed.dtype)
        return torch.stack([along, torch.zeros_like(along)], -1)[:, None]


def trajectory_basis(steps: int, controls: int) -> Tensor:
    """``[T, controls]``: the clamped uniform cubic B-spline basis over the horizon at the steps
    ``1..T`` (time ``t / T``, from 0 now to 1 at the last step), without the basis function of
    the first control point, the curve's value at t = 0 (a lower degree where there are fewer
    than 3 controls). Applied to control points ``[..., controls, 2]`` (metres) it gives a
    smooth displacement from the constant-velocity trajectory that starts at zero: continuous
    velocity and acceleration, bounded jerk, each control point moving a few steps of the
    horizon only (so the regression stays as well conditioned as per-step positions)."""
    degree = min(3, controls)
    count = controls + 1  # with the first, fixed control point
    inner = np.linspace(0.0, 1.0, count - degree + 1)
    knots = np.concatenate([np.zeros(degree), inner, np.ones(degree)])
    times = np.arange(1, steps + 1) / steps
    times[-1] -= 1e-12  # the last span is closed on the right
    basis = ((knots[:-1, None] <= times) & (times < knots[1:, None])).astype(float).T
    for order in range(1, degree + 1):
        left_span = knots[order:-1] - knots[: -order - 1]
        right_span = knots[order + 1 :] - knots[1:-order]
        left = np.divide(
            times[:, None] - knots[None, : -order - 1],
            left_span,
            out=np.zeros((steps, len(left_span))),
            where=left_span > 0,
        )
        right = np.divide(
            knots[None, order + 1 :] - times[:, None],
            right_span,
            out=np.zeros((steps, len(right_span))),
            where=right_span > 0,
        )
        basis = left * basis[:, :-1] + right * basis[:, 1:]
    return torch.from_numpy(basis[:, 1:]).float()


def _zero_last_layer(mlp: MLP) -> MLP:
    """``mlp`` with its last layer's weights and bias zero."""
    nn.init.zeros_(mlp[-1].weight)
    nn.init.zeros_(mlp[-1].bias)
    return mlp


def _end_pose(trajectories: Tensor) -> Tensor:
    """``[..., 3]`` the last point of ``trajectories [..., T, 2]`` and the direction from the
    point before it (from the actor for T = 1; heading 0 where the two coincide)."""
    before = (
        trajectories[..., -2, :]
        if trajectories.shape[-2] > 1
        else torch.zeros_like(trajectories[..., -1, :])
    )
    step = trajectories[..., -1, :] - before
    heading = torch.atan2(step[..., 1], step[..., 0])
    return torch.cat([trajectories[..., -1, :], heading[..., None]], -1)
