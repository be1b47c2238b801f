import math

import numpy as np
import pytest
import torch

from ptnet.contracts.goal_frame import goal_frame
from ptnet.data.features import feature_dims
from ptnet.data.goal_paths import map_free_path
from ptnet.data.path_config import PathConfig
from ptnet.data.samples.config import SampleConfig
from ptnet.losses.goal_modes import GoalModeLoss
from ptnet.metrics.feasibility import feasibility_violations
from ptnet.models.decoders.lateral_offset import LateralOffset
from ptnet.models.decoders.map_free_path import (
    CurvatureProfile,
    MapFreePath,
    base_curvature,
)
from ptnet.models.decoders.map_free_path import map_free_path as build_map_free_path
from ptnet.models.decoders.pure_pursuit import PurePursuitDecoder
from ptnet.models.encoders.goal_graph import GoalGraphEncoder
from ptnet.models.heads.temporal_profile import TemporalProfileHead
from ptnet.models.nets.ptnet import PTNet
from tests.lane_graphs import junction_batch

CONFIG = SampleConfig()


def arc_paths(curvatures=(0.0, 0.05, -0.1, 0.02)) -> torch.Tensor:
    """``[len(curvatures), P, 2]`` map-free paths of the data's default config, actor frame."""
    config = PathConfig()
    paths = [map_free_path(np.zeros(2), 0.0, config, curvature).points for curvature in curvatures]
    return torch.tensor(np.stack(paths), dtype=torch.float32)


@pytest.mark.parametrize("implementation", ["fused", "reference"])
def test_zero_profile_reproduces_the_map_free_path(implementation):
    paths = arc_paths()
    stations = goal_frame(paths).stations
    profile = CurvatureProfile(implementation=implementation)
    bent = profile(paths, torch.zeros(len(paths), 3, profile.knots), stations)
    assert bent.shape == (len(paths), 3, paths.shape[1], 2)
    torch.testing.assert_close(bent, paths[:, None].expand_as(bent), atol=1e-5, rtol=0)


@pytest.mark.parametrize("implementation", ["fused", "reference"])
def test_bent_paths_stay_within_the_bound_keep_their_spacing_and_the_points_behind(implementation):
    paths = arc_paths().double()
    stations = goal_frame(paths).stations
    profile = CurvatureProfile(max_curvature=0.15, implementation=implementation)
    generator = torch.Generator().manual_seed(0)
    raw = 5.0 * torch.randn(len(paths), 4, profile.knots, generator=generator).double()
    bent = profile(paths, raw, stations)
    bent_curvatures, _ = base_curvature(bent)
    assert bent_curvatures.abs().max() <= 0.15 + 1e-9
    curvatures = profile.curvatures(paths, raw, stations)
    torch.testing.assert_close(curvatures, bent_curvatures, atol=1e-9, rtol=0)
    float_curvatures = profile.curvatures(paths.float(), raw.float(), stations.float())
    assert float_curvatures.abs().max() <= 0.15 + 1e-6
    spacing = (bent[..., 1:, :] - bent[..., :-1, :]).norm(dim=-1)
    before = (paths[..., 1:, :] - paths[..., :-1, :]).norm(dim=-1)
    torch.testing.assert_close(spacing, before[:, None].expand_as(spacing))
    behind = (stations <= 0)[:, None].expand(-1, 4, -1)
    torch.testing.assert_close(bent[behind], paths[:, None].expand_as(bent)[behind])
    assert (bent[:, :, -1] - paths[:, None, -1]).norm(dim=-1).min() > 1.0


def test_bent_curvature_is_the_bounded_tanh_of_the_base_and_the_interpolated_profile():
    bound = 0.08  # the arcs of 0.1 1/m curve beyond its clip, 0.0792 1/m
    paths = arc_paths((0.0, 0.03, -0.1, 0.079, 0.1)).double()
    stations = goal_frame(paths).stations
    profile = CurvatureProfile(max_curvature=bound)
    generator = torch.Generator().manual_seed(1)
    raw = 2.0 * torch.randn(len(paths), 3, profile.knots, generator=generator).double()
    curvatures = profile.curvatures(paths, raw, stations).numpy()
    base = base_curvature(paths)[0].numpy()
    assert (np.abs(base) > 0.99 * bound).any() and (np.abs(base) < 0.99 * bound).any()
    knots = np.concatenate([np.zeros((len(paths), 3, 1)), raw.numpy()], axis=-1)
    for path in range(len(paths)):
        points = stations[path, 1:-1].numpy()
        start = np.arctanh(np.clip(base[path] / bound, -0.99, 0.99))
        inside = np.abs(base[path]) <= 0.99 * bound
        for mode in range(3):
            residual = np.interp(points, profile.stations.numpy(), knots[path, mode])
            bent = bound * np.tanh(start + residual)
            # inside the clip a zero profile gives back the base itself
            expected = np.where(inside, base[path] + bent - bound * np.tanh(start), bent)
            np.testing.assert_allclose(curvatures[path, mode], expected, atol=1e-12)


def test_raw_values_give_the_wanted_curvature_at_the_knots():
    paths = arc_paths()
    stations = goal_frame(paths).stations
    profile = CurvatureProfile()
    wanted = torch.linspace(-0.15, 0.15, profile.knots).expand(len(paths), 1, -1)
    raw = profile.raw_values(paths, stations, wanted)
    curvature = profile.curvatures(paths, raw, stations)
    knot_points = (stations[:, 1:-1, None] - profile.stations[1:]).abs().argmin(-2)
    torch.testing.assert_close(
        curvature[:, 0].gather(-1, knot_points), wanted[:, 0], atol=1e-3, rtol=0
    )


def test_gradients_reach_the_output_layers_and_lane_goals_are_untouched():
    batch = junction_batch()
    batch.goal_is_map_free[:] = False
    batch.goal_is_map_free[:, 0] = True
    torch.manual_seed(0)
    module = MapFreePath(16, 1, CurvatureProfile(), reserve_modes=2)
    for layer in (module.out, module.reserve_out):
        torch.nn.init.normal_(layer.weight, std=0.5)
    b, g = batch.goal_mask.shape
    hidden, reserve_hidden = torch.randn(b, g, 16), torch.randn(b, g, 16)
    out = module(
        batch.goal_paths,
        batch.goal_paths,
        batch.goal_is_map_free,
        batch.goal_stations,
        hidden,
        reserve_hidden,
    )
    assert out.shape == (b, g, 3, *batch.goal_paths.shape[2:])
    torch.testing.assert_close(out[:, 1:], batch.goal_paths[:, 1:, None].expand_as(out[:, 1:]))
    assert not torch.allclose(out[:, 0], batch.goal_paths[:, 0, None].expand_as(out[:, 0]))
    out[..., 1].sum().backward()
    for layer in (module.out, module.reserve_out):
        grad = layer.weight.grad
        assert torch.isfinite(grad).all() and grad.abs().sum() > 0


def test_a_batch_without_map_free_goals_keeps_its_paths_and_bends_nothing():
    batch = junction_batch()
    module = MapFreePath(16, 1, CurvatureProfile(), reserve_modes=2)
    b, g = batch.goal_mask.shape
    out = module(
        batch.goal_paths,
        batch.goal_paths,
        torch.zeros(b, g, dtype=torch.bool),
        batch.goal_stations,
        torch.randn(b, g, 16),
        torch.randn(b, g, 16),
    )
    assert out.shape == (b, g, 3, *batch.goal_paths.shape[2:])
    torch.testing.assert_close(out, batch.goal_paths[:, :, None].expand_as(out))


def make_net(fill, lateral=True, implementation="reference", hidden=32) -> PTNet:
    torch.manual_seed(0)
    reserves = 0 if fill is None else fill - 1
    return PTNet(
        GoalGraphEncoder(feature_dims(CONFIG, 20, 60), hidden_dim=hidden),
        TemporalProfileHead(hidden, 60, temporal_modes=1, fill_modes=fill),
        PurePursuitDecoder(output_dt=0.1, implementation=implementation),
        lateral_offset=LateralOffset(hidden, 1, reserve_modes=reserves) if lateral else None,
        map_free_path=build_map_free_path(True, hidden, 1, (0.0, 5.0, 20.0, 80.0), 0.2, 0.3, fill),
    )


def map_free_batch():
    """The junction batch with its first goal of every actor the map-free arc path."""
    batch = junction_batch()
    batch.goal_paths[:, 0] = arc_paths((0.05, -0.02, 0.0, 0.1))[: len(batch)]
    frame = goal_frame(batch.goal_paths)
    batch.goal_normals, batch.goal_stations, batch.goal_start_offset = frame
    batch.goal_is_map_free[:] = False
    batch.goal_is_map_free[:, 0] = True
    return batch


@pytest.mark.parametrize("lateral", [False, True])
def test_reserve_curvatures_leave_the_paper_nets_loss_gradients_as_they_are(lateral):
    batch = map_free_batch()
    nets = {fill: make_net(fill, lateral) for fill in (None, 6)}
    nets[6].load_state_dict(nets[None].state_dict(), strict=False)
    gradients = {}
    for fill, net in nets.items():
        with torch.no_grad():  # bend the paths away from the arc, the reserves' too
            torch.manual_seed(1)
            torch.nn.init.normal_(net.map_free_path.out.weight, std=0.1)
            for layer in (
                None if net.head.reserve_mlp is None else net.head.reserve_mlp[-1],
                getattr(net.lateral_offset, "reserve_out", None),
                net.map_free_path.reserve_out,
            ):
                if layer is not None:
                    layer.weight.normal_(0, 0.1)
        loss = GoalModeLoss(temporal_modes=1)(net(batch), batch)["loss"]
        net.zero_grad()
        loss.backward()
        gradients[fill] = {n: p.grad for n, p in net.named_parameters() if "reserve" not in n}
    assert gradients[None]["map_free_path.out.weight"].abs().sum() > 0
    assert gradients[None]["head.mlp.0.weight"].abs().sum() > 0
    assert gradients[None].keys() == gradients[6].keys()
    for name, gradient in gradients[None].items():
        torch.testing.assert_close(gradients[6][name], gradient, rtol=1e-4, atol=1e-6, msg=name)


def test_learned_map_free_paths_decode_feasibly_and_both_rollouts_agree():
    batch = map_free_batch()
    predictions = {}
    for implementation in ("fused", "reference"):
        net = make_net(6, implementation=implementation)
        with torch.no_grad():
            for layer in (net.map_free_path.out, net.map_free_path.reserve_out):
                torch.nn.init.normal_(layer.weight, std=1.0)
            predictions[implementation] = net(batch)
    fused, reference = predictions["fused"], predictions["reference"]
    torch.testing.assert_close(fused.trajectories, reference.trajectories, atol=1e-3, rtol=0)
    b, m = fused.log_probs.shape
    violations = feasibility_violations(
        fused.trajectories, fused.headings, torch.zeros(b, m, 2), torch.zeros(b, m), 0.1
    )
    for key in ("curvature", "traversal_accel_min", "traversal_accel_max"):
        assert not violations[key].any(), key
    map_free_modes = fused.trajectories[:, :6]
    assert (map_free_modes[:, :, -1] - map_free_modes[:, :1, -1]).norm(dim=-1).max() > 1.0


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"max_curvature": 0.0}, "model.map_free_path.max_curvature"),
        ({"max_curvature": -0.1}, "model.map_free_path.max_curvature"),
        ({"max_curvature": 0.31}, "model.map_free_path.max_curvature"),
        ({"max_curvature": math.nan}, "model.map_free_path.max_curvature"),
        ({"stations": (0.0, 10.0, 10.0)}, "model.map_free_path.stations must increase"),
        ({"stations": (5.0, 10.0)}, "model.map_free_path.stations must start at 0"),
    ],
)
def test_bad_settings_raise_naming_the_setting(settings, match):
    kwargs = {"stations": (0.0, 10.0), "max_curvature": 0.2, **settings}
    with pytest.raises(ValueError, match=match):
        build_map_free_path(True, 8, 1, decoder_max_curvature=0.3, **kwargs)


def test_disabled_builds_no_module_and_base_curvature_of_the_arc_is_its_curvature():
    assert build_map_free_path(False, 8, 1, (0.0, 10.0), 0.2, 0.3) is None
    curvature, _ = base_curvature(arc_paths((0.05,)))
    assert curvature[0, 10:20].sub(0.05).abs().max() < 1e-4


def test_the_first_reserve_modes_start_turning_left_and_right_the_others_straight():
    module = MapFreePath(16, 1, CurvatureProfile(), reserve_modes=4)
    paths = arc_paths((0.0,))[None]  # [1, 1, P, 2], straight ahead along +x
    stations = goal_frame(paths).stations
    map_free = torch.ones(1, 1, dtype=torch.bool)
    hidden, reserve_hidden = torch.randn(1, 1, 16), torch.randn(1, 1, 16)
    out = module(paths, paths, map_free, stations, hidden, reserve_hidden)[0, 0]  # [5, P, 2]
    ahead = stations[0, 0] > 0
    heading = torch.atan2(*(out[:, -1] - out[:, -2]).flip(-1).unbind(-1))  # final direction
    assert torch.equal(out[0], paths[0, 0])  # the temporal mode: the sample's path
    assert 0.9 < heading[1] < 1.4 and -1.4 < heading[2] < -0.9  # about 65 degrees left / right
    assert (out[1, ahead, 1] >= 0).all() and (out[2, ahead, 1] <= 0).all()
    for mode in (3, 4):
        torch.testing.assert_close(out[mode], paths[0, 0])
