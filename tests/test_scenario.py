import numpy as np
import pytest

from ptnet.data.handbuilt import t_junction_lanes, track
from ptnet.data.scenario import Lane, Scenario, ScenarioError, TrafficControl
from tests.lane_graphs import t_junction_scenario


def rebuild(scenario: Scenario, **changes) -> Scenario:
    fields = dict(
        id=scenario.id,
        log_id=scenario.log_id,
        dt=scenario.dt,
        current_index=scenario.current_index,
        lanes=scenario.lanes,
        tracks=scenario.tracks,
        traffic_controls=scenario.traffic_controls,
    )
    return Scenario(**(fields | changes))


def test_valid_scenario_builds():
    scenario = t_junction_scenario()
    assert scenario.num_steps == 81


def test_nan_position_names_the_track_and_field():
    scenario = t_junction_scenario()
    car = scenario.tracks[0]
    position = car.position.copy()
    position[5, 1] = np.nan
    broken = track("car", position, 0.1)
    with pytest.raises(ScenarioError, match=r"scenario 't-junction': track 'car'\.position"):
        rebuild(scenario, tracks=[broken])


def test_infinite_heading_is_rejected():
    car = t_junction_scenario().tracks[0]
    heading = car.heading.copy()
    heading[0] = np.inf
    broken = type(car)(car.id, car.type, car.position, heading, car.velocity, car.valid)
    with pytest.raises(ScenarioError, match=r"track 'car'\.heading: 1 non-finite"):
        rebuild(t_junction_scenario(), tracks=[broken])


def test_mismatched_lengths_are_rejected():
    car = t_junction_scenario().tracks[0]
    broken = type(car)(car.id, car.type, car.position[:-1], car.heading, car.velocity, car.valid)
    with pytest.raises(ScenarioError, match=r"track 'car'\.position: expected shape \[81, 2\]"):
        rebuild(t_junction_scenario(), tracks=[broken])


def test_unknown_successor_is_rejected():
    lanes = t_junction_lanes()
    lanes["west"] = Lane("west", lanes["west"].centerline, successors=("nowhere",))
    with pytest.raises(ScenarioError, match=r"lane 'west'\.successors: unknown lane id"):
        rebuild(t_junction_scenario(), lanes=lanes)


def test_degenerate_centerline_is_rejected():
    lanes = t_junction_lanes()
    lanes["east"] = Lane("east", np.array([[3.0, 4.0], [3.0, 4.0], [3.0, 4.0]]))
    with pytest.raises(ScenarioError, match=r"lane 'east'\.centerline: degenerate"):
        rebuild(t_junction_scenario(), lanes=lanes)


def test_traffic_control_on_unknown_lane_is_rejected():
    control = TrafficControl("stop_sign", np.zeros(2), "ghost")
    with pytest.raises(ScenarioError, match=r"traffic_controls\[0\]\.lane_id"):
        rebuild(t_junction_scenario(), traffic_controls=[control])


def test_current_index_outside_the_grid_is_rejected():
    with pytest.raises(ScenarioError, match="current_index"):
        rebuild(t_junction_scenario(), current_index=81)


def test_bad_dt_is_rejected():
    with pytest.raises(ScenarioError, match="dt"):
        rebuild(t_junction_scenario(), dt=0.0)


def _with_boundaries(lane: Lane, left: np.ndarray, right: np.ndarray) -> Lane:
    return Lane(lane.id, lane.centerline, left_boundary=left, right_boundary=right)


@pytest.mark.parametrize(
    ("broken", "named"),
    [
        ("centerline_nan", r"lane 'east'\.centerline: 1 non-finite"),
        ("boundary_repeated", r"lane 'east'\.left_boundary: degenerate"),
        ("boundary_inf", r"lane 'east'\.right_boundary: 1 non-finite"),
        ("area_two_points", r"drivable_areas\[1\]: non-finite, or fewer than 3"),
        ("velocity_nan", r"track 'car'\.velocity: 1 non-finite"),
    ],
)
def test_one_broken_number_among_sound_ones_is_found_and_named(broken, named):
    """The scenario's numbers are tested at once; one bad value among them is still named."""
    scenario = t_junction_scenario()
    lanes = dict(scenario.lanes)
    east = lanes["east"].centerline
    left, right = east + [0.0, 1.75], east - [0.0, 1.75]
    lanes["east"] = _with_boundaries(lanes["east"], left, right)
    square = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]])
    areas = [square, square + 10.0]
    tracks = list(scenario.tracks)
    assert rebuild(scenario, lanes=lanes, drivable_areas=tuple(areas)).lanes["east"] is not None
    if broken == "centerline_nan":
        centerline = east.copy()
        centerline[1, 0] = np.nan
        lanes["east"] = Lane("east", centerline)
    elif broken == "boundary_repeated":
        lanes["east"] = _with_boundaries(lanes["east"], np.repeat(left[:1], 3, axis=0), right)
    elif broken == "boundary_inf":
        bad = right.copy()
        bad[-1, 1] = np.inf
        lanes["east"] = _with_boundaries(lanes["east"], left, bad)
    elif broken == "area_two_points":
        areas[1] = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 0.0]])
    else:
        car = tracks[0]
        velocity = car.velocity.copy()
        velocity[3, 0] = np.nan
        tracks[0] = type(car)(car.id, car.type, car.position, car.heading, velocity, car.valid)
    with pytest.raises(ScenarioError, match=named):
        rebuild(scenario, lanes=lanes, drivable_areas=tuple(areas), tracks=tracks)
