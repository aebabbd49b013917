"""Iterative formation on hand-built target-centred maps."""

import math

import numpy as np
import pytest

from fleet.formation import FormationConfig, choose_points
from fleet.potential_field import FieldConfig, PotentialField
from fleet.target_map import TargetMap, TargetMapConfig
from msgs.geometry import Pose2D

CFG = FieldConfig()


def field_and_state(points, moving=True, cfg=CFG):
    """Field of `points` (target frame; the target stands at the origin heading +x)."""
    tmap = TargetMap(TargetMapConfig())
    tmap.add(0.0, points, np.zeros((0, 2)), cfg.robot_radius, np.zeros(2), cfg.target_radius)
    field = PotentialField(tmap.grid, cfg)
    return field, field.evaluate(tmap.occupancy(Pose2D(), 0.0), moving)


def nearest(points, others):
    """(K,) distance from each point to the closest of `others`."""
    return np.min(np.hypot(*(points[:, None, :] - others[None, :, :]).transpose(2, 0, 1)), axis=1)


def test_in_a_corridor_narrower_than_the_band_the_formation_is_a_line_behind_the_target(scene):
    walls = scene.corridor(1.6)
    field, state = field_and_state(walls)
    pts = choose_points(field, state, 4, FormationConfig())
    assert len(pts) == 4
    spread = np.linalg.eigh(np.cov(pts.T))
    major = spread[1][:, -1]
    assert abs(major[0]) > math.cos(math.radians(10))  # the line runs along the corridor
    assert np.ptp(pts[:, 1]) < 0.6 < np.ptp(pts[:, 0])  # narrower across than the robots' separation
    assert (pts[:, 0] < 0.0).all()  # all behind: none beside or ahead of the walking target


def test_in_the_open_the_formation_spreads_around_the_target():
    field, state = field_and_state(np.zeros((0, 2)))
    pts = choose_points(field, state, 4, FormationConfig())
    bearings = np.sort(np.arctan2(pts[:, 1], pts[:, 0]))
    gaps = np.diff(np.concatenate([bearings, bearings[:1] + 2 * math.pi]))
    # Spread out: no two robots within 45 degrees of each other around the target, and all in the band.
    assert gaps.min() > math.radians(45)
    r = np.hypot(*pts.T)
    assert ((r >= CFG.comfort_min) & (r <= CFG.comfort_max)).all()


@pytest.mark.parametrize("n", [1, 2, 5, 12, 30])
def test_goals_keep_clear_of_obstacles_the_target_cone_and_each_other(scene, n):
    rng = np.random.default_rng(n)
    blobs = [scene.wall((x, y), (x + 0.6, y + 0.3)) for x, y in rng.uniform(-4, 4, (8, 2))]
    obstacles = np.concatenate([scene.corridor(3.0)] + [b for b in blobs if np.hypot(*b.mean(axis=0)) > 1.0])
    field, state = field_and_state(obstacles)
    pts = choose_points(field, state, n, FormationConfig())
    assert len(pts) == n
    assert (nearest(pts, obstacles) >= CFG.robot_radius + CFG.safety_margin).all()
    bearing, r = np.arctan2(pts[:, 1], pts[:, 0]), np.hypot(*pts.T)
    assert not ((np.abs(bearing) <= CFG.cone_half_angle) & (r <= CFG.cone_length)).any()
    assert (r >= CFG.inner_radius).all()
    gaps = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
    assert (gaps[np.triu_indices(n, 1)] >= CFG.separation - 1e-9).all()


def test_space_behind_a_wall_is_not_chosen_even_when_cheaper(scene):
    # A closed box around the target, 1.1 m behind it; the open space beyond is out of reach.
    box = np.concatenate([scene.wall((-1.1, -3), (-1.1, 3)), scene.wall((-1.1, 3), (5, 3)),
                          scene.wall((5, 3), (5, -3)), scene.wall((5, -3), (-1.1, -3))])
    field, state = field_and_state(box, moving=False)
    pts = choose_points(field, state, 6, FormationConfig())
    assert (pts[:, 0] > -1.1).all()


def test_the_cone_ahead_is_kept_clear_only_while_the_target_walks():
    still = choose_points(*field_and_state(np.zeros((0, 2)), moving=False), 12, FormationConfig())
    walking = choose_points(*field_and_state(np.zeros((0, 2)), moving=True), 12, FormationConfig())
    in_cone = lambda p: (np.abs(np.arctan2(p[:, 1], p[:, 0])) <= CFG.cone_half_angle)  # noqa: E731
    assert in_cone(still).any()
    assert not in_cone(walking).any()


def test_a_full_band_spills_beyond_it_rather_than_breaking_the_spacing(scene):
    field, state = field_and_state(scene.corridor(1.6))
    pts = choose_points(field, state, 9, FormationConfig())
    assert len(pts) == 9
    assert np.hypot(*pts.T).max() > CFG.comfort_max
    gaps = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
    assert gaps[np.triu_indices(9, 1)].min() >= CFG.separation - 1e-9


def test_last_plans_points_are_kept_when_they_still_fit():
    field, state = field_and_state(np.zeros((0, 2)))
    # A formation chosen with different weights: without hysteresis this field would pick other points.
    previous = np.array([[-1.5, 0.5], [0.0, -1.2], [-0.5, 1.5]])
    pts = choose_points(field, state, 3, FormationConfig(hold_weight=1.0, hold_radius=0.5), previous)
    fresh = choose_points(field, state, 3, FormationConfig(hold_weight=0.0))
    assert nearest(previous, pts).max() <= 0.15
    assert nearest(previous, fresh).max() > 0.15


def test_a_room_cut_off_from_the_target_is_reachable_from_a_robot_standing_in_it(scene):
    # A closed wall 0.9 m behind the target (in the map, a robot in the doorway closes it just as well).
    # Without robots the band behind it is out of reach; with a robot standing there, it is its own space.
    tmap = TargetMap(TargetMapConfig())
    tmap.add(0.0, scene.wall((-0.9, -6.0), (-0.9, 6.0)), np.zeros((0, 2)), CFG.robot_radius, np.zeros(2),
             CFG.target_radius)
    field = PotentialField(tmap.grid, CFG)
    occ = tmap.occupancy(Pose2D(), 0.0)
    xy = field.grid.flat_to_xy(field.band_idx)
    alone = field.evaluate(occ, moving=True)
    with_robot = field.evaluate(occ, moving=True, robots=np.array([[-2.0, 0.5]]))
    assert not alone.band_admissible[xy[:, 0] < -0.9].any()
    assert with_robot.band_admissible[xy[:, 0] < -0.9].sum() > 100
    assert (with_robot.band_admissible[xy[:, 0] > -0.9] == alone.band_admissible[xy[:, 0] > -0.9]).all()
