import pytest
import torch
from hydra.utils import instantiate

from ptnet.data.batch import GOAL_FIELDS, Batch
from ptnet.data.features import feature_dims
from ptnet.data.samples.config import SampleConfig
from ptnet.losses.goal_modes import GoalModeLoss, goal_mode_targets
from ptnet.metrics.feasibility import feasibility_violations
from ptnet.models.decoders.lateral_offset import LateralOffset
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.heads.temporal_profile import TemporalProfileHead
from ptnet.models.nets.ptnet import PTNet
from ptnet.models.prediction import Prediction
from tests.lane_graphs import batch_of, junction_batch, stem_scenario

CONFIG = SampleConfig()


def make_net(temporal_modes: int = 2, lateral: bool = False, **decoder) -> PTNet:
    torch.manual_seed(0)
    return PTNet(
        GoalGraphEncoder(feature_dims(CONFIG, 20, 60), hidden_dim=64),
        TemporalProfileHead(64, 60, temporal_modes),
        PurePursuitDecoder(output_dt=0.1, **decoder),
        lateral_offset=LateralOffset(64, temporal_modes) if lateral else None,
    )


def test_ptnet_returns_goal_major_modes_with_a_distribution_over_valid_ones():
    batch = junction_batch()
    prediction = make_net(temporal_modes=2)(batch)
    b, g = batch.goal_mask.shape
    assert prediction.trajectories.shape == (b, 2 * g, 60, 2)
    assert prediction.goal_index[0].tolist() == [0, 0, 1, 1, 2, 2]
    assert torch.allclose(prediction.probabilities().sum(-1), torch.ones(b))
    assert prediction.accelerations.abs().max() < 8.0


def test_padded_goals_do_not_change_the_real_goals_outputs():
    batch = junction_batch()
    padded = Batch(**{**vars(batch)})
    extra = lambda x: torch.cat([x, torch.zeros_like(x[:, :1])], dim=1)  # noqa: E731
    for name in set(GOAL_FIELDS) - {"goal_features", "edge_features"}:
        setattr(padded, name, extra(getattr(batch, name)))
    padded.goal_features = torch.cat(
        [batch.goal_features, torch.randn_like(batch.goal_features[:, :1])], 1
    )
    padded.edge_features = torch.cat(
        [batch.edge_features, torch.randn_like(batch.edge_features[:, :1])], 1
    )
    net = make_net(temporal_modes=1).eval()
    plain, with_pad = net(batch), net(padded)
    g = batch.goal_mask.shape[1]
    torch.testing.assert_close(with_pad.trajectories[:, :g], plain.trajectories)
    torch.testing.assert_close(with_pad.log_probs[:, :g], plain.log_probs)
    assert torch.isinf(with_pad.log_probs[:, g]).all()


def test_targets_split_over_matching_goals_and_pick_the_closest_temporal_mode():
    gt = torch.zeros(1, 4, 2)
    gt[..., 0] = torch.arange(1.0, 5.0)
    near, far = gt[0], gt[0] + 3.0
    trajectories = torch.stack([far, near, near, far, far, far])[None]  # 3 goals x 2 modes
    batch = type("B", (), {})()
    batch.future = gt
    batch.goal_mask = torch.tensor([[True, True, True]])
    batch.goal_match = torch.tensor([[True, True, False]])
    prediction = Prediction(
        trajectories, torch.log(torch.full((1, 6), 1 / 6)), torch.ones(1, 6, dtype=torch.bool)
    )
    target = goal_mode_targets(prediction, batch)
    torch.testing.assert_close(target, torch.tensor([[0.0, 0.5, 0.5, 0.0, 0.0, 0.0]]))
    losses = GoalModeLoss()(prediction, batch)
    assert torch.isclose(losses["classification"], torch.log(torch.tensor(6.0)))
    assert torch.isclose(losses["regression"], torch.tensor(0.0))


def test_overfitting_a_handful_of_samples_drives_the_loss_near_zero():
    # straight futures with distinct accelerations: the profile is the only thing to learn
    scenarios = [
        stem_scenario(speed, accel)
        for speed, accel in ((5.0, -0.8), (7.0, -0.3), (9.0, 0.4), (11.0, 1.0))
    ]
    batch = batch_of(scenarios)
    net = make_net(temporal_modes=1)
    loss_fn = GoalModeLoss()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(300):
        losses = loss_fn(net(batch), batch)
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
    prediction = net(batch)
    final = loss_fn(prediction, batch)
    target = goal_mode_targets(prediction, batch)
    entropy = -(target * target.clamp_min(1e-12).log()).sum(-1).mean()  # the floor of the CE
    assert final["regression"].item() < 0.01, final
    assert final["classification"].item() - entropy.item() < 0.02, final
    accel_true = torch.tensor([-0.8, -0.3, 0.4, 1.0])
    torch.testing.assert_close(
        prediction.accelerations[:, 0, 5:-5].mean(-1), accel_true, atol=0.05, rtol=0
    )


def test_lateral_offsets_learn_where_in_the_lane_the_futures_drive():
    """Futures 0.9 m left of their lanes' centrelines: with lateral offsets the regression
    error falls far below what the goal paths alone allow."""
    batch = junction_batch()
    batch.future = batch.future + torch.tensor([0.0, 0.9])
    errors = {}
    for lateral in (False, True):
        net = make_net(temporal_modes=1, lateral=lateral)
        optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
        for _ in range(150):
            losses = GoalModeLoss()(net(batch), batch)
            optimizer.zero_grad()
            losses["loss"].backward()
            optimizer.step()
        with torch.no_grad():
            prediction = net(batch)
        best = goal_mode_targets(prediction, batch).argmax(-1)
        chosen = prediction.trajectories[torch.arange(len(best)), best]
        errors[lateral] = float((chosen - batch.future).norm(dim=-1).mean())
    assert errors[True] < 0.5 * errors[False], errors


@pytest.mark.parametrize("lateral", [False, True])
@pytest.mark.parametrize("implementation", ["fused", "reference"])
def test_trained_trajectories_stay_feasible_and_plus_bounds_centripetal_accel(
    implementation, lateral
):
    batch = junction_batch()
    for decoder, keys in (
        ({}, ("curvature", "traversal_accel_min", "traversal_accel_max")),
        (
            {"max_centripetal_accel": 9.0},
            ("curvature", "traversal_accel_min", "traversal_accel_max", "centripetal_accel"),
        ),
    ):
        net = make_net(3, lateral, implementation=implementation, **decoder)
        if lateral:  # offsets far from the measured ones, up to the bound
            torch.nn.init.normal_(net.lateral_offset.mlp[-1].weight, std=1.0)
        prediction = net(batch)
        b, m = prediction.log_probs.shape
        violations = feasibility_violations(
            prediction.trajectories,
            prediction.headings,
            torch.zeros(b, m, 2),
            torch.zeros(b, m),
            0.1,
        )
        for key in keys:
            assert not violations[key].any(), key


def test_model_configs_build_the_nets(make_config):
    for model, modes in (("ptnet", 1), ("ptnet_plus", 1)):
        cfg = make_config(f"model={model}", tiny=False)
        module = instantiate(cfg.model.module)
        assert module.net.head.temporal_modes == modes
    plus = instantiate(make_config("model=ptnet_plus", tiny=False).model.module)
    assert plus.net.decoder.max_centripetal_accel == 9.0
    assert plus.net.decoder.implementation == "auto"
    assert isinstance(plus.net.lateral_offset, LateralOffset)
    paper = make_config("model=ptnet", "model.lateral_offset.enabled=false", tiny=False)
    assert instantiate(paper.model.module).net.lateral_offset is None
    reference = make_config("model=ptnet", "model.decoder.implementation=reference", tiny=False)
    assert instantiate(reference.model.module).net.decoder.implementation == "reference"
