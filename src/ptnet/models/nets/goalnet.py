"""GoalNet-NT: PTNet's encoder and goal paths with a free path-frame trajectory head.

The model that shows what the Pure Pursuit layer changes: everything but the decoder is
PTNet's (encoder, goal paths, mode layout, loss).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ptnet.data.batch import Batch
from ptnet.models.decoders.path_frame import cartesian_to_path, path_to_cartesian
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.encoders.scene import SceneEncoder
from ptnet.models.heads.path_frame_regression import PathFrameHead
from ptnet.models.prediction import Prediction


class GoalNet(nn.Module):
    """For every goal path, N trajectories in the path frame, converted to Cartesian through
    the path, with headings predicted independently (path tangent + a free residual).

    Modes are goal-major (mode ``g * N + n``), as in :class:`ptnet.models.nets.ptnet.PTNet`. The
    along-track coordinate starts from the actor's projection onto each path and a
    constant-speed motion; the head predicts the residuals.

    Args:
        encoder: the goal-graph encoder, or the scene encoder (``model/encoder=scene``).
        head: the path-frame head.
        dt: seconds between future steps.
    """

    def __init__(self, encoder: GoalGraphEncoder | SceneEncoder, head: PathFrameHead, dt: float):
        super().__init__()
        self.encoder = encoder
        self.head = head
        self.register_buffer("times", dt * torch.arange(1, head.future_steps + 1), persistent=False)

    def forward(self, batch: Batch) -> Prediction:
        return self.decode(batch, *self.encoder(batch))

    def decode(self, batch: Batch, actor: Tensor, edges: Tensor, goals: Tensor) -> Prediction:
        """Everything after the encoder: ``actor [B, D]``, ``edges``/``goals [B, G, D]``
        embeddings -> the prediction."""
        along_res, cross_res, heading_res, logits = self.head(actor, edges, goals)
        b, g, n, t = along_res.shape
        start_along, start_cross = cartesian_to_path(
            batch.goal_paths, torch.zeros_like(batch.goal_paths[:, :, :1])
        )  # [B, G, 1]
        base = start_along + batch.current_speed[:, None, None] * self.times  # [B, G, T]
        along = base[:, :, None] + along_res
        cross = start_cross[:, :, None] + cross_res
        paths = batch.goal_paths[:, :, None].expand(b, g, n, *batch.goal_paths.shape[2:])
        points, tangent = path_to_cartesian(paths, along, cross)
        return Prediction.from_goal_modes(
            points, logits, batch.goal_mask, headings=tangent + heading_res
        )
