import math

import numpy as np
import pytest

from msgs.messages import CommandKind, FleetCommand, FormationPlan, LaserScan, RobotMode, TargetStatus
from onboard.safety import SafetyAction


@pytest.fixture
def world_and_core(sim):
    from sim_hil.scenarios import load_scenario
    from sim_hil.world import World

    core_for, _ = sim
    world = World(load_scenario("crowd"), seed=0, n_robots=1)
    return world, core_for(world, target_hint=tuple(float(x) for x in world.target_pose[:2]))


def run(world, core, steps, scan_fn=None, plan_fn=None, commands=()):
    out = None
    for k in range(steps):
        for when, cmd in commands:
            if when == k:
                core.handle_command(cmd)
        scan = scan_fn(world, k) if scan_fn else world.scan(0)
        plan = plan_fn(world, k) if plan_fn else None
        out = core.step(scan, world.wheel_state(0), plan, None, world.time)
        world.step(np.array([[out.v, out.w]]))
    return out


def test_follows_the_target_locally_without_a_plan(world_and_core):
    world, core = world_and_core
    out = run(world, core, 30)
    assert out.report.mode is RobotMode.FOLLOW_LOCAL and out.report.target.status is TargetStatus.TRACKING
    assert out.v > 0.0
    t = out.report.target
    assert np.hypot(t.x - world.target_pose[0], t.y - world.target_pose[1]) < 0.5


def test_follows_the_plan_goal_through_the_anchor(world_and_core):
    world, core = world_and_core

    def plan(w, k):
        goal = w.target_pose[:2] + np.array([0.0, -1.0])
        tgt = core.tracker.estimate(w.time)
        return None if tgt is None else FormationPlan(w.time, k, "single", tgt, ("r0",), goal[None])

    out = run(world, core, 20, plan_fn=plan)
    assert out.report.mode is RobotMode.FOLLOW_PLAN


def test_nan_in_the_scan_gives_zero_at_once(world_and_core):
    world, core = world_and_core

    def scan(w, k):
        s = w.scan(0)
        if k < 15:
            return s
        r = s.ranges.copy()
        r[7] = np.nan
        return LaserScan(s.stamp, s.angle_min, s.angle_increment, s.range_min, s.range_max, r)

    out = run(world, core, 16, scan_fn=scan)
    assert (out.v, out.w) == (0.0, 0.0) and out.report.mode is RobotMode.STOPPED
    assert out.report.safety_reason == "nonfinite:scan"


def test_a_lidar_that_stops_stops_the_wheels(world_and_core):
    world, core = world_and_core
    out = run(world, core, 20)
    assert out.v > 0.0
    out = run(world, core, 3, scan_fn=lambda w, k: None)  # 0.3 s without a scan > the 0.25 s timeout
    assert (out.left, out.right) == (0.0, 0.0) and out.safety.reason == "stale:scan"


def test_fleet_estop_latches_until_release(world_and_core):
    world, core = world_and_core
    out = run(world, core, 15, commands=[(10, FleetCommand(0.0, CommandKind.ESTOP))])
    assert out.report.mode is RobotMode.ESTOP and (out.v, out.w) == (0.0, 0.0)
    out = run(
        world,
        core,
        5,
        commands=[
            (2, FleetCommand(0.0, CommandKind.ESTOP, robot_id="other")),
            (3, FleetCommand(0.0, CommandKind.RELEASE, robot_id="someone-else")),
        ],
    )
    assert out.safety.action is SafetyAction.ESTOP
    out = run(world, core, 5, commands=[(0, FleetCommand(0.0, CommandKind.RELEASE, robot_id="r0"))])
    assert out.safety.action is not SafetyAction.ESTOP and out.v > 0.0


def test_report_is_in_the_fleet_frame_and_encodes(world_and_core):
    from msgs.wire import decode, encode

    world, core = world_and_core
    out = run(world, core, 10)
    pose = out.report.pose
    truth = world.robot_poses[0]
    assert math.hypot(pose.x - truth[0], pose.y - truth[1]) < 0.2  # odometry drift over 1 s is small
    assert decode(encode(out.report)).robot_id == "r0"
    assert 0 < len(out.report.scan_points) <= 90


def test_drives_with_the_onnx_policy_inside_the_limits(sim, actor_onnx):
    from onboard.core import OnboardCore
    from onboard.observation import ObservationSpec
    from onboard.policy import OnnxPolicy
    from sim_hil.scenarios import load_scenario
    from sim_hil.world import World

    world = World(load_scenario("crowd"), seed=1, n_robots=1)
    base = sim[0](world, target_hint=tuple(float(x) for x in world.target_pose[:2]))
    core = OnboardCore(base.cfg, ObservationSpec(), OnnxPolicy(actor_onnx, ObservationSpec()))
    for _ in range(20):
        out = core.step(world.scan(0), world.wheel_state(0), None, None, world.time)
        assert 0.0 <= out.v <= 0.7 and abs(out.w) <= 1.5
        world.step(np.array([[out.v, out.w]]))
    assert out.report.mode is RobotMode.FOLLOW_LOCAL
