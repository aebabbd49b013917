"""The fast in-process fleet: onboard cores and the coordinator core in one simulated world, over the wire
codec."""

import numpy as np
import pytest

from fleet.core import FleetConfig
from onboard.core import OnboardConfig, OnboardCore
from onboard.odometry import DiffDriveOdometry, OdometryConfig
from sim_hil.evaluation import SHIPPED_MODEL
from sim_hil.fast_fleet import FastFleet, FastFleetConfig
from sim_hil.scenarios import load_scenario
from sim_hil.world.specs import EncoderSpec, RobotSpec


def test_every_robot_receives_the_plans_the_coordinator_makes_at_its_rate():
    ff = FastFleet(load_scenario("corridor"), seed=1, cfg=FastFleetConfig(plan_rate_hz=5.0))
    steps = ff.run(6.0)
    made = sum(s.plan is not None for s in steps)
    assert made == ff.stats.plans
    assert 25 <= made <= 31  # 5 Hz over 6 s; the first plans wait for the target track
    # every plan made before the last step reached every robot, each with its own goal
    assert all(n >= made - 1 for n in ff.stats.plans_delivered.values())
    assert ff.stats.reports == 3 * len(steps)
    assert {o.report.mode.name for o in steps[-1].outputs} <= {"FOLLOW_PLAN"}


@pytest.mark.skipif(not SHIPPED_MODEL.exists(), reason="no shipped policy")
def test_the_batched_policy_drives_the_robots_as_one_policy_run_per_robot_would():
    def fleet():
        return FastFleet(load_scenario("crowd"), seed=0, cfg=FastFleetConfig(model_path=str(SHIPPED_MODEL)))

    batched, one_by_one = fleet(), fleet()
    policy = one_by_one.policy
    policy.act_many = lambda observations: [policy.act(o) for o in observations]
    for _ in range(20):
        a, b = batched.step(), one_by_one.step()
        for oa, ob in zip(a.outputs, b.outputs, strict=True):
            assert oa.planner_v == pytest.approx(ob.planner_v, abs=1e-6)
            assert oa.planner_w == pytest.approx(ob.planner_w, abs=1e-6)
    assert any(o.planner_v > 0.0 for o in a.outputs)  # the policy drove: the comparison is not of zeros


def test_the_robots_follow_the_target_into_the_hall_direction_without_colliding():
    ff = FastFleet(load_scenario("corridor"), seed=2)
    steps = ff.run(8.0)
    assert not any(s.info.collided.any() for s in steps)
    start_gap = 4.5 - 2.0
    # the target walked about 2.8 m; the robots came along and stay near it
    d = np.linalg.norm(ff.world.robot_poses[:, :2] - ff.world.target_pose[:2], axis=1)
    assert ff.world.target_pose[0] > 0.5 and (d < start_gap + 1.0).all()
    assert (ff.world.robot_poses[:, 0] > -3.0).all()


@pytest.mark.xfail(strict=True, reason="measured: with the dynamic-window planner one robot stalls at the "
                   "corridor mouth (no global path, no reversing: it spins at the corner) and the plan then "
                   "holds it there; see docs/evaluation.md")
def test_in_the_corridor_the_robots_tighten_into_a_line_behind_the_target():
    ff = FastFleet(load_scenario("corridor"), seed=0)
    in_line = 0
    for _ in range(220):
        ff.step()
        tx = ff.world.target_pose[0]
        if 4.0 < tx < 7.0:
            p = ff.world.robot_poses
            assert (np.abs(p[:, 1]) < 0.8).all()  # all three inside the 1.6 m corridor
            assert (p[:, 0] < tx).all()  # behind the target
            assert np.ptp(p[:, 1]) < 0.45  # single file: no two abreast (bodies are 0.4 m wide)
            in_line += 1
    assert in_line > 20


def test_fixed_positions_put_robots_on_both_sides_of_the_target_in_the_open_hall():
    ff = FastFleet(load_scenario("corridor"), seed=0, cfg=FastFleetConfig(fleet=FleetConfig(mode="fixed")))
    ff.run(4.0)
    rel = ff.fleet.last.goals
    # three points evenly on the circle, one behind: the other two ahead-left and ahead-right
    assert np.sum(rel[:, 1] > 0.5) == 1 and np.sum(rel[:, 1] < -0.5) == 1


@pytest.mark.parametrize("signs", [(1, 1), (-1, 1), (1, -1)])
def test_wheel_commands_are_driven_back_to_the_governed_body_command(signs):
    ff = FastFleet(load_scenario("corridor"), seed=0)
    ff.odometry = OdometryConfig(left_sign=signs[0], right_sign=signs[1])
    odo = DiffDriveOdometry(ff.odometry)
    for v, w in [(0.3, 0.0), (0.0, 1.2), (0.55, -0.7)]:
        left, right = odo.wheel_speeds(v, w)
        out = ff.robots[0].step(None, None, None, None, 0.0)
        out = type(out)(left, right, v, w, out.report, out.safety, v, w)
        assert np.allclose(ff._body_command(out), (v, w))
    assert isinstance(ff.robots[0], OnboardCore)


@pytest.mark.parametrize("matching", [False, True])
def test_the_lidar_holds_the_heading_that_biased_wheels_lose(matching):
    # Wheel radii 2 % apart on every robot (a worn tyre), no slip: the odometry alone turns away steadily.
    from dataclasses import replace

    from onboard.scan_match import ScanMatchConfig

    sc = load_scenario("corridor")
    worn = EncoderSpec(slip_std=0.0, radius_error_std=0.02)
    sc = replace(sc, robot_spec=replace(RobotSpec(), encoders=worn))
    cfg = FastFleetConfig(onboard=OnboardConfig(scan_match=ScanMatchConfig(enabled=matching)))
    ff = FastFleet(sc, seed=3, cfg=cfg)
    for _ in range(100):
        truth = ff.world.robot_poses.copy()
        step = ff.step()
    errors = [abs(np.degrees(np.remainder(o.report.pose.theta - t[2] + np.pi, 2 * np.pi) - np.pi))
              for o, t in zip(step.outputs, truth, strict=True)]
    if matching:
        assert max(errors) < 0.5
        assert all(core.scan_match.accepted > 50 for core in ff.robots)
    else:
        assert max(errors) > 2.0
