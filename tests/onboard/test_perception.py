import math

import numpy as np
import pytest

from msgs.geometry import Pose2D
from msgs.messages import LaserScan
from onboard.observation import ObservationSpec
from onboard.perception import MapStack, beams_to_odom, rasterize, scan_to_points

SPEC = ObservationSpec()
World = pytest.importorskip("sim_hil.world").World
load_scenario = pytest.importorskip("sim_hil.scenarios").load_scenario


def test_a_point_lands_in_the_cell_the_spec_documents():
    grid = rasterize(np.array([[0.0, 0.0], [4.49, 2.99], [-1.6, 0.0], [np.nan, np.nan]]), SPEC)
    i0, j0 = int((0.0 - SPEC.x_min) / SPEC.resolution), int((0.0 - SPEC.y_min) / SPEC.resolution)
    assert grid[i0, j0] == 1.0 and grid[39, 39] == 1.0
    assert grid.sum() == 2.0  # the point behind the grid and the NaN row are dropped


def test_the_lidar_mount_offset_is_honoured():
    scan = LaserScan(0.0, 0.0, 1.0, 0.1, 10.0, np.array([1.0], dtype=np.float32))
    mount = Pose2D(0.1, 0.05, math.pi / 2)  # lidar turned left: its beam 0 points along base_link +y
    np.testing.assert_allclose(scan_to_points(scan, mount), [[0.1, 1.05]], atol=1e-12)


def test_batched_rasterising_equals_one_at_a_time():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 5, (2, 3, 50, 2))
    batch = rasterize(pts, SPEC)
    for b in range(2):
        for k in range(3):
            np.testing.assert_array_equal(batch[b, k], rasterize(pts[b, k], SPEC))


def _stack_overlap(grids):
    """Fraction of the newest frame's occupied cells that the oldest frame also occupies."""
    new, old = grids[-1] > 0, grids[0] > 0
    return (new & old).sum() / max(new.sum(), 1)


def test_a_static_wall_stays_put_across_frames_while_the_robot_turns_and_drives():
    world = World(load_scenario("corridor"), seed=3, n_robots=1)
    spec = world.robot_spec
    stack = MapStack(SPEC)
    raw = []  # the same scans, each left in its own robot frame: what the stack must improve on
    compensated, uncompensated = [], []
    for k in range(25):
        pose = world.robot_poses[0]  # ground-truth pose: this test checks the stack, not the odometry
        scan = world.scan(0)
        stack.add(beams_to_odom(scan, spec.lidar.mount, pose))
        raw.append(rasterize(scan_to_points(scan, spec.lidar.mount), SPEC))
        if k >= SPEC.frames:
            compensated.append(_stack_overlap(stack.grids(pose)))
            uncompensated.append(_stack_overlap(np.stack(raw[-SPEC.frames :])))
        world.step(np.array([[0.4, 1.2 if (k // 6) % 2 else -1.2]]))
    assert np.mean(compensated) >= 0.8
    assert np.mean(uncompensated) < 0.5  # without the re-projection the wall smears


def test_a_moving_pedestrian_leaves_a_trail():
    """The hits around a walking pedestrian move, from the oldest frame to the newest, by what it walked: over
    every lone walker near the standing robot for 90 s of crowd, the hits' centroid shifts by the walker's
    true shift to within half a 0.15 m cell at the median and one cell at the 90th percentile (a centroid
    of a few cells of a partly seen body is quantised), and nearly always visibly (> 0.1 m)."""
    world = World(load_scenario("crowd"), seed=0, n_robots=1)
    spec = world.robot_spec
    stack = MapStack(SPEC)
    history, errors, shifts, walkers = [], [], [], set()
    for _ in range(900):
        pose = world.robot_poses[0]
        stack.add(beams_to_odom(world.scan(0), spec.lidar.mount, pose))
        history.append(world.pedestrian_positions.copy())
        if len(history) >= SPEC.frames:
            body = Pose2D(*pose).inverse()
            old, new = body.apply(history[-SPEC.frames]), body.apply(history[-1])
            for p in _lone_walkers(old, new, body.apply(world.target_pose[None, :2])):
                grids = stack.grids(pose)
                c_old, c_new = (
                    _centroid_near(grids[0], 0.5 * (old[p] + new[p])),
                    _centroid_near(grids[-1], 0.5 * (old[p] + new[p])),
                )
                if c_old is None or c_new is None:
                    continue
                shift = c_new - c_old
                shifts.append(np.hypot(*shift))
                errors.append(np.hypot(*(shift - (new[p] - old[p]))))
                walkers.add(p)
        world.step(np.zeros((1, 2)))
    assert len(errors) >= 30 and len(walkers) >= 3, (len(errors), walkers)
    assert np.median(errors) < 0.5 * SPEC.resolution and np.quantile(errors, 0.9) < SPEC.resolution
    assert np.mean(np.array(shifts) > 0.1) >= 0.9


def _lone_walkers(old, new, others):
    """Pedestrians well inside the grid, walking (> 0.2 m in the stack's time span), 1 m from anyone else at
    the start and at the end of it (another body near either end would pull the hits' centroid)."""
    out = []
    for p in range(len(new)):
        d = min(np.delete(np.hypot(*(when - when[p]).T), p).min()
                for when in (np.vstack([new, others]), np.vstack([old, others])))
        inside = (SPEC.x_min + 0.6 < new[p, 0] < SPEC.x_max - 0.6) and (abs(new[p, 1]) < SPEC.y_max - 0.6)
        if inside and d > 1.0 and np.hypot(*(new[p] - old[p])) > 0.2:
            out.append(p)
    return out


def _centroid_near(grid, xy, radius=0.55):
    i = np.arange(SPEC.grid_h) * SPEC.resolution + SPEC.x_min + SPEC.resolution / 2
    j = np.arange(SPEC.grid_w) * SPEC.resolution + SPEC.y_min + SPEC.resolution / 2
    cx, cy = np.meshgrid(i, j, indexing="ij")
    hit = (grid > 0) & (np.hypot(cx - xy[0], cy - xy[1]) <= radius)
    if hit.sum() < 2:
        return None
    return np.array([cx[hit].mean(), cy[hit].mean()])
