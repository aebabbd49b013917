"""The local-planner evaluation runner and the robot-side sensing it shares with the trainer."""

import dataclasses

import numpy as np

from msgs.messages import LaserScan
from onboard.observation import ObservationSpec
from onboard.perception import MapStack, beams_to_odom
from sim_hil.local_eval import BatchSensing, ClassicalPlanner, run_scene
from sim_hil.scenarios import load_scenario
from sim_hil.world import BatchWorld


class Standstill:
    def act(self, views):
        return np.zeros((len(views.goal), 2))


def open_hall(duration):
    return dataclasses.replace(load_scenario("passing"), scripted_robots=(), duration=duration)


def test_a_robot_that_stands_still_never_catches_the_walking_target():
    result = run_scene(open_hall(5.0), Standstill(), episodes=3, seed=1)
    assert result.successes == 0 and result.collisions == 0 and result.timeouts == 3
    assert result.as_dict()["avg_time_s"] is None


def test_classical_planner_catches_the_target_no_sooner_than_the_speed_gap_allows():
    result = run_scene(open_hall(25.0), ClassicalPlanner(), episodes=2, seed=2)
    assert result.successes == 2 and result.collisions == 0
    # 6 m start gap, caught at 1 m: 5 m closed at most at v_max - v_target = 0.7 - 0.3 m/s
    assert min(result.catch_times) >= 5.0 / 0.4 - 0.2


def test_blind_robots_coming_head_on_hit_a_robot_that_stands_in_their_way():
    sc = dataclasses.replace(load_scenario("passing"), duration=40.0)
    result = run_scene(sc, Standstill(), episodes=2, seed=3)
    assert result.collisions == 2 and result.successes == 0


def test_batch_sensing_builds_the_same_map_stack_as_the_robots_map_stack():
    spec = ObservationSpec()
    world = BatchWorld([open_hall(10.0)], seed=4, n_robots=1)
    sensing = BatchSensing(spec, world.robot_spec, 1, 1)
    sensing.reset_world(0, world.robot_poses[0])
    stack = MapStack(spec)
    lidar = world.robot_spec.lidar
    for k in range(6):
        if k:
            world.step(np.array([[[0.5, 0.4]]]))
        sensing.sense(world)
        scan = LaserScan(float(world.time[0]), lidar.angle_min, lidar.angle_increment, lidar.range_min,
                         lidar.range_max, world.scan_ranges()[0, 0])
        stack.add(beams_to_odom(scan, lidar.mount, sensing.pose[0, 0]))
        sensing.push_goals(world.target_pose[:, None, :2], world.robot_poses)
        views = sensing.views()
        np.testing.assert_array_equal(views.obs["maps"][0, 0], stack.grids(sensing.pose[0, 0]))
    assert views.obs["maps"][0, 0].sum() > 0
    # odometry follows the true motion closely over 0.5 s (noisy encoders, no slip runaway)
    true_rel = world.robot_poses[0, 0, :2] - sensing.anchors[0, 0, :2]
    assert np.linalg.norm(sensing.pose[0, 0, :2] - true_rel) < 0.05
