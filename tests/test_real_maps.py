"""Goal paths and labels on hand-made maps shaped like real ones: wide lanes, rings, straddling
drivers, driveway exits, drivable areas beyond the lanes, broken boundaries."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from ptnet.data.geometry import arc_length, polyline_curvature, resample_polyline
from ptnet.data.goal_paths import MAX_LANES_PER_SEQUENCE, LaneIndex, generate_goal_paths
from ptnet.data.handbuilt import arc, straight, track
from ptnet.data.lane_areas import Areas, lane_polygon
from ptnet.data.path_config import PathConfig
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.labels import LABEL_KINDS, future_off_map
from ptnet.data.scenario import Lane, Scenario, ScenarioError
from ptnet.data.sources.av2.lane_graph import drivable_areas_from_map, lanes_from_map

HISTORY, FUTURE, DT = 20, 60, 0.1
TIMES = DT * np.arange(-HISTORY, FUTURE + 1)
"""Seconds of every step, 0 the current step."""


def _road_lane(lane_id: str, y: float, width: float, length: float = 400.0) -> Lane:
    """A straight lane along +x at ``y`` (m) with boundaries at +/- ``width / 2``."""
    centre = straight((0.0, y), (length, y))
    return Lane(
        lane_id,
        centre,
        width=width,
        left_boundary=centre + [0.0, width / 2],
        right_boundary=centre - [0.0, width / 2],
    )


def _scenario(lanes: list[Lane], positions: np.ndarray, drivable=()) -> Scenario:
    return Scenario(
        "map",
        "log0",
        DT,
        HISTORY,
        {lane.id: lane for lane in lanes},
        [track("car", positions, DT)],
        drivable_areas=tuple(drivable),
    )


def _sample(scenario: Scenario) -> dict[str, np.ndarray]:
    """The one actor's sample arrays (first sample) as numpy."""
    samples = build_samples([scenario], SampleConfig(), HISTORY, FUTURE, DT)
    assert len(samples) == 1
    return {k: v[0].numpy() for k, v in samples.tensors.items() if hasattr(v, "numpy")}


def _labelled_lanes(sample: dict[str, np.ndarray]) -> list[int]:
    """Indices of the labelled map paths (not the map-free one)."""
    return list(np.flatnonzero(sample["goal_match"] & ~sample["goal_is_map_free"]))


def _kind(sample) -> str:
    return LABEL_KINDS[int(sample["label_kind"])]


def test_an_actor_3_5_m_off_the_centreline_of_a_9_m_lane_is_in_it():
    lane = _road_lane("wide", 0.0, 9.0)
    positions = np.stack([50.0 + 10.0 * TIMES, np.full_like(TIMES, -3.5)], -1)
    scenario = _scenario([lane], positions)
    index = LaneIndex(scenario)
    assert [found[0] for found in index.nearby_lanes(positions[HISTORY], 0.0, PathConfig())] == [
        "wide"
    ]
    future = positions[None, HISTORY + 1 :]
    off_map, off_lane = future_off_map(index, future, np.zeros(future.shape[:2], bool), 2.25)
    assert not off_map[0] and not off_lane[0]
    sample = _sample(scenario)
    assert _kind(sample) == "lane" and _labelled_lanes(sample)
    assert sample["fallback"] == 0


def _ring(radius: float = 30.0, width: float = 17.0) -> list[Lane]:
    """A roundabout: four quarter-circle lanelets counter-clockwise around the origin, each the
    successor of the one before, ``width`` wide with boundaries."""
    lanes = []
    for k in range(4):
        angles = (k * np.pi / 2, (k + 1) * np.pi / 2)
        lanes.append(
            Lane(
                f"q{k}",
                arc((0.0, 0.0), radius, *angles),
                successors=(f"q{(k + 1) % 4}",),
                predecessors=(f"q{(k - 1) % 4}",),
                width=width,
                left_boundary=arc((0.0, 0.0), radius - width / 2, *angles),
                right_boundary=arc((0.0, 0.0), radius + width / 2, *angles),
            )
        )
    return lanes


def test_paths_follow_a_17_m_ring_lanelet_and_label_a_driver_away_from_its_centreline():
    radius, speed = 36.0, 8.0  # 6 m outside the 30 m centreline
    angle = 0.3 + speed / radius * TIMES
    positions = radius * np.stack([np.cos(angle), np.sin(angle)], -1)
    scenario = _scenario(_ring(), positions)
    sample = _sample(scenario)
    assert _kind(sample) == "lane"
    assert sample["fallback"] == 0
    assert sample["goal_lane_width"][_labelled_lanes(sample)[0]] == pytest.approx(17.0)
    index = LaneIndex(scenario)
    heading = float(angle[HISTORY] + np.pi / 2)
    starts = index.nearby_lanes(positions[HISTORY], heading, PathConfig())
    assert [found[0] for found in starts] == ["q0"]


def test_lane_sequences_around_a_ring_end_at_the_length_cutoff():
    index = LaneIndex(_scenario(_ring(), np.zeros((len(TIMES), 2))))
    circumference = 2 * np.pi * 30.0
    sequences = index.lane_sequences("q0", 0.0, reach=30.0, length=2.5 * circumference)
    assert len(sequences) == 1
    assert sequences[0][:6] == ("q0", "q1", "q2", "q3", "q0", "q1")
    assert 10 <= len(sequences[0]) <= MAX_LANES_PER_SEQUENCE
    endless = index.lane_sequences("q0", 0.0, reach=30.0, length=1e6)
    assert len(endless[0]) == MAX_LANES_PER_SEQUENCE


def test_a_driver_straddling_two_lanes_gets_both_and_is_labelled_with_the_one_it_takes():
    lanes = [_road_lane("right", 0.0, 4.0), _road_lane("left", 4.0, 4.0)]
    smooth = np.clip(TIMES / 3.0, 0.0, 1.0)
    lateral = 2.0 + 2.0 * smooth**3 * (10.0 + smooth * (-15.0 + 6.0 * smooth))
    positions = np.stack([50.0 + 10.0 * TIMES, lateral], -1)
    scenario = _scenario(lanes, positions)
    starts = LaneIndex(scenario).nearby_lanes(positions[HISTORY], 0.0, PathConfig())
    assert sorted(found[0] for found in starts) == ["left", "right"]
    sample = _sample(scenario)
    lane_goals = sample["goal_mask"] & ~sample["goal_is_map_free"]
    assert lane_goals.sum() == 2 and not sample["goal_is_lane_change"].any()
    assert _kind(sample) == "lane"
    labelled = _labelled_lanes(sample)
    assert len(labelled) == 1
    end = sample["goal_paths"][labelled[0], -1]  # actor frame: +y is left
    assert end[1] > 1.0  # the left lane (the right one ends near -2 m)


def _driveway_positions(speed: float = 4.0) -> np.ndarray:
    """A car leaving a driveway northward at (0, -15) at the current step and turning right
    (radius 8 m) into the eastbound lane at y = 0."""
    straight_part, radius = 7.0, 8.0
    distance = speed * TIMES
    turn = np.clip(distance - straight_part, 0.0, radius * np.pi / 2) / radius
    past = np.maximum(distance - straight_part - radius * np.pi / 2, 0.0)
    in_turn = np.stack(
        [radius - radius * np.cos(turn), -15.0 + straight_part + radius * np.sin(turn)], -1
    )
    straight_in = np.stack(
        [np.zeros_like(distance), -15.0 + np.minimum(distance, straight_part)], -1
    )
    positions = np.where((distance > straight_part)[:, None], in_turn, straight_in)
    return positions + np.stack([past, np.zeros_like(past)], -1)


def test_a_car_leaving_a_driveway_gets_an_entry_path_that_labels_its_turn():
    east = _road_lane("east", 0.0, 3.5)
    west_centre = straight((400.0, 3.5), (0.0, 3.5))
    west = Lane("west", west_centre, width=3.5)  # no boundaries: its area is the offset
    scenario = _scenario([east, west], _driveway_positions())
    index = LaneIndex(scenario)
    assert not index.nearby_lanes(np.array([0.0, -15.0]), np.pi / 2, PathConfig())
    sample = _sample(scenario)
    assert _kind(sample) == "lane"
    assert sample["fallback"] == 0  # not FALLBACK_REASONS' no_lane: the model serves it
    assert len(_labelled_lanes(sample)) >= 1
    samples = build_samples([scenario], SampleConfig(), HISTORY, FUTURE, DT)
    assert samples.summary.paths.entry_paths == 2  # turning right into east, left into west
    assert samples.summary.paths.actors_without_lane == 0


def test_a_future_leaving_every_lane_and_drivable_area_is_off_map():
    lane = _road_lane("road", 0.0, 3.5)
    y = np.where(TIMES > 0, -12.0 * np.clip(TIMES / 4.0, 0, 1) ** 2, 0.0)
    positions = np.stack([50.0 + 8.0 * TIMES, y], -1)  # into an undrawn lot 12 m to the right
    sample = _sample(_scenario([lane], positions))
    assert _kind(sample) == "off_map"
    assert sample["goal_match"][sample["goal_is_map_free"]].all()


def test_a_future_inside_a_drivable_area_beyond_the_lanes_is_off_the_lanes_not_off_the_map():
    lane = _road_lane("road", 0.0, 3.5)
    y = np.where(TIMES > 0, -12.0 * np.clip(TIMES / 4.0, 0, 1) ** 2, 0.0)
    positions = np.stack([50.0 + 8.0 * TIMES, y], -1)
    lot = np.array([[0.0, -2.0], [200.0, -2.0], [200.0, -30.0], [0.0, -30.0]])
    samples = build_samples(
        [_scenario([lane], positions, drivable=[lot])], SampleConfig(), HISTORY, FUTURE, DT
    )
    assert LABEL_KINDS[int(samples.tensors["label_kind"][0])] == "off_lane"
    line = samples.summary.label_line()
    assert "of the 1 whose future stays on the map: 0.0%" in line
    assert "of the 0 whose future stays on the lanes" in line


def test_lane_areas_come_from_the_boundaries_or_the_width():
    wide = _road_lane("wide", 0.0, 9.0)
    bare = Lane("bare", straight((0.0, 0.0), (10.0, 0.0)))
    areas = Areas([lane_polygon(wide, 3.5), lane_polygon(bare, 3.5)])
    points = np.array([[5.0, 4.0], [5.0, 1.5], [5.0, 2.5]])
    np.testing.assert_allclose(
        areas.distances(points, np.arange(2)), [[0.0, 2.25], [0.0, 0.0], [0.0, 0.75]], atol=1e-9
    )


def _points(points) -> list[SimpleNamespace]:
    """av2 ``Point`` stand-ins of ``points`` ``[N, 3]``."""
    return [SimpleNamespace(x=x, y=y, z=z) for x, y, z in np.asarray(points, float)]


def _segment(left, right):
    boundary = lambda points: SimpleNamespace(waypoints=_points(points))  # noqa: E731
    return SimpleNamespace(
        lane_type=SimpleNamespace(value="VEHICLE"),
        successors=[],
        predecessors=[],
        left_neighbor_id=None,
        right_neighbor_id=None,
        is_intersection=False,
        left_lane_boundary=boundary(left),
        right_lane_boundary=boundary(right),
    )


@pytest.mark.parametrize(
    "left", [[[5.0, 2.0, 0.0]], [[0.0, 2.0, 0.0], [10.0, np.nan, 0.0]]], ids=["one", "nan"]
)
def test_a_broken_boundary_is_a_counted_repair(left):
    segments = {1: _segment(left, [[0.0, -2.0, 0.0], [10.0, -2.0, 0.0]])}
    area = SimpleNamespace(area_boundary=_points([[0, 0, 0], [1.0, 0, 0], [np.nan, 1.0, 0]]))
    static_map = SimpleNamespace(
        vector_lane_segments=segments,
        get_lane_segment_centerline=lambda sid: np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]),
        vector_drivable_areas={7: area},
    )
    lanes, repairs = lanes_from_map(static_map, ("VEHICLE",), "map.json")
    assert lanes["1"].left_boundary is None and lanes["1"].right_boundary is None
    assert ("degenerate_boundary", 1) in [(r.kind, r.count) for r in repairs]
    areas, area_repairs = drivable_areas_from_map(static_map, "map.json")
    assert areas == () and [(r.kind, r.count) for r in area_repairs] == [
        ("degenerate_drivable_area", 1)
    ]
    assert "drivable_areas [7]" in area_repairs[0].detail


def test_a_scenario_with_a_broken_boundary_names_it():
    lane = _road_lane("a", 0.0, 3.5)
    broken = Lane(
        "a",
        lane.centerline,
        left_boundary=np.array([[0.0, 1.0]]),
        right_boundary=lane.right_boundary,
    )
    with pytest.raises(ScenarioError, match="lane 'a'.left_boundary"):
        Scenario("s", "log", DT, 0, {"a": broken}, [])
    with pytest.raises(ScenarioError, match="drivable_areas\\[0\\]"):
        Scenario("s", "log", DT, 0, {}, [], drivable_areas=(np.zeros((2, 2)),))


def test_a_lane_with_one_boundary_is_refused():
    lane = _road_lane("a", 0.0, 3.5)
    one_sided = Lane("a", lane.centerline, left_boundary=lane.left_boundary)
    with pytest.raises(ScenarioError, match="lane 'a': has one boundary"):
        Scenario("s", "log", DT, 0, {"a": one_sided}, [])


@pytest.mark.parametrize(
    "field,value", [("entry_reach", -1.0), ("entry_max_heading", 0.0), ("entry_max_heading", 4.0)]
)
def test_bad_entry_settings_name_the_parameter(field, value):
    with pytest.raises(ValueError, match=f"^{field} must be"):
        PathConfig(**{field: value})


def test_entry_paths_can_be_switched_off():
    scenario = _scenario([_road_lane("east", 0.0, 3.5)], _driveway_positions())
    config = SampleConfig(paths=PathConfig(entry_reach=0.0))
    samples = build_samples([scenario], config, HISTORY, FUTURE, DT)
    assert samples.summary.paths.entry_paths == 0
    assert samples.summary.paths.actors_without_lane == 1


def test_a_lane_wider_on_one_side_than_its_mean_width_holds_a_future_in_its_wide_part():
    """A 3.5 m lane whose right boundary widens to 9 m past x = 80 (a turn pocket, a merge):
    its mean width over the actor's reach gives a corridor the future leaves, its area holds
    the future."""
    x = np.arange(0.0, 401.0, 1.0)
    centre = np.stack([x, np.zeros_like(x)], -1)
    flare = np.clip((x - 70.0) / 10.0, 0.0, 1.0) * 7.25  # right edge from -1.75 m to -9 m
    lane = Lane(
        "pocket",
        centre,
        width=5.0,
        left_boundary=centre + [0.0, 1.75],
        right_boundary=np.stack([x, -1.75 - flare], -1),
    )
    y = -6.0 * np.clip((TIMES - 2.0) / 2.0, 0.0, 1.0)  # drifts 6 m right into the wide part
    positions = np.stack([60.0 + 10.0 * TIMES, y], -1)
    sample = _sample(_scenario([lane], positions))
    assert np.abs(y).max() > 0.5 * sample["goal_lane_width"].max() + 0.75  # beyond the corridor
    assert _kind(sample) == "lane" and _labelled_lanes(sample)
    without_area = _sample(
        _scenario([dataclasses.replace(lane, left_boundary=None, right_boundary=None)], positions)
    )
    assert _kind(without_area) == "off_map"  # 3.5 m past the centreline +/- width / 2


EXIT_CHANGES = PathConfig(exit_lane_changes=True)


def _junction_exit_lanes(exit_neighbour: bool = True) -> list[Lane]:
    """An eastbound approach (y = 0, to x = 100), a left-turn connector (radius 15 m, the
    junction) onto a northbound exit lane at x = 115 and, with ``exit_neighbour``, a second
    northbound lane 3.5 m to its right (x = 118.5)."""
    turn = arc((100.0, 15.0), 15.0, -np.pi / 2, 0.0)
    lanes = [
        Lane("in", straight((0.0, 0.0), (100.0, 0.0)), successors=("turn",), width=3.5),
        Lane("turn", turn, ("exit",), ("in",), width=3.5, in_intersection=True),
        Lane(
            "exit",
            straight((115.0, 15.0), (115.0, 300.0)),
            predecessors=("turn",),
            right_neighbours=("exit_right",) if exit_neighbour else (),
            width=3.5,
        ),
    ]
    if exit_neighbour:
        far = straight((118.5, 15.0), (118.5, 300.0))
        lanes.append(Lane("exit_right", far, left_neighbours=("exit",), width=3.5))
    return lanes


def _turn_into_the_far_lane() -> np.ndarray:
    """Positions at TIMES: 8 m/s along the approach, the connector and the exit lane, from
    x = 95 now; past the junction a 20 m quintic shift 3.5 m to the right, into x = 118.5."""
    lanes = {lane.id: lane for lane in _junction_exit_lanes()}
    route = np.concatenate(
        [lanes[k].centerline[i:] for k, i in (("in", 0), ("turn", 1), ("exit", 1))]
    )
    along = 95.0 + 8.0 * TIMES
    positions = resample_polyline(route, along)
    exit_station = arc_length(
        np.concatenate([lanes["in"].centerline, lanes["turn"].centerline[1:]])
    )[-1]
    u = np.clip((along - exit_station) / 20.0, 0.0, 1.0)
    positions[:, 0] += 3.5 * u**3 * (10.0 + u * (-15.0 + 6.0 * u))
    return positions


def test_a_turn_into_the_far_lane_of_a_two_lane_exit_is_labelled_with_the_exit_lane_change():
    """The connector ends in the near lane; the driver turns into the far one. The exit's lane
    change (the connector, then a transition into the neighbour from where the path leaves the
    junction) labels it; without exit lane changes (the default) the future fits no lane path."""
    positions = _turn_into_the_far_lane()
    scenario = _scenario(_junction_exit_lanes(), positions)
    paths, counts = generate_goal_paths(
        LaneIndex(scenario), positions[HISTORY], 0.0, 0.0, 8.0, 6.0, EXIT_CHANGES
    )
    assert counts.exit_change_paths == 1 and counts.lane_change_paths == 1
    change = next(p for p in paths if p.is_lane_change)
    assert change.lane_ids == ("in", "turn", "exit_right")
    assert np.abs(np.diff(change.points, axis=0)).max() < 1.01  # continuous, 1 m apart
    config = SampleConfig(paths=EXIT_CHANGES)
    tensors = build_samples([scenario], config, HISTORY, FUTURE, DT).tensors
    sample = {k: v[0].numpy() for k, v in tensors.items() if hasattr(v, "numpy")}
    assert _kind(sample) == "lane_change"
    labelled = _labelled_lanes(sample)
    assert len(labelled) == 1 and sample["goal_is_lane_change"][labelled[0]]
    end = sample["goal_paths"][labelled[0], -1]  # actor frame: x east, y north
    assert end[0] == pytest.approx(118.5 - 95.0, abs=0.1)
    assert _kind(_sample(scenario)) == "lateral"


def test_an_exit_lane_change_blends_from_the_own_path_that_runs_beside_its_target():
    """The exit lane splits 10 m past the junction into a left turn (listed first) and a lane
    straight on; the exit's lane change into the right-hand neighbour, straight on, follows the
    straight own path through the transition, never left of the exit lane."""
    lanes = {lane.id: lane for lane in _junction_exit_lanes()}
    lanes["exit"] = dataclasses.replace(
        lanes["exit"],
        centerline=straight((115.0, 15.0), (115.0, 25.0)),
        successors=("exit_west", "exit_on"),
    )
    lanes["exit_west"] = Lane("exit_west", arc((105.0, 25.0), 10.0, 0.0, np.pi / 2), (), ("exit",))
    lanes["exit_on"] = Lane("exit_on", straight((115.0, 25.0), (115.0, 300.0)), (), ("exit",))
    positions = _turn_into_the_far_lane()
    scenario = _scenario(list(lanes.values()), positions)
    paths, counts = generate_goal_paths(
        LaneIndex(scenario), positions[HISTORY], 0.0, 0.0, 8.0, 6.0, EXIT_CHANGES
    )
    (change,) = [p for p in paths if p.is_exit_change]
    assert change.lane_ids == ("in", "turn", "exit_right") and counts.exit_change_paths == 1
    past_exit = change.points[:, 1] > 16.0
    assert change.points[past_exit, 0].min() > 115.0 - 1e-6
    assert change.points[-1, 0] == pytest.approx(118.5)
    # a 3.5 m quintic over 32 m peaks at 0.02 1/m; blended from the turn it reached 0.048
    assert np.abs(polyline_curvature(change.points)[past_exit]).max() < 0.025


def test_an_exit_lane_without_a_neighbour_adds_no_lane_change():
    positions = _turn_into_the_far_lane()
    scenario = _scenario(_junction_exit_lanes(exit_neighbour=False), positions)
    paths, counts = generate_goal_paths(
        LaneIndex(scenario), positions[HISTORY], 0.0, 0.0, 8.0, 6.0, EXIT_CHANGES
    )
    assert counts.exit_change_paths == 0 and not any(p.is_lane_change for p in paths)
