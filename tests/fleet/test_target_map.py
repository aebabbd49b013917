"""The target-centred obstacle map: static geometry stays put, moving things leave fading trails."""

import math

import numpy as np

from fleet.target_map import GridSpec, TargetMap, TargetMapConfig
from msgs.geometry import Pose2D

NOBODY = np.zeros((0, 2))


def occupied_xy(tmap, occ, level=0.0):
    return tmap.grid.flat_to_xy(np.flatnonzero(occ.ravel() > level))


def test_a_static_wall_stays_one_wall_in_the_target_frame_while_the_target_walks(scene):
    tmap = TargetMap(TargetMapConfig(trail_time=1.0))
    wall = scene.wall((-5, 1.0), (5, 1.0))
    for k in range(10):
        x = 0.05 * k  # walking along the wall at 0.5 m/s
        tmap.add(0.1 * k, wall, NOBODY, 0.2, np.array([x, 0.0]), 0.3)
    # Rotated: the target heads along -y, so the wall (y = 1) lies behind it at target-frame x = -1.
    occ = tmap.occupancy(Pose2D(0.45, 0.0, -math.pi / 2), 0.9)
    xy = occupied_xy(tmap, occ)
    assert np.abs(xy[:, 0] + 1.0).max() <= 0.1


def test_a_walking_pedestrian_leaves_a_trail_that_fades_after_trail_time(scene):
    tmap = TargetMap(TargetMapConfig(trail_time=0.5))
    for k in range(10):
        ped = scene.wall((2.0, -0.2 + 0.1 * k), (2.0, 0.2 + 0.1 * k), step=0.02)  # walks +y at 1 m/s
        tmap.add(0.1 * k, ped, NOBODY, 0.2, np.zeros(2), 0.3)
    occ = tmap.occupancy(Pose2D(), 0.9)
    ys = occupied_xy(tmap, occ)[:, 1]
    assert ys.max() > 1.0 and ys.min() < 0.3  # now at [0.7, 1.1]; trail back to 0.5 s ago, [0.2, 0.6]
    assert ys.min() > 0.1  # older marks are gone
    newest = occupied_xy(tmap, occ, level=0.99)[:, 1]
    assert newest.min() > 0.6  # full weight only where it is now
    assert not tmap.occupancy(Pose2D(), 1.5).any()


def test_robot_and_target_bodies_are_cleared(scene):
    tmap = TargetMap(TargetMapConfig())
    a = np.linspace(0, 2 * np.pi, 60)
    ring = lambda c, r: c + r * np.stack([np.cos(a), np.sin(a)], 1)  # noqa: E731
    robot, target, box = np.array([1.5, 0.0]), np.zeros(2), np.array([-2.0, 2.0])
    pts = np.concatenate([ring(robot, 0.2), ring(target, 0.3), ring(box, 0.3)])
    tmap.add(0.0, pts, robot[None], 0.2, target, 0.3)
    xy = occupied_xy(tmap, tmap.occupancy(Pose2D(), 0.0))
    assert len(xy) and np.hypot(*(xy - box).T).max() < 0.45


def test_points_off_the_grid_and_non_finite_points_are_ignored():
    tmap = TargetMap(TargetMapConfig(size=4.0, resolution=0.1))
    tmap.add(0.0, np.array([[10.0, 0.0], [np.nan, 1.0], [1.0, 1.0]]), NOBODY, 0.2, np.zeros(2), 0.3)
    occ = tmap.occupancy(Pose2D(), 0.0)
    assert occ.shape == (40, 40) and occ.sum() == 1.0
    np.testing.assert_allclose(occupied_xy(tmap, occ), [[1.05, 1.05]])


def test_grid_index_round_trip():
    grid = GridSpec(120, 0.1)
    xy = np.array([[-5.95, 5.95], [0.05, -0.05], [3.33, 1.21]])
    centres = grid.flat_to_xy(grid.flat_index(xy))
    np.testing.assert_allclose(centres, [[-5.95, 5.95], [0.05, -0.05], [3.35, 1.25]])
    assert (grid.flat_index(np.array([[6.0, 0.0], [-6.01, 0.0]])) == -1).all()
