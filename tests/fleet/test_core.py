"""FleetCore: reports in, one goal per robot out."""

from dataclasses import replace

import numpy as np
import pytest

from fleet.core import FleetConfig, FleetCore
from fleet.potential_field import FieldConfig
from msgs.messages import RobotMode

WALK = (0.0, 0.0, 0.4, 0.0)  # target at the origin walking +x


def walked(t):
    return (0.4 * t, 0.0, 0.4, 0.0)


def robots_behind(n):
    return [(-1.0 - 0.7 * i, 0.8 * (-1) ** i) for i in range(n)]


def settle(core, scene, robots, points, t0=0.0, plans=5, ids=None):
    plan = None
    for k in range(plans):
        t = t0 + 0.1 * k
        plan = core.step(scene.reports(t, robots, points, walked(t), ids=ids), t)
    return plan


def test_adding_a_robot_adds_a_goal_and_leaves_the_others_nearly_where_they_were(scene):
    core = FleetCore()
    walls = scene.wall((-6, 2.5), (6, 2.5))
    before = settle(core, scene, robots_behind(3), walls)
    after = settle(core, scene, robots_behind(4), walls, t0=0.5, plans=1)
    assert np.hypot(*(after.goals[3] - before.goals).T).min() > 0.5  # the newcomer took a new slot
    assert len(before.robot_ids) == 3 and len(after.robot_ids) == 4
    for rid in before.robot_ids:
        assert np.hypot(*(after.goal_for(rid) - before.goal_for(rid))) <= 0.15


@pytest.mark.parametrize("gone", range(4))
def test_removing_a_robot_drops_its_goal_and_leaves_the_others_nearly_where_they_were(scene, gone):
    core = FleetCore()
    walls = scene.wall((-6, -2.0), (6, -2.0))
    before = settle(core, scene, robots_behind(4), walls)
    stay = [i for i in range(4) if i != gone]
    ids = [f"r{i}" for i in stay]
    after = settle(core, scene, [robots_behind(4)[i] for i in stay], walls, t0=0.5, plans=1, ids=ids)
    assert after.robot_ids == tuple(ids)
    for rid in ids:
        assert np.hypot(*(after.goal_for(rid) - before.goal_for(rid))) <= 0.15


def test_goals_hold_still_from_plan_to_plan_under_scan_noise(scene):
    core = FleetCore()
    rng = np.random.default_rng(0)
    walls = scene.corridor(3.0)
    goals = []
    for k in range(20):
        noisy = walls + rng.normal(0.0, 0.03, walls.shape)
        t = 0.1 * k
        plan = core.step(scene.reports(t, robots_behind(3), noisy, (0.0, 0.0, 0.0, 0.0)), t)
        goals.append(plan.goals)
    jumps = np.hypot(*np.diff(np.array(goals[5:]), axis=0).transpose(2, 0, 1))
    assert jumps.max() <= 0.11  # at most a cell's worth of drift, no flapping between slots


def test_stale_and_future_reports_are_ignored(scene):
    core = FleetCore(FleetConfig(max_report_age=0.5, max_report_lead=0.1))
    old = scene.reports(0.0, [(-1.0, 0.0)], np.zeros((0, 2)), WALK, ids=["old"])
    ahead = scene.reports(2.0, [(-1.0, 1.0)], np.zeros((0, 2)), WALK, ids=["ahead"])
    ok = scene.reports(0.9, [(-1.0, -1.0)], np.zeros((0, 2)), WALK, ids=["ok"])
    plan = core.step(old + ahead + ok, 1.0)
    assert plan.robot_ids == ("ok",)
    assert core.step(old, 1.0) is None


def test_an_estopped_robot_gets_no_goal_and_is_avoided(scene):
    core = FleetCore()
    stopped = scene.reports(0.0, [(-1.2, 0.0)], np.zeros((0, 2)), WALK, mode=RobotMode.ESTOP, ids=["stuck"])
    # The others see the stopped robot's body as an obstacle.
    body = (-1.2, 0.0) + 0.2 * np.stack([np.cos(np.arange(0, 6.3, 0.1)), np.sin(np.arange(0, 6.3, 0.1))], 1)
    moving = scene.reports(0.0, [(-2.0, 1.0), (-2.0, -1.0)], body, WALK, ids=["a", "b"])
    plan = core.step(stopped + moving, 0.0)
    assert plan.robot_ids == ("a", "b")
    clear = FieldConfig().robot_radius + FieldConfig().safety_margin + 0.2
    assert (np.hypot(*(plan.goals - (-1.2, 0.0)).T) >= clear).all()


def test_the_plan_says_where_every_reporting_robot_is_planned_or_not(scene):
    core = FleetCore()
    stopped = scene.reports(0.0, [(-1.2, 0.0)], np.zeros((0, 2)), WALK, mode=RobotMode.ESTOP, ids=["stuck"])
    moving = scene.reports(0.0, [(-2.0, 1.0)], np.zeros((0, 2)), WALK, ids=["a"])
    moving = [replace(moving[0], v=0.5)]  # heading 0: carried forward 0.05 m along +x by the plan's time
    plan = core.step(stopped + moving, 0.1)
    assert plan.robot_ids == ("a",)
    np.testing.assert_allclose(plan.robot_positions, [[-1.95, 1.0], [-1.2, 0.0]], atol=1e-9)


@pytest.mark.parametrize("mode", ["fixed", "single"])
def test_baseline_modes_ignore_obstacles(scene, mode):
    core = FleetCore(FleetConfig(mode=mode))
    robots = [(-1.5, 0.0), (0.0, 1.5), (1.5, 0.0)]
    plan = core.step(scene.reports(0.0, robots, scene.corridor(1.0), WALK), 0.0)
    d = FieldConfig().comfort_distance
    if mode == "fixed":
        r = np.hypot(*plan.goals.T)
        np.testing.assert_allclose(r, d, atol=1e-9)  # on the circle, walls or not
        bearings = np.sort(np.arctan2(plan.goals[:, 1], plan.goals[:, 0]))
        np.testing.assert_allclose(np.diff(bearings), 2 * np.pi / 3, atol=1e-9)
    else:
        np.testing.assert_allclose(plan.goal_for("r0"), (-d, 0.0), atol=1e-9)
        np.testing.assert_allclose(plan.goal_for("r2"), robots[2], atol=1e-9)  # the others hold
    assert plan.mode == mode


def test_plan_sequence_numbers_count_up_and_goals_are_in_the_fleet_frame(scene):
    core = FleetCore()
    a = core.step(scene.reports(0.0, [(9.0, 5.0)], np.zeros((0, 2)), (10.0, 5.0, 0.4, 0.0)), 0.0)
    b = core.step(scene.reports(0.1, [(9.0, 5.0)], np.zeros((0, 2)), (10.04, 5.0, 0.4, 0.0)), 0.1)
    assert (a.seq, b.seq) == (1, 2)
    d = np.hypot(b.goals[0, 0] - b.target.x, b.goals[0, 1] - b.target.y)
    assert FieldConfig().comfort_min <= d <= FieldConfig().comfort_max
