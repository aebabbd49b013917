"""Metrics on hand-built trajectories against hand-computed values."""

import math

import numpy as np
import pytest

from msgs.geometry import Pose2D
from sim_hil.metrics import (
    average_obstacle_distance,
    catch_outcome,
    collision_counts,
    episode_metrics,
    follow_success,
    following_mask,
    following_score,
    longest_lost_time,
    obstacle_clearance,
)
from sim_hil.scenarios import load_scenario
from sim_hil.world import LidarSpec, RobotSpec, Segment, StaticMap, World
from sim_hil.world.recording import Recorder

LIDAR = LidarSpec(mount=Pose2D(0.0, 0.0, 0.0))
EMPTY = StaticMap.from_shapes([])


def still(pose, steps):
    return np.tile(np.asarray(pose, dtype=float), (steps, 1, 1))


def test_target_in_view_at_a_comfortable_distance_scores_100():
    mask = following_mask(still([[0.0, 0.0, 0.0]], 4), np.tile([2.0, 0.0], (4, 1)), EMPTY, LIDAR)
    assert following_score(mask).team == 100.0


def test_fully_occluded_target_scores_0():
    wall = StaticMap.from_shapes([Segment((1.0, -5.0), (1.0, 5.0))])
    mask = following_mask(still([[0.0, 0.0, 0.0]], 4), np.tile([2.0, 0.0], (4, 1)), wall, LIDAR)
    assert following_score(mask).team == 0.0


def test_score_counts_steps_inside_the_band():
    # 5 steps at 2.0 m (in), 3 at 4.0 m (too far), 2 at 0.3 m (too close): 5 / 10 -> 50.
    dist = [2.0] * 5 + [4.0] * 3 + [0.3] * 2
    target = np.column_stack([dist, np.zeros(10)])
    mask = following_mask(still([[0.0, 0.0, 0.0]], 10), target, EMPTY, LIDAR)
    assert following_score(mask).team == 50.0


def test_team_follows_when_any_robot_does_and_per_robot_scores_are_separate():
    mask = np.zeros((10, 2), dtype=bool)
    mask[0:5, 0] = True
    mask[3:8, 1] = True
    s = following_score(mask)
    assert s.team == 80.0
    np.testing.assert_array_equal(s.per_robot, [50.0, 50.0])
    assert s.per_robot_mean == 50.0


def test_sector_lidar_does_not_follow_a_target_behind_it():
    front = LidarSpec(fov=math.radians(90), mount=Pose2D(0.0, 0.0, 0.0))
    target = np.array([[2.0, 0.0], [-2.0, 0.0], [0.0, 2.0], [1.5, 1.4]])  # ahead, behind, left, 43 deg left
    mask = following_mask(still([[0.0, 0.0, 0.0]], 4), target, EMPTY, front)
    np.testing.assert_array_equal(mask[:, 0], [True, False, False, True])


def test_pedestrian_and_other_robot_bodies_occlude():
    robots = still([[0.0, 0.0, 0.0], [1.0, 0.05, 0.0]], 1)  # robot 1 stands on robot 0's line of sight
    target = np.array([[2.0, 0.0]])
    assert following_mask(robots, target, EMPTY, LIDAR).tolist() == [[True, True]]
    assert following_mask(robots, target, EMPTY, LIDAR, robot_radius=0.2).tolist() == [[False, True]]
    peds = np.array([[[1.5, -0.5]]])
    assert following_mask(robots, target, EMPTY, LIDAR, peds, 0.6).tolist() == [[False, False]]


def test_lidar_range_limits_following():
    short = LidarSpec(range_max=1.5, mount=Pose2D(0.0, 0.0, 0.0))
    mask = following_mask(still([[0.0, 0.0, 0.0]], 2), np.array([[1.0, 0.0], [2.0, 0.0]]), EMPTY, short)
    np.testing.assert_array_equal(mask[:, 0], [True, False])


def test_obstacle_clearance_takes_the_nearer_of_walls_and_pedestrians():
    wall = StaticMap.from_shapes([Segment((2.0, -5.0), (2.0, 5.0))])
    robots = np.array([[[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]])
    peds = np.array([[[0.0, -1.0]], [[0.0, -1.0]]])
    c = obstacle_clearance(robots, wall, peds, 0.25, robot_radius=0.2)
    # Step 0: wall 2.0, pedestrian 1 - 0.25 = 0.75. Step 1: wall 1.0, pedestrian sqrt(2) - 0.25 = 1.164.
    np.testing.assert_allclose(c[:, 0], [0.75 - 0.2, 1.0 - 0.2])
    assert average_obstacle_distance(c).mean == pytest.approx(0.675)


def test_collision_events_count_rising_edges_by_kind():
    c = np.zeros((5, 2, 4), dtype=bool)
    c[1:3, 0, 0] = True  # robot 0 held against a wall for two steps: one event
    c[4, 0, 0] = True  # and again later: a second
    c[0, 1, 1] = True  # robot 1 touches a pedestrian at the first step
    counts = collision_counts(c)
    assert counts == {
        "obstacle": 2,
        "pedestrian": 1,
        "robot": 0,
        "target": 0,
        "total": 3,
        "robots_collided": 2,
    }


def test_catch_succeeds_at_the_first_step_within_reach_unless_it_collided_first():
    robots = np.column_stack([[-3.0, -2.0, -1.5, -0.9, -0.5], np.zeros(5), np.zeros(5)])[:, None, :]
    target = np.zeros((5, 2))
    times = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    none = np.zeros((5, 1, 4), dtype=bool)
    assert catch_outcome(robots, target, none, times, 1.0) == (True, 0.4)
    bumped = none.copy()
    bumped[2, 0, 1] = True
    assert catch_outcome(robots, target, bumped, times, 1.0) == (False, 0.4)
    ok, t = catch_outcome(robots, target, none, times, 0.2)
    assert not ok and math.isnan(t)


def test_follow_success_tolerates_short_losses_only():
    team = np.array([True, True, False, False, False, True])
    none = np.zeros((6, 3, 4), dtype=bool)
    assert longest_lost_time(team, 1.0) == 3.0
    assert follow_success(team, none, 1.0, max_lost_time=3.0)
    assert not follow_success(team, none, 1.0, max_lost_time=2.0)
    hit = none.copy()
    hit[5, 2, 3] = True
    assert not follow_success(team, hit, 1.0, max_lost_time=3.0)


def test_episode_metrics_on_a_recorded_world_episode():
    w = World(load_scenario("corridor"), seed=0)
    rec = Recorder()
    for _ in range(30):
        rec.add(w, w.step(np.zeros((3, 2))))
    m = episode_metrics(rec.record(), w.static_map, RobotSpec(), "follow")
    # The robots stand still in the open hall while the target walks away from (-2, 0) at 0.35 m/s: robot 0
    # (1.7 m behind) keeps it in the band for all 3 s; robot 2 (2.5 m behind) drops out past 3.0 m mid-way.
    assert m["following_score"] == 100.0 and m["following_score_per_robot"][0] == 100.0
    assert 20.0 < m["following_score_per_robot"][2] < 80.0
    assert m["average_distance"] > 0.0 and m["collisions"]["total"] == 0
    assert m["time"] == pytest.approx(3.0)
