import math
from collections.abc import Callable

import pytest
import torch

from ptnet.data.batch import Batch
from ptnet.data.features import feature_dims
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.lit_module import TrajectoryModule
from ptnet.losses.covernet import CoverNetLoss
from ptnet.losses.multipath import MultiPathLoss
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.encoders.pooled_context import PooledContext
from ptnet.models.nets.covernet import CoverNet
from ptnet.models.nets.multipath import MultiPath, MultiPathPrediction
from ptnet.models.prediction import Prediction
from ptnet.models.trajectory_sets import epsilon_coverage_set, kmeans_anchors
from tests.lane_graphs import t_junction_scenario

CONFIG = SampleConfig()
STEPS = 60
DT = 0.1


def lines(angles_deg: torch.Tensor, speeds: torch.Tensor, steps: int = STEPS) -> torch.Tensor:
    """``[N, steps, 2]`` straight constant-speed futures from the origin, one per angle
    (degrees) and speed (m/s)."""
    angle = torch.deg2rad(angles_deg)[:, None]
    along = speeds[:, None] * DT * torch.arange(1, steps + 1)
    return torch.stack([along * torch.cos(angle), along * torch.sin(angle)], dim=-1)


def random_futures(n: int = 300, seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    angles = 40 * torch.rand(n, generator=generator) - 20
    speeds = 2 + 10 * torch.rand(n, generator=generator)
    return lines(angles, speeds)


def max_step_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``[A, B]`` largest step distance between every trajectory of ``a`` and of ``b``."""
    return (a[:, None] - b[None]).norm(dim=-1).amax(-1)


def test_kmeans_anchors_land_on_the_means_of_separated_families():
    generator = torch.Generator().manual_seed(0)
    families = []
    for angle, speed in ((-30.0, 5.0), (0.0, 10.0), (30.0, 7.0)):
        angles = angle + torch.randn(20, generator=generator)
        speeds = speed + 0.3 * torch.randn(20, generator=generator)
        families.append(lines(angles, speeds))
    futures = torch.cat(families)
    means = torch.stack([family.mean(0) for family in families])
    anchors = kmeans_anchors(futures, k=3, iterations=20, seed=0)
    assert anchors.shape == (3, STEPS, 2)
    match = (anchors[:, None] - means[None]).norm(dim=-1).mean(-1).argmin(0)
    assert sorted(match.tolist()) == [0, 1, 2]
    torch.testing.assert_close(anchors[match], means, atol=1e-4, rtol=0)


def test_kmeans_anchors_are_deterministic_for_a_seed_and_use_every_point_at_k_equal_n():
    futures = random_futures(120)
    first = kmeans_anchors(futures, k=8, iterations=30, seed=3)
    assert torch.equal(first, kmeans_anchors(futures, k=8, iterations=30, seed=3))
    few = futures[:5]
    anchors = kmeans_anchors(few, k=5, iterations=5, seed=0)
    assert max_step_distance(few, anchors).min(1).values.max() < 1e-5


def test_kmeans_anchors_reject_fewer_futures_than_anchors():
    with pytest.raises(ValueError, match="k = 5 anchors exceed the 4 training futures"):
        kmeans_anchors(random_futures(4), k=5)


def test_every_future_lies_within_epsilon_of_a_set_member():
    futures = random_futures()
    for max_candidates in (4096, 7):  # the exact greedy cover, and draws of 7 candidates
        members = epsilon_coverage_set(futures, 1.0, 1000, max_candidates=max_candidates)
        assert max_step_distance(futures, members).min(1).values.max() <= 1.0


def test_the_set_shrinks_as_epsilon_grows():
    futures = random_futures()
    sizes = [len(epsilon_coverage_set(futures, eps, 1000)) for eps in (0.5, 1.0, 2.0, 4.0, 8.0)]
    assert sizes == sorted(sizes, reverse=True), sizes
    assert sizes[0] > sizes[-1]


def test_greedy_coverage_takes_the_most_covering_trajectory_first():
    # straight lines along x at constant lateral offsets: with epsilon = 1 m the 1.0 m line
    # covers every line but the 5 m one; the 5 m line covers only itself
    offsets = torch.tensor([0.0, 0.9, 1.0, 1.1, 2.0, 5.0])
    futures = lines(torch.zeros(6), torch.full((6,), 8.0))
    futures[..., 1] = offsets[:, None]
    members = epsilon_coverage_set(futures, epsilon=1.0, max_size=10)
    torch.testing.assert_close(members, futures[[2, 5]])
    torch.testing.assert_close(epsilon_coverage_set(futures, 1.0, max_size=1), futures[[2]])


def test_bad_coverage_config_names_the_parameter():
    futures = random_futures(10)
    with pytest.raises(ValueError, match="^epsilon must be > 0"):
        epsilon_coverage_set(futures, 0.0, 10)
    with pytest.raises(ValueError, match="^max_size must be >= 1"):
        epsilon_coverage_set(futures, 1.0, 0)


class FakeData:
    """The two datamodule methods ``fit_to_data`` uses, counting the computations."""

    def __init__(self, futures: torch.Tensor):
        self.futures = futures
        self.store: dict[str, torch.Tensor] = {}
        self.computed: list[str] = []

    def train_futures(self) -> torch.Tensor:
        return self.futures

    def cached(self, name: str, compute: Callable[[], torch.Tensor]) -> torch.Tensor:
        if name not in self.store:
            self.computed.append(name)
            self.store[name] = compute()
        return self.store[name]


def junction_batch() -> Batch:
    scenarios = [
        t_junction_scenario(turn, speed=speed)
        for turn, speed in (("left", 6.0), ("left", 7.0), ("right", 8.5), ("right", 9.5))
    ]
    samples = build_samples(scenarios, CONFIG, 20, STEPS, DT)
    return Batch.from_tensors(samples.tensors, slice(None)).trim_goals()


def context() -> PooledContext:
    return PooledContext(GoalGraphEncoder(feature_dims(CONFIG, 20, STEPS), hidden_dim=32))


def make_multipath(num_anchors: int = 4) -> MultiPath:
    torch.manual_seed(0)
    return MultiPath(context(), 32, STEPS, num_anchors=num_anchors, kmeans_iterations=10)


def make_covernet(max_set_size: int = 64) -> CoverNet:
    torch.manual_seed(0)
    return CoverNet(context(), 32, STEPS, epsilon=2.0, max_set_size=max_set_size)


def test_multipath_fits_anchors_once_and_predicts_anchor_plus_offset():
    batch, data = junction_batch(), FakeData(random_futures(40))
    net = make_multipath()
    assert not net.fitted
    net.fit_to_data(data)
    net.fit_to_data(data)
    assert len(data.computed) == 1
    torch.testing.assert_close(net.anchors, kmeans_anchors(data.futures, 4, 10, 0))
    prediction = net(batch)
    assert isinstance(prediction, MultiPathPrediction)
    assert prediction.trajectories.shape == prediction.log_std.shape == (len(batch), 4, STEPS, 2)
    assert prediction.headings is None and prediction.mode_mask.all()
    torch.testing.assert_close(prediction.probabilities().sum(-1), torch.ones(len(batch)))
    # the last layer starts at zero: every mode on its anchor
    torch.testing.assert_close(prediction.trajectories, net.anchors.expand(len(batch), -1, -1, -1))


def test_multipath_anchors_survive_a_state_dict_round_trip():
    batch = junction_batch()
    net = make_multipath()
    net.fit_to_data(FakeData(random_futures(40)))
    fresh = make_multipath()
    fresh.load_state_dict(net.state_dict())
    assert fresh.fitted
    torch.testing.assert_close(fresh.anchors, net.anchors)
    torch.testing.assert_close(fresh(batch).trajectories, net(batch).trajectories)


def test_multipath_loss_is_the_matched_anchors_cross_entropy_plus_its_gaussian_nll():
    anchors = torch.stack([torch.zeros(3, 2), torch.full((3, 2), 4.0)])  # [2, 3, 2]
    future = torch.full((1, 3, 2), 3.0)  # closest to anchor 1
    trajectories = anchors[None] + 0.5  # errors: anchor 1 is 1.5 m off per coordinate
    log_std = torch.zeros(1, 2, 3, 2, requires_grad=True)
    log_probs = torch.log(torch.tensor([[0.25, 0.75]]))
    prediction = MultiPathPrediction(
        trajectories,
        log_probs,
        torch.ones(1, 2, dtype=torch.bool),
        log_std=log_std,
        anchors=anchors,
    )
    batch = Batch.__new__(Batch)
    batch.future = future
    losses = MultiPathLoss()(prediction, batch)
    assert math.isclose(losses["classification"].item(), -math.log(0.75), rel_tol=1e-6)
    expected_nll = 2 * (0.5 * 1.5**2 + 0.5 * math.log(2 * math.pi))
    assert math.isclose(losses["nll"].item(), expected_nll, rel_tol=1e-6)
    losses["loss"].backward()
    assert log_std.grad[0, 1].abs().min() > 0 and log_std.grad[0, 0].abs().max() == 0


def test_multipath_loss_is_finite_and_trains_the_whole_net():
    batch = junction_batch()
    net = make_multipath()
    net.fit_to_data(FakeData(random_futures(40)))
    losses = MultiPathLoss()(net(batch), batch)
    assert all(torch.isfinite(value) for value in losses.values())
    losses["loss"].backward()
    last = net.head[-1].weight.grad.view(4, 4 * STEPS + 1, -1)
    assert last[:, : 2 * STEPS].abs().sum() > 0  # offsets
    assert last[:, 2 * STEPS : 4 * STEPS].abs().sum() > 0  # log standard deviations
    assert last[:, -1].abs().sum() > 0  # logits
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)


def test_covernet_masks_the_modes_beyond_its_set():
    batch, data = junction_batch(), FakeData(random_futures(40))
    net = make_covernet()
    with pytest.raises(RuntimeError, match="fit_to_data"):
        net(batch)
    net.fit_to_data(data)
    net.fit_to_data(data)
    assert len(data.computed) == 1
    size = len(net.trajectory_set)
    assert 1 <= size < 40  # fewer members than futures, and fewer than the 64 modes
    torch.testing.assert_close(net.trajectory_set, epsilon_coverage_set(data.futures, 2.0, 64))
    prediction = net(batch)
    assert prediction.trajectories.shape == (len(batch), 64, STEPS, 2)
    assert prediction.headings is None
    assert prediction.mode_mask[:, :size].all() and not prediction.mode_mask[:, size:].any()
    assert torch.isinf(prediction.log_probs[:, size:]).all()
    torch.testing.assert_close(prediction.probabilities().sum(-1), torch.ones(len(batch)))
    torch.testing.assert_close(prediction.trajectories[0, :size], net.trajectory_set)


def test_covernet_set_survives_loading_into_a_fresh_lightning_module():
    batch = junction_batch()
    module = TrajectoryModule(make_covernet(), CoverNetLoss(), None, None, DT, STEPS)
    module.net.fit_to_data(FakeData(random_futures(40)))
    fresh = TrajectoryModule(make_covernet(), CoverNetLoss(), None, None, DT, STEPS)
    assert len(fresh.net.trajectory_set) == 0
    fresh.load_state_dict(module.state_dict())
    torch.testing.assert_close(fresh.net.trajectory_set, module.net.trajectory_set)
    torch.testing.assert_close(fresh(batch).log_probs, module(batch).log_probs)


def test_covernet_rejects_a_set_larger_than_its_logits():
    net = make_covernet(max_set_size=16)
    state = net.state_dict() | {"trajectory_set": random_futures(17)}
    with pytest.raises(ValueError, match="max_set_size=16"):
        net.load_state_dict(state)


def test_covernet_loss_targets_the_closest_valid_member_and_trains_the_logits():
    members = lines(torch.tensor([0.0, 10.0, 0.0]), torch.tensor([8.0, 8.0, 9.0]), steps=5)
    future = members[2:3] + 0.1  # the third mode is masked: the first one is the target
    log_probs = torch.log(torch.tensor([[0.2, 0.8, 0.0]])).requires_grad_()
    prediction = Prediction(members[None], log_probs, torch.tensor([[True, True, False]]))
    batch = Batch.__new__(Batch)
    batch.future = future
    losses = CoverNetLoss()(prediction, batch)
    assert math.isclose(losses["loss"].item(), -math.log(0.2), rel_tol=1e-6)
    expected_error = (members[0] - future[0]).norm(dim=-1).mean()
    assert math.isclose(losses["set_error"].item(), expected_error.item(), rel_tol=1e-6)

    real = junction_batch()
    net = make_covernet()
    net.fit_to_data(FakeData(random_futures(40)))
    losses = CoverNetLoss()(net(real), real)
    assert torch.isfinite(losses["loss"])
    losses["loss"].backward()
    assert net.head[-1].weight.grad.abs().sum() > 0
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)
