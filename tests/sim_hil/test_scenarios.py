"""Shipped scenes, the TOML format's validation, and the randomised generator."""

import math

import numpy as np
import pytest

from sim_hil.scenarios import ScenarioError, load_scenario, parse_scenario, random_scenario, shipped_names
from sim_hil.world import World
from sim_hil.world.geometry import CIRCLE_WALL_SIDES

PAPER_SCENES = {"corridor", "circle", "passing", "crossing", "random", "crowd"}


def test_all_paper_scenes_ship():
    assert PAPER_SCENES <= set(shipped_names())


@pytest.mark.parametrize("name", sorted(PAPER_SCENES))
def test_shipped_scene_spawns_everything_clear(name):
    sc = load_scenario(name)
    w = World(sc, seed=0)
    r = w.robot_spec.radius
    xy = w.robot_poses[:, :2]
    assert np.all(w.static_distance(xy) > r)
    assert w.static_distance(w.target_pose[None, :2])[0] > w.target_radius
    assert 0.0 <= sc.target.speed <= 0.4
    info = w.step(np.zeros((w.n_robots, 2)))
    assert not info.collided.any()


def test_corridor_is_narrower_than_the_comfort_band():
    w = World(load_scenario("corridor"), seed=0)
    assert 2.0 * w.static_distance(np.array([[6.0, 0.0]]))[0] < 3.0
    assert w.n_robots == 3


def test_circle_is_a_ring_around_a_pillar():
    w = World(load_scenario("circle"), seed=0)
    assert w.static_distance(np.array([[0.0, 0.0]]))[0] == 0.0  # inside the pillar
    # Mid-ring, 1.5 m from both; the round wall is a 64-gon, up to r (1 - cos(pi / 64)) = 6 mm inside the
    # circle.
    chord_error = 5.0 * (1.0 - math.cos(math.pi / CIRCLE_WALL_SIDES))
    assert w.static_distance(np.array([[3.5, 0.0]]))[0] == pytest.approx(
        1.5 - chord_error / 2, abs=chord_error / 2
    )
    assert not w.line_of_sight((3.5, 0.0), (-3.5, 0.0))  # the pillar blocks the far side


def test_crowd_has_ten_or_more_pedestrians_and_three_robots():
    w = World(load_scenario("crowd"), seed=0)
    assert len(w.pedestrian_positions) >= 10 and w.n_robots == 3


def test_local_planner_scenes_have_other_robots_coming():
    for name in ("passing", "crossing", "random"):
        w = World(load_scenario(name), seed=0)
        assert len(w.scripted_robot_positions) >= 2
        assert load_scenario(name).success.kind == "catch"
    a = World(load_scenario("random"), seed=0).scripted_robot_positions
    b = World(load_scenario("random"), seed=1).scripted_robot_positions
    assert not np.allclose(a, b)  # random directions are drawn per episode


def minimal(**over):
    data = {"bounds": [0, 0, 5, 5], "robots": [{"pose": [1, 1, 0]}], "target": {"start": [2, 2, 0]}}
    data.update(over)
    return data


@pytest.mark.parametrize(
    "data, key",
    [
        (minimal(target={"start": [2, 2, 0], "speed": 0.5}), "target.speed"),
        (minimal(shapes=[{"type": "blob"}]), "shapes[0].type"),
        (minimal(shapes=[{"type": "circle", "center": [1, 1]}]), "shapes[0].radius"),
        (minimal(colour="red"), "colour"),
        (minimal(robots=[{"pose": [1, 1]}]), "robots[0].pose"),
        (minimal(pedestrians={"count": 3}), "pedestrians.spawn_regions"),
        (minimal(robot={"v_max": -1.0}), "robot.v_max"),
        (minimal(bounds=[5, 0, 0, 5]), "bounds"),
    ],
)
def test_bad_scenario_is_rejected_naming_the_key(data, key):
    with pytest.raises(ScenarioError if key != "robot.v_max" else ValueError, match=key.replace("[", r"\[")):
        parse_scenario(data)


def test_an_array_of_robot_tables_where_one_table_belongs_is_a_config_error():
    # hypothesis found it: `[[robot]]` for `[[robots]]` made the robot table a list, and a TypeError escaped
    with pytest.raises(ValueError, match=r"\[robot\] must be a table, not list"):
        parse_scenario(minimal(robot=[{"pose": [0.0, 0.0, 0.0]}]))


def test_unknown_name_lists_the_shipped_ones():
    with pytest.raises(ScenarioError, match="corridor"):
        load_scenario("nowhere")


def test_random_scenario_is_reproducible_and_varies_per_seed():
    a, b, c = (
        random_scenario(5, n_robots=3, n_pedestrians=4),
        random_scenario(5, n_robots=3, n_pedestrians=4),
        random_scenario(6, n_robots=3),
    )
    assert np.array_equal(a.static_map().segments, b.static_map().segments)
    assert not np.array_equal(a.static_map().segments, c.static_map().segments)
    assert len(a.robots) == 3 and a.pedestrians.count == 4


def test_random_scenario_respects_the_obstacle_count_and_keeps_spawns_clear():
    for seed in range(10):
        sc = random_scenario(seed, n_robots=3, n_obstacles=(5, 9))
        assert 5 <= len(sc.shapes) - 1 <= 9  # minus the room
        w = World(sc, seed=seed)
        assert np.all(w.static_distance(w.robot_poses[:, :2]) > 0.9)
        assert not w.step(np.zeros((3, 2))).collided.any()
