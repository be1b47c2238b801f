import pytest
import torch
from hydra.utils import instantiate

from ptnet.data.batch import GOAL_FIELDS, Batch
from ptnet.data.features import feature_dims
from ptnet.data.samples.config import SampleConfig
from ptnet.losses.goal_modes import GoalModeLoss, goal_mode_targets
from ptnet.metrics.feasibility import feasibility_violations
from ptnet.models.decoders.lateral_offset import LateralOffset
from ptnet.models.decoders.map_free_path import MapFreePath
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.heads.temporal_profile import TemporalProfileHead
from ptnet.models.layers import MLP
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
    target, weights = goal_mode_targets(prediction, batch)
    torch.testing.assert_close(target, torch.tensor([[0.0, 0.5, 0.5, 0.0, 0.0, 0.0]]))
    torch.testing.assert_close(weights, target)
    losses = GoalModeLoss()(prediction, batch)
    assert torch.isclose(losses["classification"], torch.log(torch.tensor(6.0)))
    assert torch.isclose(losses["regression"], torch.tensor(0.0))


def test_reserve_profiles_train_beside_the_temporal_mode_and_share_the_probability_target():
    """One temporal mode and two reserve profiles per goal: half the probability goes to the
    temporal mode, half to the closest of all three; the regression to the temporal mode and to
    the closest reserve profile."""
    gt = torch.zeros(1, 4, 2)
    gt[..., 0] = torch.arange(1.0, 5.0)
    near, mid, far = gt[0], gt[0] + 1.0, gt[0] + 3.0
    # goal 0: temporal far, reserves near / far; goal 1: temporal mid, reserves far / mid
    trajectories = torch.stack([far, near, far, mid, far, mid])[None]
    batch = type("B", (), {})()
    batch.future = gt
    batch.goal_mask = torch.tensor([[True, True]])
    batch.goal_match = torch.tensor([[True, True]])
    prediction = Prediction(
        trajectories, torch.log(torch.full((1, 6), 1 / 6)), torch.ones(1, 6, dtype=torch.bool)
    )
    target, weights = goal_mode_targets(prediction, batch, temporal_modes=1)
    torch.testing.assert_close(target, torch.tensor([[0.25, 0.25, 0.0, 0.5, 0.0, 0.0]]))
    only_closest = goal_mode_targets(prediction, batch, temporal_modes=1, temporal_share=0.0)
    torch.testing.assert_close(only_closest[0], torch.tensor([[0.0, 0.5, 0.0, 0.5, 0.0, 0.0]]))
    torch.testing.assert_close(weights, torch.tensor([[0.5, 0.5, 0.0, 0.5, 0.0, 0.5]]))
    with pytest.raises(ValueError, match="temporal_modes=4 must be between 1 and the 3"):
        goal_mode_targets(prediction, batch, temporal_modes=4)


def test_an_mlps_hidden_layer_is_what_its_last_layer_reads():
    """The head's hidden layer, which the lateral offsets and map-free curvatures read."""
    torch.manual_seed(0)
    x = torch.randn(4, 6)
    mlp = MLP(6, 5, 3)
    assert mlp.hidden(x).shape == (4, 5)
    torch.testing.assert_close(mlp[-1](mlp.hidden(x)), mlp(x))
    assert torch.equal(MLP(6, 5, 3, num_layers=1).hidden(x), x)


@pytest.mark.parametrize("lateral", [False, True])
def test_reserve_profiles_leave_the_paper_nets_loss_gradients_as_they_are(lateral):
    """PTNet-1T with reserve profiles up to 6 and without: the same weights of the paper's net
    get the same loss gradients (the reserves read the embeddings detached and the gate
    factors out of the paper's classification)."""
    batch = junction_batch()
    nets = {}
    for fill in (None, 6):
        torch.manual_seed(0)
        nets[fill] = PTNet(
            GoalGraphEncoder(feature_dims(CONFIG, 20, 60), hidden_dim=32),
            TemporalProfileHead(32, 60, temporal_modes=1, fill_modes=fill),
            PurePursuitDecoder(output_dt=0.1, implementation="reference"),
            lateral_offset=LateralOffset(32, 1, reserve_modes=0 if fill is None else 5)
            if lateral
            else None,
        )
    paper, filled = nets[None], nets[6]
    filled.load_state_dict(paper.state_dict(), strict=False)
    gradients = {}
    for fill, net in nets.items():
        with torch.no_grad():  # train the reserves' last layers away from their start
            head_reserve = None if net.head.reserve_mlp is None else net.head.reserve_mlp[-1]
            for layer in (head_reserve, getattr(net.lateral_offset, "reserve_out", None)):
                if layer is not None:
                    layer.weight.normal_(0, 0.1)
        loss = GoalModeLoss(temporal_modes=1, speed_weight=1.0)(net(batch), batch)["loss"]
        net.zero_grad()
        loss.backward()
        gradients[fill] = {n: p.grad for n, p in net.named_parameters() if "reserve" not in n}
    assert gradients[None].keys() == gradients[6].keys()
    for name, gradient in gradients[None].items():
        torch.testing.assert_close(gradients[6][name], gradient, rtol=1e-4, atol=1e-6, msg=name)


def test_reserve_profiles_fill_k_distinct_modes_for_an_actor_with_one_path():
    """An untrained PTNet-1T with ``fill_modes=6``: every goal has the temporal mode and five
    reserve profiles starting from distinct constant accelerations, so after merging modes
    closer than 1 m at the end a moving actor with a single path still has 6 modes."""
    batch = batch_of([stem_scenario(8.0, 0.0)])
    batch.goal_mask[:, 1:] = False  # the first goal path alone
    torch.manual_seed(0)
    net = PTNet(
        GoalGraphEncoder(feature_dims(CONFIG, 20, 60), hidden_dim=64),
        TemporalProfileHead(64, 60, temporal_modes=1, fill_modes=6),
        PurePursuitDecoder(output_dt=0.1),
        lateral_offset=LateralOffset(64, 1, reserve_modes=5),
    )
    prediction = net(batch)
    assert prediction.trajectories.shape[1] == 6 * batch.goal_mask.shape[1]
    merged = prediction.merge_near_duplicates(1.0)
    assert int(merged.mode_mask.sum()) == 6
    torch.testing.assert_close(merged.probabilities().sum(-1), torch.ones(1))
    accelerations = prediction.accelerations[0, :6, 0]
    torch.testing.assert_close(
        accelerations, torch.tensor([0.0, 0.5, -0.5, 1.0, -1.0, 1.5]), atol=1e-5, rtol=0
    )


@pytest.fixture
def one_thread():
    """torch on one intra-op thread for the test, restored after it."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_overfitting_a_handful_of_samples_drives_the_loss_near_zero(one_thread):
    """On one thread: 300 Adam steps amplify the matmuls' rounding, and at 2 threads this
    fit ends in another optimum (regression 0.21 with the fused rollout, 0.0016 with the
    reference one), already so at commit eaae12f; the order of the suite used to
    hide it (an earlier test left torch on 1 thread)."""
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
    target = goal_mode_targets(prediction, batch)[0]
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
        best = goal_mode_targets(prediction, batch)[0].argmax(-1)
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
            torch.nn.init.normal_(net.lateral_offset.out.weight, std=1.0)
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
        assert module.net.head.modes == 6  # the av2 suite's K: reserve profiles fill it
        assert module.net.lateral_offset.reserve_out is not None
        assert isinstance(module.net.map_free_path, MapFreePath)
        assert module.net.map_free_path.modes == 6
        assert module.loss.temporal_modes == modes
    paper_modes = make_config("model=ptnet", "model.fill_modes=null", tiny=False)
    assert instantiate(paper_modes.model.module).net.head.modes == 1
    plus = instantiate(make_config("model=ptnet_plus", tiny=False).model.module)
    assert plus.net.decoder.max_centripetal_accel == 9.0
    assert plus.net.decoder.implementation == "auto"
    assert isinstance(plus.net.lateral_offset, LateralOffset)
    paper = make_config("model=ptnet", "model.lateral_offset.enabled=false", tiny=False)
    assert instantiate(paper.model.module).net.lateral_offset is None
    arc = make_config("model=ptnet", "model.map_free_path.enabled=false", tiny=False)
    assert instantiate(arc.model.module).net.map_free_path is None
    tight = make_config("model=ptnet", "model.decoder.max_curvature=0.15", tiny=False)
    with pytest.raises(
        Exception, match=r"model.map_free_path.max_curvature must be in \(0, 0.15\]"
    ):
        instantiate(tight.model.module)
    reference = make_config("model=ptnet", "model.decoder.implementation=reference", tiny=False)
    assert instantiate(reference.model.module).net.decoder.implementation == "reference"


@pytest.mark.parametrize("implementation", ["fused", "reference"])
def test_training_rolls_out_only_the_scored_goals_with_the_same_loss_and_gradients(
    make_config, implementation
):
    """The default PTNet (reserve profiles, lateral offsets, the learned map-free path) rolls
    out only the goals its loss scores in a training step: the same loss and weight gradients
    as rolling out every goal, the scored goals' trajectories equal, the others' zero."""
    cfg = make_config("model=ptnet", f"model.decoder.implementation={implementation}", tiny=False)
    torch.manual_seed(0)
    module = instantiate(cfg.model.module)
    net = module.net
    with torch.no_grad():  # profiles, offsets and curvatures away from their zero start
        for parameter in net.parameters():
            parameter.add_(0.02 * torch.randn_like(parameter))
    batch = junction_batch()
    batch.goal_is_map_free[0, -1] = True  # a map-free goal among the scored ones
    batch.goal_match[0, -1] = True
    scored = module.loss.scored_goals(batch)
    assert scored.any() and (batch.goal_mask & ~scored).any()
    decoded = []

    def count_pairs(_, inputs, __):  # the (actor, goal) pairs of the decoder's paths
        decoded.append(inputs[0].shape[0] * inputs[0].shape[1])

    net.decoder.register_forward_hook(count_pairs)
    results = {}
    for name, rollout_goals in (("every goal", None), ("training", scored)):
        prediction = net(batch, rollout_goals=rollout_goals)
        losses = module.loss(prediction, batch)
        net.zero_grad()
        losses["loss"].backward()
        gradients = {n: p.grad.clone() for n, p in net.named_parameters() if p.grad is not None}
        results[name] = prediction, losses, gradients
    assert decoded == [int(batch.goal_mask.sum()), int(scored.sum())]
    (every, every_losses, every_gradients), (trained, losses, gradients) = results.values()
    for key, value in every_losses.items():
        torch.testing.assert_close(losses[key], value, msg=key)
    assert every_gradients.keys() == gradients.keys()
    for name, gradient in every_gradients.items():
        torch.testing.assert_close(gradients[name], gradient, rtol=1e-4, atol=1e-6, msg=name)
    per_mode = scored.repeat_interleave(trained.trajectories.shape[1] // scored.shape[1], 1)
    torch.testing.assert_close(trained.trajectories[per_mode], every.trajectories[per_mode])
    assert not trained.trajectories[~per_mode].any() and not trained.speeds[~per_mode].any()
    torch.testing.assert_close(trained.log_probs, every.log_probs)

    module.model_step(batch)  # the LightningModule's training step passes the scored goals
    assert decoded[-1] == int(scored.sum())
    nothing = net(batch, rollout_goals=torch.zeros_like(scored))  # no goal scored: no rollout
    assert decoded[-1] == 0 and not nothing.trajectories.any()
