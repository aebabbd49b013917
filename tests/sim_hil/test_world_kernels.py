"""The world's numba kernels give the numbers of the numpy expressions they stand for, bit for bit."""

import numpy as np

from sim_hil.evaluation import default_workers, run_pool
from sim_hil.scenarios import load_scenario
from sim_hil.world import World
from sim_hil.world.batch import _encoders_kernel, _lidar_noise_kernel
from sim_hil.world.kinematics import drive, integrate_arc, limit_velocity, wheel_speeds
from sim_hil.world.specs import EncoderSpec, LidarSpec, RobotSpec


def test_drive_is_limit_velocity_then_integrate_arc():
    rng = np.random.default_rng(0)
    n = 20000
    # straight (|w| < 1e-6), exactly zero and ordinary turn rates; nan and inf commands
    command = rng.uniform(-1.0, 2.0, (n, 2)) * rng.choice([1.0, 1e-7, 0.0], (n, 2))
    command[rng.random(n) < 0.02, 0] = np.nan
    command[rng.random(n) < 0.02, 1] = np.inf
    command[rng.random(n) < 0.02, 1] = -np.inf
    current = rng.uniform(-1.0, 2.0, (n, 2)) * rng.choice([1.0, 1e-7, 0.0], (n, 2))
    pose = np.column_stack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-4, 4, n)])
    for spec in (RobotSpec(), RobotSpec(a_max=100.0, alpha_max=100.0)):
        limits = (spec.v_max, spec.w_max, spec.a_max, spec.alpha_max, 0.1)
        vel = limit_velocity(command, current, *limits)
        got_vel, got_pose = drive(command, current, pose, *limits)
        np.testing.assert_array_equal(got_vel, vel)
        np.testing.assert_array_equal(got_pose, integrate_arc(pose, vel, 0.1))
    got_vel, got_pose = drive(command[:6].reshape(2, 3, 2), current[:6].reshape(2, 3, 2),
                              pose[:6].reshape(2, 3, 3), *limits)
    assert got_vel.shape == (2, 3, 2) and got_pose.shape == (2, 3, 3)


def test_encoders_kernel_is_the_array_expressions():
    rng = np.random.default_rng(1)
    spec, enc, dt = RobotSpec(), EncoderSpec(slip_std=0.02, noise_std=0.03), 0.1
    vel = rng.uniform(-1.0, 1.0, (4, 3, 2))
    scale = 1.0 + 0.01 * rng.standard_normal((4, 3, 2))
    draws = rng.standard_normal((4, 2, 3, 2))
    positions = rng.uniform(-5.0, 5.0, (4, 3, 2))
    turned = (wheel_speeds(vel, spec.wheel_radius, spec.track_width) * dt / scale
              * (1.0 + enc.slip_std * draws[:, 0]))
    want_positions, want_speeds = positions + turned, turned / dt + enc.noise_std * draws[:, 1]
    speeds = np.empty_like(vel)
    _encoders_kernel(vel, scale, draws, spec.wheel_radius, spec.track_width, dt, enc.slip_std, enc.noise_std,
                     positions, speeds)
    np.testing.assert_array_equal(positions, want_positions)
    np.testing.assert_array_equal(speeds, want_speeds)


def test_lidar_noise_kernel_is_the_array_expressions_at_the_thresholds():
    lidar, f32 = LidarSpec(), np.float32
    rng = np.random.default_rng(2)
    ranges = rng.uniform(0.0, 1.1 * lidar.range_max, (5, 3, 360)).astype(f32)
    ranges[rng.random(ranges.shape) < 0.1] = np.inf
    noise = rng.standard_normal(ranges.shape, dtype=f32)
    uniform = rng.random(ranges.shape, dtype=f32)
    # draws and ranges exactly at, and one float32 step past, each threshold
    uniform.flat[::97] = f32(lidar.dropout_prob)
    uniform.flat[1::97] = np.nextafter(f32(lidar.dropout_prob), f32(1.0))
    for k, at in enumerate((lidar.range_min, lidar.range_max)):
        ranges.flat[2 + k::89] = f32(at)
        noise.flat[2 + k::89] = 0.0
    want = ranges + f32(lidar.noise_std) * noise
    want[(uniform < lidar.dropout_prob) | (want < lidar.range_min) | (want > lidar.range_max)] = np.inf
    got = np.empty_like(ranges)
    _lidar_noise_kernel(ranges, noise, uniform, f32(lidar.noise_std), f32(lidar.dropout_prob),
                        f32(lidar.range_min), f32(lidar.range_max), got)
    np.testing.assert_array_equal(got, want)


def test_sensor_poses_and_body_circles_are_the_compositions():
    b = World(load_scenario("passing"), seed=3).batch
    b.step(np.full((1, b.n_robots, 2), 0.3))
    m = b.robot_spec.lidar.mount
    x, y, th = b.robot_poses[..., 0], b.robot_poses[..., 1], b.robot_poses[..., 2]
    c, s = np.cos(th), np.sin(th)
    want = np.stack([x + c * m.x - s * m.y, y + s * m.x + c * m.y, th + m.theta], axis=-1)
    np.testing.assert_array_equal(b.sensor_poses(), want)
    robots = np.concatenate([b.robot_poses[..., :2], np.full((1, b.n_robots, 1), b.robot_spec.radius)], -1)
    want = np.concatenate([b.pillars, np.concatenate([b.agent_pos, b.agent_radius[..., None]], -1),
                           np.concatenate([b.mover_pos, b.mover_radius[..., None]], -1), robots], axis=1)
    circles, counts, owner = b.body_circles()
    np.testing.assert_array_equal(circles, want)
    assert counts.tolist() == [want.shape[1]]
    assert owner[0, -b.n_robots:].tolist() == list(range(b.n_robots)) and (owner[0, :-b.n_robots] == -1).all()


def test_run_pool_keeps_the_items_order_whatever_it_starts_first():
    items = [-3, 1, -2, 5]
    assert run_pool(abs, items, 2, cost=lambda x: x) == [3, 1, 2, 5]
    assert run_pool(abs, items, 1) == [3, 1, 2, 5]
    assert default_workers() >= 1
