import torch

from ptnet.data.batch import Batch
from ptnet.data.features import feature_dims
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.losses.goal_modes import GoalModeLoss
from ptnet.models.decoders.path_frame import cartesian_to_path, path_to_cartesian
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.heads.path_frame_regression import PathFrameHead
from ptnet.models.nets.goalnet import GoalNet
from tests.lane_graphs import t_junction_scenario

F64 = torch.float64


def arc_path(radius: float = 20.0) -> torch.Tensor:
    angles = torch.linspace(-0.25, 2.5, 56, dtype=F64)  # ~1 m spacing, starting behind
    return torch.stack([radius * torch.sin(angles), radius - radius * torch.cos(angles)], -1)


def test_path_frame_round_trip_on_a_curved_path():
    path = arc_path()[None]
    segment = 2 * 20.0 * torch.sin(torch.tensor(2.75 / 55 / 2, dtype=F64))
    along = (torch.arange(5, 30, dtype=F64) + 0.5)[None] * segment  # segment midpoints
    cross = 0.8 * torch.sin(torch.linspace(0, 3, 25, dtype=F64))[None]
    points, tangent = path_to_cartesian(path, along, cross)
    back_along, back_cross = cartesian_to_path(path, points)
    torch.testing.assert_close(back_along, along, atol=1e-9, rtol=0)
    torch.testing.assert_close(back_cross, cross, atol=1e-9, rtol=0)
    again, _ = path_to_cartesian(path, back_along, back_cross)
    torch.testing.assert_close(again, points, atol=1e-9, rtol=0)
    # on the circle of radius 20 centred at (0, 20): a point with cross c lies at radius 20 - c
    radius = (points - torch.tensor([0.0, 20.0], dtype=F64)).norm(dim=-1)
    torch.testing.assert_close(radius, 20.0 - cross, atol=0.01, rtol=0)
    torch.testing.assert_close(
        tangent[0, 0], torch.tensor(5.5 / 20 - 0.25, dtype=F64), atol=0.01, rtol=0
    )


def test_path_frame_extends_the_ends_as_rays():
    path = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]], dtype=F64)
    points, _ = path_to_cartesian(
        path, torch.tensor([[-3.0, 5.0]], dtype=F64), torch.tensor([[1.0, -2.0]], dtype=F64)
    )
    torch.testing.assert_close(points[0], torch.tensor([[-3.0, 1.0], [5.0, -2.0]], dtype=F64))


def test_goalnet_starts_at_constant_speed_along_each_path_and_learns():
    config = SampleConfig()
    samples = build_samples(
        [t_junction_scenario("left"), t_junction_scenario("right", 0.1)],
        config,
        20,
        60,
        0.1,
    )
    batch = Batch.from_tensors(samples.tensors, slice(None)).trim_goals()
    torch.manual_seed(0)
    net = GoalNet(
        GoalGraphEncoder(feature_dims(config, 20, 60), hidden_dim=64),
        PathFrameHead(64, 60, temporal_modes=2),
        dt=0.1,
    )
    prediction = net(batch)
    assert prediction.trajectories.shape == (2, 6, 60, 2)
    step = prediction.trajectories[:, :, 1] - prediction.trajectories[:, :, 0]
    torch.testing.assert_close(step.norm(dim=-1), torch.full((2, 6), 0.8), atol=0.02, rtol=0)
    loss = GoalModeLoss(heading_weight=1.0)(prediction, batch)
    assert set(loss) == {"loss", "classification", "regression", "heading"}
    loss["loss"].backward()
    assert net.head.mlp[-1].weight.grad.abs().sum() > 0
