import math

import pytest
import torch
from hydra.utils import instantiate

from ptnet.data.features import feature_dims
from ptnet.data.samples.config import SampleConfig
from ptnet.losses.mtp import MTPLoss, endpoint_angles, mtp_best_mode
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.encoders.pooled_context import PooledContext
from ptnet.models.nets.mtp import MTP
from ptnet.models.prediction import Prediction
from tests.lane_graphs import batch_of, junction_batch, stem_scenario

CONFIG = SampleConfig()
STEPS = 10
LENGTH = 20.0  # m, ground-truth travel: straight ahead along +x


def rays(angle_deg: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """``[..., STEPS, 2]`` evenly spaced positions from the origin to ``length`` ``[...]`` metres
    at ``angle_deg`` ``[...]`` degrees (left of +x positive)."""
    angle = torch.deg2rad(angle_deg)[..., None]
    along = torch.linspace(1 / STEPS, 1.0, STEPS) * length[..., None]
    return torch.stack([along * torch.cos(angle), along * torch.sin(angle)], dim=-1)


def ray(angle_deg: float, length: float = LENGTH) -> torch.Tensor:
    """One ray ``[STEPS, 2]``, see :func:`rays`."""
    return rays(torch.tensor(angle_deg), torch.tensor(length))


def best_mode(modes: list[torch.Tensor], gt: torch.Tensor, threshold: float = 5.0) -> int:
    """The matched mode of one actor with ``modes`` ``[T, 2]`` each and ground truth ``gt``."""
    trajectories = torch.stack(modes)[None]
    return int(
        mtp_best_mode(trajectories[:, :, -1], gt[None, -1], trajectories, gt[None], threshold)
    )


def reference_best_mode(trajectories: torch.Tensor, gt: torch.Tensor, threshold: float) -> int:
    """The devkit's per-actor loop (with the smallest-angle fallback instead of a random mode)."""
    angles = endpoint_angles(trajectories[None, :, -1], gt[None, -1])[0].tolist()
    within = [m for m, angle in enumerate(angles) if angle <= threshold]
    if not within:
        return min(range(len(angles)), key=lambda m: (angles[m], m))
    distances = [float((trajectories[m] - gt).norm(dim=-1).mean()) for m in within]
    return min(zip(distances, within, strict=True))[1]


def test_outside_the_threshold_the_smallest_angle_wins():
    assert best_mode([ray(30), ray(90), ray(15)], ray(0)) == 2
    assert best_mode([ray(-15), ray(-30)], ray(0)) == 0


def test_within_the_threshold_the_closest_in_l2_wins_even_at_a_larger_angle():
    # the 2 deg mode stops after half the distance; the 4 deg one has the right length
    assert best_mode([ray(2, LENGTH / 2), ray(4)], ray(0)) == 1
    # a mode outside the threshold never wins over one inside, however close it is
    assert best_mode([ray(6), ray(4, LENGTH / 2)], ray(0)) == 1


def test_a_right_length_mode_at_90_degrees_loses_to_a_far_off_one_at_30_degrees():
    modes = [ray(90), ray(30, 3 * LENGTH)]
    distances = [float((mode - ray(0)).norm(dim=-1).mean()) for mode in modes]
    assert distances[0] < distances[1]  # closer in L2, yet the angle decides
    assert best_mode(modes, ray(0)) == 1


def test_the_angle_is_measured_from_the_ground_truth_direction_not_from_plus_x():
    assert best_mode([ray(30), ray(62), ray(88)], ray(60)) == 1
    assert best_mode([ray(175), ray(-178)], ray(180)) == 1


def test_ties_go_to_the_lowest_mode_index():
    assert best_mode([ray(15), ray(15), ray(-15)], ray(0)) == 0
    assert best_mode([ray(30), ray(1), ray(1)], ray(0)) == 1


def test_stationary_endpoints_count_as_angle_zero_and_distance_decides():
    stationary = torch.zeros(STEPS, 2)
    angles = endpoint_angles(torch.stack([stationary[-1], ray(90)[-1]])[None], ray(0)[None, -1])
    torch.testing.assert_close(angles, torch.tensor([[0.0, 90.0]]))
    # a stationary actor: every angle is 0, the closest mode wins whatever its direction
    assert best_mode([ray(0), ray(90, 1.0), ray(180, 2.0)], stationary) == 1
    assert best_mode([ray(0), stationary, ray(180, 2.0)], stationary + 0.01) == 1
    # a stationary mode is matched only when no moving mode is within the threshold
    assert best_mode([stationary, ray(3)], ray(0)) == 1
    assert best_mode([stationary, ray(30)], ray(0)) == 0


@pytest.mark.parametrize("seed", range(5))
def test_the_vectorised_matching_equals_the_per_actor_loop(seed):
    generator = torch.Generator().manual_seed(seed)
    b, m = 64, 4
    gt_angle = 360.0 * torch.rand(b, generator=generator) - 180.0
    gt = rays(gt_angle, 30.0 * torch.rand(b, generator=generator))
    offsets = 8.0 * torch.randn(b, m, generator=generator)  # degrees, about half within 5
    lengths = 1.0 + 30.0 * torch.rand(b, m, generator=generator)
    trajectories = rays(gt_angle[:, None] + offsets, lengths)
    best = mtp_best_mode(trajectories[:, :, -1], gt[:, -1], trajectories, gt, 5.0)
    expected = [reference_best_mode(trajectories[i], gt[i], 5.0) for i in range(b)]
    assert best.tolist() == expected
    within = offsets.abs() <= 5.0
    assert within.any(-1).any() and not within.any(-1).all()  # both branches are exercised


def test_the_loss_of_a_perfect_best_mode_is_its_cross_entropy_and_headings_wrap():
    trajectories = torch.stack([ray(30), ray(0), ray(2, LENGTH / 2)])[None]
    headings = torch.stack(
        [torch.full((STEPS,), 0.5), torch.full((STEPS,), 2 * math.pi), torch.zeros(STEPS)]
    )[None]
    log_probs = torch.log(torch.tensor([[0.2, 0.3, 0.5]]))
    batch = type("B", (), {})()
    batch.future, batch.future_heading = ray(0)[None], torch.zeros(1, STEPS)
    losses = MTPLoss()(
        Prediction(trajectories, log_probs, torch.ones(1, 3, dtype=torch.bool), headings=headings),
        batch,
    )
    torch.testing.assert_close(losses["classification"], -torch.log(torch.tensor(0.3)))
    torch.testing.assert_close(losses["regression"], torch.tensor(0.0))
    torch.testing.assert_close(losses["heading"], torch.tensor(0.0), atol=1e-6, rtol=0)
    torch.testing.assert_close(losses["loss"], losses["classification"], atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    "kwargs", [{"regression_weight": -1.0}, {"heading_weight": -0.1}, {"angle_threshold": 200.0}]
)
def test_bad_loss_settings_are_rejected_by_name(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        MTPLoss(**kwargs)


def make_net(num_modes: int = 3) -> MTP:
    torch.manual_seed(0)
    encoder = GoalGraphEncoder(feature_dims(CONFIG, 20, 60), hidden_dim=64)
    return MTP(PooledContext(encoder), hidden_dim=64, future_steps=60, num_modes=num_modes)


def test_mtp_returns_m_valid_modes_with_headings_and_a_distribution():
    batch = junction_batch()
    prediction = make_net(num_modes=4)(batch)
    b = len(batch)
    assert prediction.trajectories.shape == (b, 4, 60, 2)
    assert prediction.headings.shape == (b, 4, 60)
    assert prediction.mode_mask.shape == (b, 4) and prediction.mode_mask.all()
    torch.testing.assert_close(prediction.probabilities().sum(-1), torch.ones(b))
    assert prediction.goal_index is None


def test_bad_mode_count_is_rejected_by_name():
    with pytest.raises(ValueError, match="^num_modes must be >= 1, got 0"):
        make_net(num_modes=0)


def test_the_loss_is_finite_and_reaches_every_parameter_the_context_uses():
    batch = junction_batch()
    net = make_net()
    losses = MTPLoss()(net(batch), batch)
    assert all(torch.isfinite(value) for value in losses.values()), losses
    losses["loss"].backward()
    # the last edge update feeds only the edge embeddings, which the pooled context ignores
    unused = {
        n for n, _ in net.named_parameters() if n.startswith("context.encoder.edge_updates.1.")
    }
    assert unused
    for name, parameter in net.named_parameters():
        if name not in unused:
            assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name
            assert torch.isfinite(parameter.grad).all(), name


def test_overfitting_a_constant_straight_future_cuts_the_loss_by_over_90_percent():
    scenarios = [stem_scenario(speed, 0.0) for speed in (5.0, 7.0, 9.0, 11.0)]
    batch = batch_of(scenarios)
    net = make_net()
    loss_fn = MTPLoss()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    initial = loss_fn(net(batch), batch)["loss"].item()
    for _ in range(300):
        losses = loss_fn(net(batch), batch)
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
    final = loss_fn(net(batch), batch)
    assert final["loss"].item() < 0.1 * initial, (initial, final)
    assert final["classification"].item() < 0.05, final  # one mode is confidently matched


def test_the_model_config_builds_the_net(make_config):
    cfg = make_config("model=mtp", tiny=False)
    module = instantiate(cfg.model.module)
    assert module.net.num_modes == 6  # the suite's K (metrics.modes)
    assert module.net.future_steps == cfg.data.future_steps
    assert isinstance(module.loss, MTPLoss) and module.loss.angle_threshold == 5.0
