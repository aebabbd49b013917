"""The world as a whole: collisions at the right step, determinism, sensors, crowd safety."""

import math
import tomllib

import numpy as np
import pytest

from msgs.geometry import Pose2D
from sim_hil.scenarios import load_scenario, parse_scenario
from sim_hil.scenarios.loader import SHIPPED
from sim_hil.world import KINDS, BatchWorld, EncoderSpec, LidarSpec, RobotSpec, World
from sim_hil.world.world import WALL_WIDTH

QUIET_LIDAR = LidarSpec(noise_std=0.0, dropout_prob=0.0)
EXACT = RobotSpec(lidar=QUIET_LIDAR, encoders=EncoderSpec(noise_std=0.0, slip_std=0.0, radius_error_std=0.0))


def scene(**extra):
    data = {
        "bounds": [-10, -10, 10, 10],
        "shapes": [{"type": "segment", "points": [[2.0, -5.0], [2.0, 5.0]]}],
        "robots": [{"pose": [0.0, 0.0, 0.0]}],
        "target": {"start": [-6.0, 6.0, 0.0], "speed": 0.0},
    }
    data.update(extra)
    return parse_scenario(data)


def test_robot_driven_into_a_wall_collides_at_the_hand_computed_step():
    # a_max = 1 m/s^2, dt = 0.1: v = 0.1, 0.2, ... 0.7 m/s then 0.7; x after k steps = 0.28 + 0.07 (k - 7).
    # The body (r = 0.2) touches the wall at x = 2 once x > 1.8: x_28 = 1.75, x_29 = 1.82, so step 29.
    w = World(scene(), seed=0, robot_spec=EXACT)
    first = None
    for k in range(1, 40):
        info = w.step([[0.7, 0.0]])
        if info.collided[0] and first is None:
            first = k
            assert info.collision_kinds == [(0, "obstacle")]
            assert w.robot_poses[0, 0] == pytest.approx(1.75, abs=1e-9)  # put back where the step began
            assert w.robot_velocities[0, 0] == 0.0
    assert first == 29


def test_collisions_with_pedestrian_robot_and_target_have_their_kind():
    robots = [
        {"pose": [0.0, 0.0, 0.0]},
        {"pose": [0.0, 3.0, 0.0]},
        {"pose": [0.0, 6.0, 0.0]},
        {"pose": [2.0, 6.0, math.pi]},
    ]
    peds = {"count": 1, "spawn_regions": [[1.0, -0.05, 1.01, 0.05]], "speed": [0.0, 0.0], "radius": 0.25}
    sc = scene(shapes=[], robots=robots, pedestrians=peds, target={"start": [1.0, 3.0, 0.0], "speed": 0.0})
    w = World(sc, seed=0, robot_spec=EXACT)
    seen = set()
    for _ in range(30):
        seen |= set(w.step(np.tile([0.5, 0.0], (4, 1))).collision_kinds)
    assert seen == {(0, "pedestrian"), (1, "target"), (2, "robot"), (3, "robot")}


def test_scripted_robot_coming_head_on_is_a_robot_collision():
    sc = scene(shapes=[], scripted_robots=[{"start": [4.0, 0.0], "waypoints": [[-4.0, 0.0]], "speed": 0.5}])
    w = World(sc, seed=0, robot_spec=EXACT)
    kinds = [w.step([[0.0, 0.0]]).collision_kinds for _ in range(90)]
    first = next(k for k, c in enumerate(kinds, 1) if c)
    # The robot stands still; the mover comes 0.05 m per step from 4 m: contact once 4 - 0.05 k < 0.4.
    assert kinds[first - 1] == [(0, "robot")]
    assert first * 0.05 > 3.6 - 1e-9 and (first - 1) * 0.05 <= 3.6 + 1e-9


def lone_pedestrian(start, goal, speed):
    """The plain scene without its wall and one pedestrian (r = 0.25), placed exactly at `start`, walking to
    `goal`."""
    peds = {
        "count": 1,
        "spawn_regions": [[start[0] - 0.01, start[1] - 0.01, start[0] + 0.01, start[1] + 0.01]],
        "goal_regions": [[goal[0] - 0.01, goal[1] - 0.01, goal[0] + 0.01, goal[1] + 0.01]],
        "speed": [speed, speed],
        "radius": 0.25,
    }
    w = World(scene(shapes=[], pedestrians=peds), seed=0, robot_spec=EXACT)
    w.batch.agent_pos[0, 1] = start
    w.batch.agent_goal[0, 1] = goal
    return w


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.5])
def test_pedestrian_sent_straight_at_a_standing_robot_goes_around_it(speed):
    # Dead ahead, goal right behind the robot: the symmetric case where social force alone stalls in front.
    w = lone_pedestrian((-3.0, 0.0), (3.0, 0.0), speed)
    gaps = []
    for _ in range(200):
        assert w.step([[0.0, 0.0]]).collision_kinds == []
        gaps.append(np.hypot(*w.pedestrian_positions[0]) - 0.2 - 0.25)
    assert min(gaps) >= 0.0
    if speed <= 1.0:  # at walking pace people pass a machine with room to spare (robot_clearance)
        assert min(gaps) >= 0.05
    np.testing.assert_allclose(w.pedestrian_positions[0], [3.0, 0.0], atol=0.3)  # it got past, to its goal
    np.testing.assert_array_equal(w.robot_poses, [[0.0, 0.0, 0.0]])


def test_robot_driven_into_a_standing_pedestrian_collides_at_the_hand_computed_step():
    # As with the wall: x_k = 0.28 + 0.07 (k - 7). The bodies (0.2 + 0.25) touch once x > 2.45 - 0.45 = 2.0:
    # x_31 = 1.96, x_32 = 2.03, so step 32; the pedestrian stands (speed 0) and is not pushed away first.
    w = lone_pedestrian((2.45, 0.0), (2.45, 0.0), 0.0)
    first = None
    for k in range(1, 40):
        info = w.step([[0.7, 0.0]])
        if info.collided[0] and first is None:
            first = k
            assert info.collision_kinds == [(0, "pedestrian")]
            assert w.robot_poses[0, 0] == pytest.approx(1.96, abs=1e-9)  # put back where the step began
    assert first == 32
    np.testing.assert_array_equal(w.pedestrian_positions[0], [2.45, 0.0])


def test_robot_catching_up_with_a_slow_pedestrian_is_the_one_that_collides():
    # The pedestrian walks away at 0.2 m/s; the robot follows at 0.7 m/s. The contact is reported at the step
    # whose drive ends inside the pedestrian where it stood, and the pedestrian never steps into the robot.
    w = lone_pedestrian((1.5, 0.0), (9.0, 0.0), 0.2)
    first = None
    for k in range(1, 60):
        before = w.pedestrian_positions[0]
        pose = w.robot_poses[0]
        info = w.step([[0.7, 0.0]])
        driven = pose[:2] + 0.1 * w.robot_velocities[0, 0] * np.array([math.cos(pose[2]), math.sin(pose[2])])
        if info.collided[0]:
            first = first or k
            assert info.collision_kinds == [(0, "pedestrian")]
            np.testing.assert_array_equal(w.robot_poses[0], pose)
        else:
            assert np.hypot(*(driven - before)) >= 0.45  # a clear drive ends clear of where the person stood
        assert np.hypot(*(w.pedestrian_positions[0] - w.robot_poses[0, :2])) >= 0.45
    assert first is not None and first * 0.1 < 4.0  # 1.05 m of lead closed at 0.5 m/s: within ~3 s


def test_nobody_in_the_crowd_walks_into_robots_standing_or_turning_in_place():
    w = World(load_scenario("crowd"), seed=2)
    r = w.robot_spec.radius
    for _ in range(300):
        assert w.step([[0.0, 0.0], [0.0, 1.0], [0.0, -1.0]]).collision_kinds == []
        pos = np.vstack([w.pedestrian_positions, w.target_pose[None, :2]])
        rad = np.append(w.pedestrian_radius, w.target_radius)
        gap = np.linalg.norm(pos[:, None] - w.robot_poses[None, :, :2], axis=-1) - rad[:, None] - r
        assert gap.min() >= 0.0


def run_episode(name, seed, steps=80, n_robots=3):
    w = World(load_scenario(name), seed=seed, n_robots=n_robots)
    rng = np.random.default_rng(123)
    out = []
    for _ in range(steps):
        cmd = np.column_stack([rng.uniform(0, 0.7, n_robots), rng.uniform(-1.5, 1.5, n_robots)])
        info = w.step(cmd)
        ws = w.wheel_state(1)
        out.append(
            (
                w.robot_poses,
                w.target_pose,
                w.pedestrian_positions,
                w.scan_ranges().copy(),
                info.kinds,
                np.array([ws.left_position, ws.right_position, ws.left_velocity, ws.right_velocity]),
            )
        )
    return out


def test_same_seed_gives_the_same_episode_bit_for_bit():
    a, b = run_episode("crowd", 3), run_episode("crowd", 3)
    for row_a, row_b in zip(a, b, strict=True):
        for x, y in zip(row_a, row_b, strict=True):
            assert np.array_equal(x, y)
    c = run_episode("crowd", 4)
    assert not np.array_equal(a[-1][2], c[-1][2])  # another seed, another crowd


def test_reading_sensors_does_not_change_the_world():
    sc = load_scenario("crowd")
    w1, w2 = World(sc, seed=5), World(sc, seed=5)
    for _ in range(40):
        w1.step(np.tile([0.3, 0.2], (3, 1)))
        w2.step(np.tile([0.3, 0.2], (3, 1)))
        w1.scan(0)
    assert np.array_equal(w1.pedestrian_positions, w2.pedestrian_positions)
    assert np.array_equal(w1.robot_poses, w2.robot_poses)


def test_batch_world_steps_each_world_like_a_single_world():
    sc = load_scenario("crossing")
    single = World(sc, seed=9)
    batch = BatchWorld([sc, load_scenario("crowd")], seed=9, n_robots=1)
    for k in range(50):
        cmd = np.array([[0.6, 0.3 * math.sin(k / 5)]])
        single.step(cmd)
        batch.step(np.stack([cmd, cmd]))
    np.testing.assert_allclose(batch.robot_poses[0], single.robot_poses, atol=1e-9)
    np.testing.assert_allclose(batch.target_pose[0], single.target_pose, atol=1e-9)
    assert batch.scan_ranges().shape == (2, 1, 360)


def test_lidar_reads_a_wall_and_the_target_at_their_distance_from_the_mount():
    sc = scene(target={"start": [0.0, -1.5, 0.0], "speed": 0.0})
    w = World(sc, seed=0, robot_spec=EXACT)
    scan = w.scan(0)
    mount_x = EXACT.lidar.mount.x
    angles = scan.angles()
    ahead = int(np.argmin(np.abs(angles)))
    right = int(np.argmin(np.abs(angles + math.pi / 2)))
    assert scan.ranges[ahead] == pytest.approx(2.0 - mount_x, abs=1e-3)
    # The target (r = 0.25) at (0, -1.5); the beam straight down from the mount at x = 0.05 enters its circle
    # at y = -1.5 + sqrt(r^2 - 0.05^2); the nearest return anywhere is the centre distance minus r.
    assert scan.ranges[right] == pytest.approx(1.5 - math.sqrt(0.25**2 - mount_x**2), abs=1e-3)
    assert float(np.min(scan.ranges[right - 5 : right + 6])) == pytest.approx(
        math.hypot(1.5, mount_x) - 0.25, abs=1e-3
    )
    assert scan.frame_id == "laser" and scan.stamp == w.time and len(scan.ranges) == 360


def test_behind_a_wall_each_lidar_sees_its_own_wall_square_to_its_line_to_the_target():
    # robot 0 at the origin, robot 1 at (-1.5, -1.5) facing +x; the target (r = 0.25) at (0, -1.5): robot 0
    # sees it straight to its right, robot 1 straight ahead. Each lidar's wall touches the target's near side,
    # square to that lidar's line to the target's centre, WALL_WIDTH wide.
    robots = [{"pose": [0.0, 0.0, 0.0]}, {"pose": [-1.5, -1.5, 0.0]}]
    sc = scene(target={"start": [0.0, -1.5, 0.0], "speed": 0.0}, robots=robots)
    w = World(sc, seed=0, robot_spec=EXACT)
    seen, walled = w.scan_ranges().copy(), w.scan_ranges_target_behind_wall()
    angles = w.scan(0).angles()
    target = np.array([0.0, -1.5])
    for i, sensor in enumerate(w.batch.sensor_poses()[0]):
        changed = np.flatnonzero(walled[i] != seen[i])
        a = sensor[2] + angles[changed]
        hits = sensor[:2] + walled[i, changed, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
        away = (target - sensor[:2]) / np.hypot(*(target - sensor[:2]))
        depth = (hits - sensor[:2]) @ away  # along the line to the target: the wall's plane
        across = (hits - sensor[:2]) @ np.array([-away[1], away[0]])
        assert np.allclose(depth, np.hypot(*(target - sensor[:2])) - 0.25, atol=1e-3), i
        assert np.all(np.abs(across) <= WALL_WIDTH / 2 + 1e-3), i
        assert np.abs(across).max() >= WALL_WIDTH / 2 - 0.05, i  # the wall's whole width, no wider
        assert np.all(walled[i, changed] < seen[i, changed]), i  # nothing seen through it
    right, ahead = int(np.argmin(np.abs(angles + math.pi / 2))), int(np.argmin(np.abs(angles)))
    d = math.hypot(1.5, 0.05)  # robot 0's mount (x = 0.05) to the target; its beam down hits the wall aslant
    assert walled[0, right] == pytest.approx((d - 0.25) * d / 1.5, abs=1e-3)
    assert walled[1, ahead] == pytest.approx(1.5 - 0.05 - 0.25, abs=1e-3)
    np.testing.assert_array_equal(w.scan(0, walled).ranges, walled[0])
    np.testing.assert_array_equal(w.scan_ranges(), seen)  # the world itself is unchanged


def test_lidar_noise_and_dropouts_follow_the_spec():
    spec = RobotSpec(lidar=LidarSpec(noise_std=0.02, dropout_prob=0.1))
    sc = scene(shapes=[{"type": "circle", "center": [0.0, 0.0], "radius": 3.0, "wall": True}])
    w = World(sc, seed=1, robot_spec=spec)
    r = w.scan_ranges()[0]
    assert 0.05 < np.isinf(r).mean() < 0.15
    truth = World(sc, seed=1, robot_spec=EXACT).scan_ranges()[0]
    err = (r - truth)[np.isfinite(r)]
    assert 0.015 < err.std() < 0.025 and abs(err.mean()) < 0.005


def test_sector_lidar_does_not_see_behind():
    spec = RobotSpec(lidar=LidarSpec(fov=math.pi / 2, beams=91, noise_std=0.0, dropout_prob=0.0))
    sc = scene(shapes=[{"type": "segment", "points": [[-2.0, -5.0], [-2.0, 5.0]]}])
    scan = World(sc, seed=0, robot_spec=spec).scan(0)
    assert scan.angle_min == pytest.approx(-math.pi / 4) and scan.angle_max == pytest.approx(math.pi / 4)
    assert np.all(np.isinf(scan.ranges))


def odometry(world, steps, cmd):
    """Dead reckoning from the wheel encoders with the nominal radius and track."""
    spec = world.robot_spec
    x, y, th = world.robot_poses[0]
    last = world.wheel_state(0)
    for _ in range(steps):
        world.step([cmd])
        ws = world.wheel_state(0)
        dl = (ws.left_position - last.left_position) * spec.wheel_radius
        dr = (ws.right_position - last.right_position) * spec.wheel_radius
        last = ws
        ds, dth = 0.5 * (dl + dr), (dr - dl) / spec.track_width
        x, y, th = x + ds * math.cos(th + 0.5 * dth), y + ds * math.sin(th + 0.5 * dth), th + dth
    return np.array([x, y]), world.robot_poses[0, :2]


def test_ideal_encoders_reproduce_the_true_path_and_noisy_ones_drift():
    sc = scene(shapes=[])
    est, truth = odometry(World(sc, seed=0, robot_spec=EXACT), 100, [0.5, 0.3])
    assert np.linalg.norm(est - truth) < 1e-3  # exact arcs vs midpoint odometry: sub-mm
    est, truth = odometry(World(sc, seed=0), 100, [0.5, 0.3])
    drift = np.linalg.norm(est - truth)
    assert 1e-3 < drift < 0.5  # a few cm over ~5 m: drifts, as a real robot's does


def test_wheels_of_a_robot_held_at_a_wall_count_no_drive_that_did_not_happen():
    # Driving on into the wall at x = 2 for 4 s: put back every step it collides, and its ideal encoders
    # must say so, or odometry would run away from a robot that stands still.
    w = World(scene(), seed=0, robot_spec=EXACT)
    est, truth = odometry(w, 70, [0.7, 0.0])
    assert truth[0] < 1.8 + 1e-9  # it did reach the wall
    assert np.linalg.norm(est - truth) < 1e-3


def test_pedestrians_and_target_never_overlap_each_other_or_walls():
    w = World(load_scenario("crowd"), seed=2)
    for _ in range(200):
        w.step(np.zeros((3, 2)))
        pos = np.vstack([w.pedestrian_positions, w.target_pose[None, :2]])
        rad = np.append(w.pedestrian_radius, w.target_radius)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(len(pos)) * 1e9
        assert np.all(d >= rad[:, None] + rad[None] - 1e-6)
        assert np.all(w.static_distance(pos) >= rad - 1e-6)
        assert np.linalg.norm(w.target_velocity) <= 0.4 + 1e-9


def test_pedestrians_walk_and_the_target_follows_its_route():
    w = World(load_scenario("passing"), seed=0)
    start_peds = w.robot_poses.copy()
    for _ in range(100):
        w.step(np.zeros((1, 2)))
    assert w.target_pose[0] > 6.0 + 0.25 * 10.0  # walked forward at ~0.3 m/s for 10 s
    assert abs(w.target_pose[2]) < 0.3  # facing +x, along its route
    assert np.array_equal(w.robot_poses, start_peds)  # zero command: the robot stays put


def test_line_of_sight_is_blocked_by_walls_and_pedestrians():
    peds = {"count": 1, "spawn_regions": [[-3.01, -0.01, -3.0, 0.0]], "speed": [0.0, 0.0]}
    w = World(scene(pedestrians=peds), seed=0)
    assert not w.line_of_sight((0.0, 0.0), (4.0, 0.0))  # the wall at x = 2
    assert not w.line_of_sight((0.0, 0.0), (-6.0, 0.0))  # the pedestrian at x = -3
    assert w.line_of_sight((0.0, 0.0), (1.0, 3.0))


def test_extra_robots_spawn_clear_of_walls_target_and_each_other():
    for name in ("passing", "corridor", "circle"):
        w = World(load_scenario(name), seed=0, n_robots=4)
        xy = w.robot_poses[:, :2]
        r = w.robot_spec.radius
        assert np.all(w.static_distance(xy) > r)
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(4) * 1e9
        assert d.min() > 2 * r
        assert np.all(np.linalg.norm(xy - w.target_pose[:2], axis=1) > r + w.target_radius)


def test_kinds_order_is_the_documented_one():
    assert KINDS == ("obstacle", "pedestrian", "robot", "target")
    assert isinstance(EXACT.lidar.mount, Pose2D)


def with_crowd(name, count):
    """A shipped scene with `count` pedestrians walking all over its hall as well."""
    data = tomllib.loads((SHIPPED / f"{name}.toml").read_text())
    x0, y0, x1, y1 = data["bounds"]
    data["pedestrians"] = {"count": count, "spawn_regions": [[x0 + 1, y0 + 0.5, x1 - 1, y1 - 0.5]]}
    return parse_scenario(data, name)


@pytest.mark.parametrize("name", ["crossing", "passing", "random"])
def test_target_pedestrians_and_scripted_robots_never_overlap(name):
    w = World(with_crowd(name, 10), seed=4, n_robots=1)
    start = w.scripted_robot_positions
    travelled = np.zeros(len(start))
    for _ in range(int(round(w.scenario.duration / w.dt))):
        before = w.scripted_robot_positions
        w.step(np.zeros((1, 2)))
        movers, mover_r = w.batch.scripted_robots(0)
        travelled += np.linalg.norm(movers - before, axis=1)
        pos = np.vstack([w.pedestrian_positions, w.target_pose[None, :2], movers])
        rad = np.concatenate([w.pedestrian_radius, [w.target_radius], mover_r])
        gap = np.linalg.norm(pos[:, None] - pos[None], axis=-1) - rad[:, None] - rad[None]
        assert np.all(gap + np.eye(len(pos)) * 1e9 >= -1e-6)
        assert np.all(w.static_distance(pos) >= rad - 1e-6)
    assert np.all(travelled > 5.0)  # they yield, but they get on with their routes


def test_scripted_robot_goes_around_a_standing_target_keeping_clear():
    sc = scene(
        shapes=[],
        target={"start": [0.0, 0.0, 0.0], "speed": 0.0},
        scripted_robots=[{"start": [-3.0, 0.0], "waypoints": [[3.0, 0.0]], "speed": 0.5}],
    )
    w = World(sc, seed=0, robot_spec=EXACT)
    gaps = []
    for _ in range(300):
        w.step([[0.0, 0.0]])
        gaps.append(np.hypot(*(w.scripted_robot_positions[0] - w.target_pose[:2])) - 0.2 - 0.25)
    assert min(gaps) >= 0.25 - 1e-9  # MoverParams.clearance: a cautious operator keeps a person's distance
    np.testing.assert_allclose(w.scripted_robot_positions[0], [3.0, 0.0], atol=1e-9)


def test_scripted_robots_meeting_head_on_keep_right_and_both_arrive():
    sc = scene(
        shapes=[],
        scripted_robots=[
            {"start": [-4.0, 0.0], "waypoints": [[4.0, 0.0]], "speed": 0.5},
            {"start": [4.0, 0.0], "waypoints": [[-4.0, 0.0]], "speed": 0.5},
        ],
    )
    w = World(sc, seed=0, robot_spec=EXACT)
    ys = []
    for _ in range(300):
        w.step([[0.0, 0.0]])
        m = w.scripted_robot_positions
        assert np.hypot(*(m[0] - m[1])) > 0.4  # never touch
        ys.append(m[:, 1])
    ys = np.array(ys)
    assert ys[:, 0].min() < -0.05 and ys[:, 0].max() <= 1e-9  # heading +x, its right is -y
    assert ys[:, 1].max() > 0.05 and ys[:, 1].min() >= -1e-9  # heading -x, its right is +y
    np.testing.assert_allclose(w.scripted_robot_positions, [[4.0, 0.0], [-4.0, 0.0]], atol=1e-9)


def test_scripted_robot_waits_for_a_pedestrian_crossing_its_path_and_drives_on():
    # The pedestrian walks from (0, -3) to (0, 3) at 1 m/s across the mover's straight line y = 0.
    peds = {
        "count": 1,
        "spawn_regions": [[-0.01, -3.01, 0.01, -2.99]],
        "goal_regions": [[-0.01, 2.99, 0.01, 3.01]],
        "speed": [1.0, 1.0],
    }
    sc = scene(
        shapes=[],
        pedestrians=peds,
        scripted_robots=[{"start": [-1.6, 0.0], "waypoints": [[4.0, 0.0]], "speed": 0.5}],
    )
    w = World(sc, seed=0, robot_spec=EXACT)
    speeds, gaps = [], []
    for _ in range(150):
        before = w.scripted_robot_positions[0]
        w.step([[0.0, 0.0]])
        m = w.scripted_robot_positions[0]
        speeds.append(np.hypot(*(m - before)) / w.dt)
        gaps.append(np.hypot(*(m - w.pedestrian_positions[0])) - 0.2 - 0.25)
    assert min(speeds) < 0.25  # it slowed down for the pedestrian
    assert min(gaps) > 0.0
    assert w.scripted_robot_positions[0, 0] > 3.0
