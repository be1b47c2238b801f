"""A free-form propose-and-refine net on the scene encoder: the strongest free-form baseline here.

Written from the descriptions of QCNet (Zhou et al. 2023: mode queries, a proposal stage and a
refinement stage anchored on the proposals, relative-pose attention) and MTR (Shi et al.
2022: learned mode queries); no code copied. For each actor:

1. **Mode queries.** K learned query embeddings plus the actor's embedding attend to the scene
   memory of :meth:`ptnet.models.encoders.scene.SceneEncoder.encode_scene` (the actor, its
   neighbours and the lane pieces, each with its pose) from the actor's pose, then to each
   other, so the modes see the scene and spread.
2. **Proposal.** An MLP maps each query to a trajectory ``[T, 2]`` (metres, from the actor).
3. **Refinement.** Each proposal is embedded and its query attends to the scene again, this
   time from the proposal's end pose (its last point and direction), so what lies where the
   mode ends informs it; an MLP adds an offset to the (detached) proposal and gives the mode's
   logit.

Trained winner-takes-all (:class:`ptnet.losses.propose_refine.ProposeRefineLoss`): the mode
closest to the future regresses, in both stages, and a classification loss ranks it first.
Free-form: nothing ties the trajectories to the road or to a vehicle's motion (the feasibility
metrics show it).
"""

from __future__ import annotations

from dataclasses import dataclass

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
        num_modes: K, modes per actor.
        heads: attention heads of the decoder's attention stages.
    """

    def __init__(
        self,
        encoder: SceneEncoder,
        hidden_dim: int,
        future_steps: int,
        num_modes: int = 6,
        heads: int = 4,
    ):
        super().__init__()
        require_at_least("model.num_modes", num_modes, 1)
        require_at_least("data.future_steps", future_steps, 1)
        if not hasattr(encoder, "encode_scene"):
            raise ValueError(
                "model=propose_refine attends to the scene memory: it needs model/encoder=scene"
            )
        self.encoder = encoder
        self.future_steps = future_steps
        self.mode_queries = nn.Parameter(0.1 * torch.randn(num_modes, hidden_dim))
        self.propose_scene = RelativePoseAttention(hidden_dim, heads)
        self.propose_modes = RelativePoseAttention(hidden_dim, heads)
        self.proposal = MLP(hidden_dim, hidden_dim, 2 * future_steps)
        self.embed_proposal = MLP(2 * future_steps, hidden_dim, hidden_dim)
        self.refine_scene = RelativePoseAttention(hidden_dim, heads)
        self.refine_modes = RelativePoseAttention(hidden_dim, heads)
        self.refinement = MLP(hidden_dim, hidden_dim, 2 * future_steps)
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
        t = self.future_steps
        proposals = FEATURE_SCALE * self.proposal(queries).unflatten(-1, (t, 2))
        anchor = proposals.detach()
        end_pose = _end_pose(anchor)
        refined = queries + self.embed_proposal(anchor.flatten(-2) / FEATURE_SCALE)
        refined = self.refine_scene(refined, end_pose, memory, memory_pose, memory_mask)
        refined = self.refine_modes(refined, end_pose, refined, end_pose, all_modes)
        trajectories = anchor + FEATURE_SCALE * self.refinement(refined).unflatten(-1, (t, 2))
        logits = self.score(refined)[..., 0]
        return ProposeRefinePrediction(
            trajectories=trajectories,
            log_probs=torch.log_softmax(logits, dim=-1),
            mode_mask=all_modes,
            proposals=proposals,
        )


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
