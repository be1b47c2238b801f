import numpy as np
import pytest

from ptnet.data.geometry import project_onto_polylines, to_frame
from ptnet.data.goal_paths import LaneIndex, generate_goal_paths
from ptnet.data.handbuilt import t_junction_lanes
from ptnet.data.path_config import PathConfig
from ptnet.data.scenario import Scenario

CONFIG = PathConfig()


def paths_at(position, heading, speed=8.0):
    scenario = Scenario("s", "log", 0.1, 0, t_junction_lanes(), [])
    return generate_goal_paths(
        LaneIndex(scenario), np.asarray(position, float), heading, heading, speed, 6.0, CONFIG
    )


def test_t_junction_gives_left_right_and_map_free_paths():
    paths, counts = paths_at((0.3, -40.0), np.pi / 2)
    assert len(paths) == 3
    assert [p.lane_ids for p in paths[:2]] == [("stem", "left", "west"), ("stem", "right", "east")]
    assert paths[-1].is_map_free and not paths[0].is_map_free
    assert counts.map_paths == 2 and counts.actors_without_lane == 0
    left_end = to_frame(paths[0].points[-1], np.array([0.3, -40.0]), np.pi / 2)
    right_end = to_frame(paths[1].points[-1], np.array([0.3, -40.0]), np.pi / 2)
    assert left_end[1] > 100 and right_end[1] < -100  # left turns left, right turns right


def test_paths_start_behind_the_actor_and_have_fixed_spacing_and_length():
    paths, _ = paths_at((0.0, -40.0), np.pi / 2)
    for path in paths:
        assert path.points.shape == (CONFIG.num_points, 2)
        steps = np.linalg.norm(np.diff(path.points, axis=0), axis=1)
        assert steps.max() <= CONFIG.spacing + 1e-6
        assert steps.min() > 0.5 * CONFIG.spacing
        local = to_frame(path.points[0], np.array([0.0, -40.0]), np.pi / 2)
        assert local[0] == pytest.approx(-CONFIG.behind, abs=0.05)


def test_lone_actor_far_from_lanes_gets_only_the_map_free_path():
    paths, counts = paths_at((50.0, -50.0), 0.3)
    assert len(paths) == 1 and paths[0].is_map_free
    assert counts.actors_without_lane == 1
    direction = paths[0].points[-1] - paths[0].points[0]
    assert np.arctan2(direction[1], direction[0]) == pytest.approx(0.3)


def test_lane_against_the_actor_heading_is_not_a_start_lane():
    paths, counts = paths_at((0.0, -40.0), -np.pi / 2)
    assert len(paths) == 1 and counts.actors_without_lane == 1


def test_lanes_beyond_the_search_radius_are_ignored():
    near, _ = paths_at((1.9, -40.0), np.pi / 2)
    far, _ = paths_at((2.1, -40.0), np.pi / 2)
    assert len(near) == 3 and len(far) == 1


def test_the_cap_on_paths_counts_what_it_drops():
    scenario = Scenario("s", "log", 0.1, 0, t_junction_lanes(), [])
    config = PathConfig(max_paths=2)
    paths, counts = generate_goal_paths(
        LaneIndex(scenario), np.array([0.0, -40.0]), np.pi / 2, np.pi / 2, 8.0, 6.0, config
    )
    assert len(paths) == 2 and paths[-1].is_map_free
    assert counts.capped_paths == 1


@pytest.mark.parametrize("field,value", [("spacing", 0.0), ("max_paths", 0), ("length", -1.0)])
def test_bad_path_config_names_the_parameter(field, value):
    with pytest.raises(ValueError, match=f"^{field} must be"):
        PathConfig(**{field: value})


def test_a_projection_onto_the_first_points_ignores_the_rest_of_the_polyline():
    # A U-turn (0,0) -> (10,0) -> (10,10) -> (0,10); (5, 8) is 2 m below its return leg.
    u_turn = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]] * 2)
    point = np.array([[[5.0, 8.0]]] * 2)
    along, cross, heading = project_onto_polylines(point, u_turn, np.array([4, 2]))
    # whole: 25 m along, on the return leg's left (it heads -x); cut to its first leg: 5 m
    # along it, 8 m to its left
    np.testing.assert_allclose(along[:, 0], [25.0, 5.0])
    np.testing.assert_allclose(cross[:, 0], [2.0, 8.0])
    np.testing.assert_allclose(heading[:, 0], [np.pi, 0.0])
    for row, count in enumerate((4, 2)):  # bit for bit what the cut polyline gives
        cut = project_onto_polylines(point[row], u_turn[row, :count])
        for value, expected in zip((along, cross, heading), cut, strict=True):
            np.testing.assert_array_equal(value[row], expected)
