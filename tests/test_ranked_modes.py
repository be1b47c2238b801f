"""K ranked modes for every actor: near-duplicates merged, fallbacks and the constant-velocity
baseline filling K, every evaluated actor of a trained goal net given K distinct modes."""

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptnet.lit_module import TrajectoryModule
from ptnet.metrics.accumulators import TrajectoryErrorMetrics
from ptnet.metrics.leaderboards import Av2Suite, NuScenesSuite
from ptnet.metrics.trajectory import rank_modes
from ptnet.models.fallback import Fallbacks, acceleration_ladder, fill_to_k, kinematic_modes
from ptnet.models.nets.constant_velocity import ConstantVelocity
from ptnet.models.nets.multipath import MultiPathPrediction
from ptnet.models.prediction import Prediction
from tests.lane_graphs import batch_of, stem_scenario


def prediction_with_finals(finals: torch.Tensor, probabilities: torch.Tensor) -> Prediction:
    """Modes ``[B, M]`` of three steps each ending at ``finals [B, M, 2]``."""
    trajectories = finals[:, :, None].expand(-1, -1, 3, -1).clone()
    mask = probabilities > 0
    log_probs = torch.where(mask, probabilities.log(), -torch.inf)
    return Prediction(trajectories, log_probs, mask)


def test_merging_drops_a_near_duplicate_of_a_more_probable_mode():
    finals = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [3.0, 0.0], [3.4, 0.0]]])
    probabilities = torch.tensor([[0.1, 0.4, 0.3, 0.2]])
    merged = prediction_with_finals(finals, probabilities).merge_near_duplicates(1.0)
    assert merged.mode_mask.tolist() == [[False, True, True, False]]
    torch.testing.assert_close(merged.probabilities(), torch.tensor([[0.0, 4 / 7, 3 / 7, 0.0]]))
    untouched = prediction_with_finals(finals, probabilities).merge_near_duplicates(0.0)
    assert untouched.mode_mask.all()


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 4),
    st.integers(1, 12),
    st.floats(0.1, 5.0),
    st.integers(0, 2**31 - 1),
)
def test_merged_modes_are_apart_keep_the_top_mode_and_sum_to_one(b, m, separation, seed):
    generator = torch.Generator().manual_seed(seed)
    finals = 6.0 * torch.rand(b, m, 2, generator=generator, dtype=torch.float64)
    probabilities = torch.rand(b, m, generator=generator, dtype=torch.float64)
    probabilities[:, 1:] *= torch.rand(b, m - 1, generator=generator) > 0.2  # some invalid
    probabilities = probabilities / probabilities.sum(-1, keepdim=True)
    prediction = prediction_with_finals(finals, probabilities)
    merged = prediction.merge_near_duplicates(separation)
    torch.testing.assert_close(merged.probabilities().sum(-1), torch.ones(b, dtype=torch.float64))
    top = rank_modes(prediction.log_probs, prediction.mode_mask)[:, 0]
    assert torch.equal(rank_modes(merged.log_probs, merged.mode_mask)[:, 0], top)
    for row in range(b):
        kept = finals[row, merged.mode_mask[row]]
        distance = torch.cdist(kept, kept) + torch.eye(len(kept), dtype=kept.dtype) * 1e9
        assert bool((distance >= separation).all())
        # every dropped valid mode lies within the separation of a kept one
        dropped = finals[row, prediction.mode_mask[row] & ~merged.mode_mask[row]]
        if len(dropped):
            assert bool((torch.cdist(dropped, kept).amin(-1) < separation).all())


def test_only_the_leading_candidates_are_merged():
    finals = torch.zeros(1, 5, 2)
    probabilities = torch.tensor([[0.4, 0.3, 0.15, 0.1, 0.05]])
    merged = prediction_with_finals(finals, probabilities).merge_near_duplicates(1.0, candidates=3)
    assert merged.mode_mask.tolist() == [[True, False, False, True, True]]
    torch.testing.assert_close(merged.probabilities()[0, 0], torch.tensor(0.4 / 0.55))


def test_kinematic_modes_give_k_modes_apart_with_the_predictor_first():
    speed = torch.tensor([0.0, 3.0, 12.0])
    for predictor in ("constant_velocity", "stationary"):
        modes = kinematic_modes(predictor, speed, 0.1, 60, modes=6)
        assert modes.trajectories.shape == (3, 6, 60, 2)
        assert modes.speeds.min() >= 0
        order = rank_modes(modes.log_probs, modes.mode_mask)
        assert order[:, 0].tolist() == [0, 0, 0]
        torch.testing.assert_close(modes.probabilities().sum(-1), torch.ones(3))
        start = 0.0 if predictor == "stationary" else speed
        torch.testing.assert_close(modes.trajectories[:, 0, -1, 0], start * 6.0 + 0 * speed)
    ladder = acceleration_ladder("constant_velocity", 5)
    assert ladder == [0.0, 0.5, -0.5, 1.0, -1.0]
    braking = kinematic_modes("constant_velocity", torch.tensor([3.0]), 0.1, 60, modes=3)
    # -0.5 m/s^2 from 3 m/s stops after 6 s at 9 m and stays there
    torch.testing.assert_close(braking.trajectories[0, 2, -1, 0], torch.tensor(9.0))
    moving = kinematic_modes("constant_velocity", torch.tensor([12.0]), 0.1, 60, modes=6)
    assert int(moving.merge_near_duplicates(1.0).mode_mask.sum()) == 6
    standing = kinematic_modes("stationary", torch.tensor([0.0]), 0.1, 60, modes=6)
    assert int(standing.merge_near_duplicates(1.0).mode_mask.sum()) == 6


def test_fallbacks_and_the_constant_velocity_net_fill_k():
    batch = batch_of([stem_scenario(6.0, 0.0), stem_scenario(9.0, 0.0)])
    batch.fallback = torch.tensor([4, 0], dtype=torch.int8)  # the first one stationary
    cv = ConstantVelocity(60, 0.1, modes=6)(batch)
    assert cv.trajectories.shape[:2] == (2, 6)
    net_prediction = Prediction(
        cv.trajectories[:, :2], cv.log_probs[:, :2], cv.mode_mask[:, :2], cv.headings[:, :2]
    )
    filled = Fallbacks(None, 0.1, 60, modes=6)(net_prediction, batch)
    assert filled.mode_mask.sum(-1).tolist() == [6, 2]
    assert filled.goal_index is None
    torch.testing.assert_close(filled.trajectories[0, 0, -1], torch.zeros(2))


def test_suites_take_k_from_the_largest_top_k_and_check_it():
    assert Av2Suite().modes == 6
    assert NuScenesSuite(modes=25).modes == 25
    for bad, match in (
        (dict(modes=5), "modes .* must be a count >= the largest top_k 6"),
        (dict(mode_separation=-1.0), "mode_separation must be >= 0"),
    ):
        try:
            Av2Suite(**bad)
        except ValueError as error:
            assert __import__("re").search(match, str(error)), error
        else:
            raise AssertionError(f"{bad} was accepted")


def test_actors_short_of_k_modes_are_counted():
    metric = TrajectoryErrorMetrics(0.1, 3, Av2Suite())
    finals = torch.arange(12.0).reshape(2, 6, 1).expand(2, 6, 2).clone()
    probabilities = torch.full((2, 6), 1 / 6)
    probabilities[1, 3:] = 0.0
    probabilities[1, :3] = 1 / 3
    prediction = prediction_with_finals(finals, probabilities)
    metric.update(
        prediction.trajectories,
        prediction.log_probs,
        prediction.mode_mask,
        torch.zeros(2, 3, 2),
        torch.zeros(2, 2),
        torch.zeros(2),
    )
    assert float(metric.compute()["modes_below_k6"]) == 0.5


def test_the_module_evaluates_k_merged_modes():
    batch = batch_of([stem_scenario(8.0, 0.0)])
    module = TrajectoryModule(
        ConstantVelocity(60, 0.1, modes=6), None, None, None, 0.1, 60, Av2Suite()
    )
    prediction = module(batch)
    assert int(prediction.mode_mask.sum()) == 6
    module_wide = TrajectoryModule(
        ConstantVelocity(60, 0.1, modes=6),
        None,
        None,
        None,
        0.1,
        60,
        Av2Suite(mode_separation=20.0),
    )
    merged, filled = module_wide.evaluated(module_wide.net(batch), batch)
    assert filled.tolist() == [True]
    assert int(merged.mode_mask.sum()) == 6
    finals = merged.trajectories[0, merged.mode_mask[0], -1]
    distance = torch.cdist(finals, finals) + 1e9 * torch.eye(6)
    assert bool((distance >= 20.0).all())
    torch.testing.assert_close(merged.probabilities().sum(-1), torch.ones(1))


def test_filler_modes_complete_an_actor_short_of_k():
    finals = torch.tensor([[[10.0, 0.0], [10.5, 0.0], [0.0, 0.0], [0.0, 0.0]]])
    probabilities = torch.tensor([[0.6, 0.4, 0.0, 0.0]])
    prediction = prediction_with_finals(finals, probabilities)
    trajectories = torch.zeros(1, 4, 60, 2)
    trajectories[:, :, -1] = prediction.trajectories[:, :, -1]
    prediction = Prediction(trajectories, prediction.log_probs, prediction.mode_mask)
    merged = prediction.merge_near_duplicates(1.0)
    filled, short = fill_to_k(merged, torch.tensor([2.0]), 6, 1.0, 0.1, 60)
    assert short.tolist() == [True]
    assert filled.trajectories.shape[1] == 6
    assert int(filled.mode_mask.sum()) == 6
    order = rank_modes(filled.log_probs, filled.mode_mask)
    assert order[0, 0] == 0  # the net's own mode stays the most probable
    kept = filled.trajectories[0, :, -1]
    assert bool((torch.cdist(kept, kept) + 1e9 * torch.eye(6) >= 1.0).all())
    torch.testing.assert_close(filled.probabilities().sum(-1), torch.ones(1))


def test_padding_to_k_modes_keeps_the_class_and_its_shared_fields():
    anchors = torch.randn(2, 3, 2)
    prediction = MultiPathPrediction(
        torch.randn(4, 2, 3, 2),
        torch.log(torch.full((4, 2), 0.5)),
        torch.ones(4, 2, dtype=torch.bool),
        log_std=torch.zeros(4, 2, 3, 2),
        anchors=anchors,
    )
    padded = prediction.with_modes(6)
    assert type(padded) is MultiPathPrediction and padded.anchors is anchors
    assert padded.trajectories.shape == (4, 6, 3, 2) and padded.log_std.shape == (4, 6, 3, 2)
    assert padded.mode_mask.sum(-1).tolist() == [2] * 4
    assert bool(torch.isinf(padded.log_probs[:, 2:]).all())
    assert prediction.with_modes(2) is prediction
