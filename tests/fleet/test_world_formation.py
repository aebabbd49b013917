"""The formation core against the simulated world: scans from its lidars, targets from its ground truth.

Robots here drive to their goals with a plain proportional controller (the learned policy is not under test),
and each reports the target as measured (truth plus noise) while it has line of sight, else as OCCLUDED.
"""

import math

import numpy as np
import pytest

from fleet.core import FleetCore
from fleet.potential_field import FieldConfig
from msgs.geometry import Pose2D, wrap_angle
from msgs.messages import RobotMode, RobotReport, TargetEstimate, TargetStatus

sim_world = pytest.importorskip("sim_hil.world")
scenarios = pytest.importorskip("sim_hil.scenarios")

FIELD = FieldConfig()
MEASURE_STD = 0.05


class Fleet:
    """The world, the robots' reports, the coordinator core and the robots' simple drive to their goals."""

    def __init__(self, scenario, seed=0, occluded=()):
        self.w = sim_world.World(scenario, seed=seed)
        self.core = FleetCore()
        self.rng = np.random.default_rng(seed)
        self.occluded = set(occluded)  # robots that never see the target
        self.last_seen = {}
        self.goals = None
        self.plan = None

    def reports(self):
        w, t = self.w, self.w.time
        ranges = w.scan_ranges()
        lidar = w.robot_spec.lidar
        angles = lidar.angle_min + lidar.angle_increment * np.arange(ranges.shape[1])
        tx, ty, _ = w.target_pose
        tv = w.target_velocity
        out = []
        for i, pose in enumerate(w.robot_poses):
            ok = np.isfinite(ranges[i])
            laser = np.stack([ranges[i][ok] * np.cos(angles[ok]), ranges[i][ok] * np.sin(angles[ok])], axis=1)
            points = Pose2D.from_array(pose).compose(lidar.mount).apply(laser)
            sees = i not in self.occluded and w.line_of_sight(pose[:2], np.array([tx, ty]))
            if sees:
                z = np.array([tx, ty, *tv]) + self.rng.normal(0.0, [MEASURE_STD] * 4)
                self.last_seen[i] = (t, z)
                target = TargetEstimate(t, *z, np.diag([MEASURE_STD**2] * 4),
                                        TargetStatus.TRACKING)
            elif i in self.last_seen:
                t0, z = self.last_seen[i]  # the robot's own coasting prediction, straight on
                z = z + np.array([z[2], z[3], 0.0, 0.0]) * (t - t0)
                target = TargetEstimate(t, *z, np.eye(4) * 0.5, TargetStatus.OCCLUDED)
            else:
                target = None
            out.append(RobotReport(f"r{i}", t, Pose2D.from_array(pose), 0.0, 0.0, RobotMode.FOLLOW_PLAN,
                                   target, points.astype(np.float32)))
        return out

    def step(self):
        self.plan = self.core.step(self.reports(), self.w.time)
        if self.plan is not None:
            self.goals = self.plan.goals
        commands = np.zeros((self.w.n_robots, 2))
        if self.goals is not None:
            for i, (x, y, th) in enumerate(self.w.robot_poses):
                dx, dy = self.goals[i] - (x, y)
                err = wrap_angle(math.atan2(dy, dx) - th)
                d = math.hypot(dx, dy)
                commands[i] = (min(0.7, 1.0 * d) * max(0.0, math.cos(err)) if d > 0.1 else 0.0,
                               float(np.clip(2.0 * err, -1.5, 1.5)) if d > 0.1 else 0.0)
        self.w.step(commands)
        return self.plan


def in_cone(local):
    bearing, r = np.arctan2(local[:, 1], local[:, 0]), np.hypot(*local.T)
    return (np.abs(bearing) < FIELD.cone_half_angle) & (r < FIELD.cone_length)


def in_target_frame(w, goals):
    tx, ty, _ = w.target_pose
    vx, vy = w.target_velocity
    return Pose2D(tx, ty, math.atan2(vy, vx)).inverse().apply(goals)


def test_through_the_corridor_the_formation_is_a_line_clear_of_walls_and_out_of_the_targets_way():
    fleet = Fleet(scenarios.load_scenario("corridor"))
    in_corridor, checked = 0, 0
    while fleet.w.time < 36.0:
        plan = fleet.step()
        if plan is None:
            continue
        w = fleet.w
        checked += 1
        clearance = w.static_distance(plan.goals)
        assert clearance.min() >= FIELD.robot_radius + FIELD.safety_margin
        if plan.target.speed >= FIELD.cone_min_speed:  # out of the cone of the planner's own target frame
            assert not in_cone(fleet.core.last.target_pose.inverse().apply(plan.goals)).any()
        if w.time > 1.0 and np.hypot(*w.target_velocity) > 0.2:  # and, once the track settled, of the truth
            assert not in_cone(in_target_frame(w, plan.goals)).any()
        if 2.0 < w.target_pose[0] < 10.0:
            in_corridor += 1
            assert (np.abs(plan.goals[:, 1]) < 0.8).all()  # inside the 1.6 m corridor
            assert np.ptp(plan.goals[:, 1]) < FIELD.separation  # single file: no two abreast
            assert (plan.goals[:, 0] < w.target_pose[0]).all()  # all behind the target
    assert checked > 300 and in_corridor > 100


def open_scene(robots):
    return scenarios.Scenario(
        name="open", shapes=(), robots=tuple(Pose2D(*p) for p in robots),
        target=scenarios.TargetSpec(start=Pose2D(0.0, 0.0, 0.0), goals=((12.0, 0.0),), speed=0.35),
        bounds=scenarios.Region(-10.0, -10.0, 20.0, 10.0), duration=20.0)


def test_in_the_open_the_formation_spreads_out_around_the_target():
    fleet = Fleet(open_scene([(-1.5, 0.5, 0.0), (-1.5, -0.5, 0.0), (-2.5, 0.0, 0.0)]))
    min_gaps = []
    while fleet.w.time < 15.0:
        plan = fleet.step()
        if plan is None or fleet.w.time < 3.0:
            continue
        local = in_target_frame(fleet.w, plan.goals)
        bearings = np.sort(np.arctan2(local[:, 1], local[:, 0]))
        gaps = np.diff(np.concatenate([bearings, bearings[:1] + 2 * math.pi]))
        min_gaps.append(gaps.min())
    # Three robots in the open take clearly different sides of the target, never a file behind it.
    assert min(min_gaps) > math.radians(45)


def test_with_one_robot_occluded_the_fused_target_stays_within_15_cm_of_the_truth():
    fleet = Fleet(scenarios.load_scenario("circle"), occluded={0})
    errors = []
    while fleet.w.time < 20.0:
        plan = fleet.step()
        if plan is not None and fleet.w.time > 1.0:
            errors.append(np.hypot(*(plan.target.position - fleet.w.target_pose[:2])))
    assert len(errors) > 150 and max(errors) <= 0.15
