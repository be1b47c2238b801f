"""Lane widths from the maps, the per-goal-path lane width and the label corridor they set."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from ptnet.data.batch import Batch
from ptnet.data.goal_paths import actor_reach
from ptnet.data.handbuilt import straight, track
from ptnet.data.path_config import PathConfig
from ptnet.data.samples.builder import SampleBuilder, build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.labels import (
    LABEL_KINDS,
    label_goals,
    lane_change_end_reach,
    lane_corridor,
)
from ptnet.data.scenario import Lane, Scenario, ScenarioError
from ptnet.data.sources.synthetic import SyntheticTownConfig, generate_scenarios

HISTORY, FUTURE, DT, SPEED = 20, 60, 0.1, 10.0
START = 50.0
"""The actor is at x = 50 m at the current step, driving along +x at SPEED."""


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 + u * (-15.0 + 6.0 * u))


def _scenario(lanes: list[Lane], lateral=lambda t: np.zeros_like(t)) -> Scenario:
    """One actor along +x through ``lanes``, at lateral position ``lateral(time)`` (m, + left;
    time 0 the current step)."""
    times = DT * np.arange(-HISTORY, FUTURE + 1)
    positions = np.stack([START + SPEED * times, lateral(times)], -1)
    return Scenario(
        "road",
        "log0",
        DT,
        HISTORY,
        {lane.id: lane for lane in lanes},
        [track("car", positions, DT)],
    )


def _build(scenario: Scenario, config: SampleConfig | None = None):
    builder = SampleBuilder(config or SampleConfig(), HISTORY, FUTURE, DT)
    arrays, _ = builder.build(scenario)
    return arrays, builder.summary


def _widths(arrays) -> dict[str, list[float]]:
    """The first actor's goal lane widths by goal kind (lane, lane_change, map_free, padding)."""
    out: dict[str, list[float]] = {}
    for j, width in enumerate(arrays["goal_lane_width"][0]):
        if not arrays["goal_mask"][0, j]:
            kind = "padding"
        elif arrays["goal_is_map_free"][0, j]:
            kind = "map_free"
        else:
            kind = "lane_change" if arrays["goal_is_lane_change"][0, j] else "lane"
        out.setdefault(kind, []).append(float(width))
    return out


# --- the contract ---------------------------------------------------------------------------


@pytest.mark.parametrize("width", [0.0, -3.5, float("nan"), float("inf")])
def test_a_lane_width_that_is_not_positive_and_finite_names_the_lane(width):
    with pytest.raises(ScenarioError, match=r"lane 'a'\.width: must be a positive number"):
        _scenario([Lane("a", straight((0, 0), (300, 0)), width=width)])


def test_a_lane_width_may_be_unknown():
    lane = Lane("a", straight((0, 0), (300, 0)))
    assert lane.width is None
    assert _scenario([lane]).lanes["a"].width is None


@pytest.mark.parametrize("key, value", [("match_allowance", -0.1), ("default_lane_width", 0.0)])
def test_bad_width_settings_name_the_key(key, value):
    with pytest.raises(ValueError, match=f"^{key} must be"):
        SampleConfig(**{key: value})


# --- the town -------------------------------------------------------------------------------


def test_every_town_lane_is_lane_width_wide():
    config = SyntheticTownConfig(num_logs=1, vehicles_per_log=4, log_duration=9.0, towns=1)
    for width in (3.5, 3.0):
        (scenario, *_) = generate_scenarios(replace(config, lane_width=width), seed=0)
        assert {lane.width for lane in scenario.lanes.values()} == {width}


def test_the_town_exported_as_av2_reads_back_3_5_m_wide(tmp_path):
    pytest.importorskip("av2.datasets.motion_forecasting.scenario_serialization")
    from ptnet.data.sources.av2.motion import Av2MotionSource
    from ptnet.data.sources.synthetic.export_av2 import export_town
    from tests.test_export_av2 import SMALL_TOWN

    export_town(tmp_path, 1, seed=3, config=SMALL_TOWN, val=0.0, test=0.0)
    source = Av2MotionSource(tmp_path, splits={"train": "train", "val": "train", "test": "train"})
    (record,) = source.records()
    (scenario,) = source.load(record)
    widths = np.array([lane.width for lane in scenario.lanes.values()])
    assert len(widths) > 20
    assert np.median(widths) == pytest.approx(3.5, abs=0.001)  # rounded to the millimetre
    # the boundaries are offset along vertex normals: on a 6 m turn the inner one's chords sag
    # 1.5 cm inside the offset circle at 1 m spacing
    np.testing.assert_allclose(widths, 3.5, atol=0.02)


# --- goal_lane_width --------------------------------------------------------------------------


def test_a_lane_path_carries_its_lanes_width_and_the_map_free_path_the_default():
    arrays, summary = _build(_scenario([Lane("a", straight((0, 0), (400, 0)), width=5.0)]))
    assert _widths(arrays) == {"lane": [5.0], "map_free": [3.5], "padding": [3.5] * 8}
    assert arrays["goal_lane_width"].shape == arrays["goal_mask"].shape
    assert summary.paths_without_lane_width == 0


def test_a_path_over_two_lanes_weighs_them_by_their_length_within_reach():
    lanes = [
        Lane("a", straight((0, 0), (60, 0)), successors=("b",), width=3.0),
        Lane("b", straight((60, 0), (400, 0)), predecessors=("a",), width=5.0),
    ]
    arrays, _ = _build(_scenario(lanes))
    reach = actor_reach(SPEED, FUTURE * DT, PathConfig())  # 106 m: 10 m on a, 96 m on b
    assert reach == pytest.approx(106.0, abs=0.1)
    (width,) = _widths(arrays)["lane"]
    assert width == pytest.approx((10.0 * 3.0 + (reach - 10.0) * 5.0) / reach, abs=0.01)


def test_a_lane_change_path_carries_the_width_of_the_lane_it_enters():
    lanes = [
        Lane("right", straight((0, 0), (400, 0)), left_neighbours=("left",), width=3.0),
        Lane("left", straight((0, 4.0), (400, 4.0)), right_neighbours=("right",), width=4.5),
    ]
    widths = _widths(_build(_scenario(lanes))[0])
    assert widths["lane"] == [3.0] and widths["lane_change"] == [4.5]


def test_lanes_without_a_width_fall_back_to_the_default_and_are_counted():
    lanes = [
        Lane("a", straight((0, 0), (60, 0)), successors=("b",), width=3.0),
        Lane("b", straight((60, 0), (400, 0)), predecessors=("a",)),
    ]
    config = SampleConfig(default_lane_width=4.0)
    arrays, summary = _build(_scenario(lanes), config)
    (width,) = _widths(arrays)["lane"]
    assert width == pytest.approx((10.0 * 3.0 + 96.0 * 4.0) / 106.0, abs=0.01)
    assert _widths(arrays)["map_free"] == [4.0]
    assert summary.paths_without_lane_width == 1
    assert "lane of unknown width within reach (default_lane_width stands in for it): 1 of 1" in (
        "\n".join(summary.lines())
    )


def test_batches_hold_goal_lane_width_in_float32_trimmed_with_the_goals():
    scenarios = [
        _scenario([Lane("a", straight((0, 0), (400, 0)), width=width)]) for width in (3.0, 6.0)
    ]
    samples = build_samples(scenarios, SampleConfig(), HISTORY, FUTURE, DT)
    batch = Batch.from_tensors(samples.tensors, slice(None)).trim_goals()
    assert batch.goal_lane_width.dtype == torch.float32
    assert batch.goal_lane_width.shape == batch.goal_mask.shape == (2, 2)
    assert batch.goal_lane_width.tolist() == [[3.0, 3.5], [6.0, 3.5]]  # lane path, map-free


# --- the label corridor -----------------------------------------------------------------------


def test_the_corridor_is_half_the_lane_width_plus_the_allowance():
    config = SampleConfig()
    np.testing.assert_allclose(lane_corridor(np.array([3.5, 5.0, 3.0]), config), [2.5, 3.25, 2.25])
    assert lane_corridor(np.array([3.5]), SampleConfig(match_allowance=0.0)) == 1.75


@pytest.mark.parametrize("width, kind", [(5.0, "lane"), (3.5, "lateral")])
def test_a_future_2_8_m_off_the_centreline_keeps_a_5_m_lane_but_not_a_3_5_m_one(width, kind):
    steps = 60
    cross = np.zeros((1, 1, steps))
    cross[0, 0, -10:] = -2.8
    match, label_kind = label_goals(
        cross,
        np.zeros((1, 1, steps)),
        np.ones((1, 1), bool),
        np.zeros((1, 1), bool),
        np.full((1, 1), width),
        np.zeros(1, bool),  # on the map
        np.zeros(1, bool),  # and on the lanes
        SampleConfig(),
        10,
    )
    assert LABEL_KINDS[label_kind[0]] == kind
    assert match[0, 0] == (kind == "lane")


def one_path_label(
    cross, heading_error, lane_change: bool, width: float, entry: bool = False
) -> str:
    """The label kind of one actor with one real lane path (a lane-change path with
    ``lane_change``, an entry path with ``entry``) ``width`` metres wide, the future ``cross`` /
    ``heading_error`` ``[T]`` from it, on the map and the lanes."""
    _, label_kind = label_goals(
        np.asarray(cross, float)[None, None],
        np.asarray(heading_error, float)[None, None],
        np.ones((1, 1), bool),
        np.full((1, 1), lane_change),
        np.full((1, 1), width),
        np.zeros(1, bool),
        np.zeros(1, bool),
        SampleConfig(),
        10,
        entry=np.full((1, 1), entry),
    )
    return LABEL_KINDS[label_kind[0]]


def test_the_lane_change_end_reach_grows_with_lanes_wider_than_4_5_m():
    reach = lane_change_end_reach(np.array([3.0, 3.5, 4.5, 6.0, 9.0, 17.0]), SampleConfig())
    np.testing.assert_allclose(reach, [1.5, 1.5, 1.5, 2.25, 3.75, 7.75])


@pytest.mark.parametrize("width, kind", [(6.0, "lane_change"), (4.5, "lateral"), (3.5, "lateral")])
def test_a_lane_change_that_ends_2_m_off_the_centre_ends_on_a_6_m_lane_only(width, kind):
    """A driver who ends a lane change straddling into the target lane, 2 m from its
    centreline: inside a 6 m lane by 1 m, on the edge of a 4.5 m one."""
    cross = np.linspace(-4.0, -2.0, 60)
    assert one_path_label(cross, np.zeros(60), True, width) == kind


@pytest.mark.parametrize("lane_change, kind", [(True, "lane_change"), (False, "heading")])
def test_a_lane_change_into_a_lane_at_an_angle_counts_the_heading_where_it_ends(lane_change, kind):
    """The target lane of a merge runs 0.7 rad off the actor's heading where the lane change
    starts and along it over the last second: a lane-change path fits, a path of the actor's
    own lanes with that heading does not."""
    heading_error = np.concatenate([np.full(30, 0.7), np.linspace(0.7, 0.1, 20), np.full(10, 0.1)])
    cross = np.concatenate([np.linspace(-1.5, 0.0, 50), np.zeros(10)])
    assert one_path_label(cross, heading_error, lane_change, 3.5) == kind
    turned_away = heading_error[::-1]  # along the lane at the start, 0.7 rad off at the end
    assert one_path_label(cross, turned_away, True, 3.5) == "heading"


@pytest.mark.parametrize("entry, kind", [(True, "lane"), (False, "lateral")])
def test_an_entry_path_is_judged_by_where_the_future_ends(entry, kind):
    """An actor without a start lane that keeps to the next lane for a while and ends on the
    lane its entry path enters, 3.5 m from it midway: an entry path fits (a lane label), a path
    of its own lanes would not."""
    cross = np.concatenate([np.linspace(0.0, 3.5, 25), np.linspace(3.5, 0.5, 25), np.full(10, 0.5)])
    heading_error = np.concatenate([np.full(40, 0.3), np.full(20, 0.1)])
    assert one_path_label(cross, heading_error, False, 3.5, entry=entry) == kind
    assert one_path_label(cross + 1.5, heading_error, False, 3.5, entry=True) == "lateral"


@pytest.mark.parametrize("width, kind", [(5.0, "lane"), (3.5, "lateral"), (None, "lateral")])
def test_a_driver_drifting_2_8_m_right_is_labelled_by_the_lanes_width(width, kind):
    lane = Lane("a", straight((0, 0), (400, 0)), width=width)
    arrays, summary = _build(_scenario([lane], lambda t: -2.8 * _smoothstep(t / 3.0)))
    assert LABEL_KINDS[arrays["label_kind"][0]] == kind
    assert summary.label_kinds[kind] == 1
    labelled_lane = (arrays["goal_match"][0] & ~arrays["goal_is_map_free"][0]).any()
    assert labelled_lane == (kind == "lane")


@pytest.mark.parametrize(("width", "found"), [(5.6, True), (3.5, False), (None, False)])
def test_an_actor_inside_a_wide_lane_but_beyond_the_search_radius_gets_its_lane(width, found):
    """2.1 m off the centreline: within half of a 5.6 m lane, beyond the 2 m search radius of a
    3.5 m one or of a lane of unknown width."""
    lane = Lane("a", straight((0, 0), (400, 0)), width=width)
    arrays, _ = _build(_scenario([lane], lateral=lambda t: np.full_like(t, 2.1)))
    lane_paths = arrays["goal_mask"] & ~arrays["goal_is_map_free"]
    assert bool(lane_paths.any()) == found
