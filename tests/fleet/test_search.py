"""FleetCore's search: no robot sees the target, the coordinator plans on around its predicted estimate for
search_timeout, then stops; a tracked target is planned for exactly as without it."""

import dataclasses

import numpy as np
import pytest

from fleet.core import FleetConfig, FleetCore
from msgs.messages import TargetStatus

SPEED = 0.4  # m/s along +x
PERIOD = 0.2  # s: the coordinator at 5 Hz
ROBOTS = [(-1.0, 0.8), (-1.7, -0.8), (-2.4, 0.8)]


def walked(t):
    return (SPEED * t, 0.0, SPEED, 0.0)


def unseen(reports):
    """The same reports with the robots' own predictions only (OCCLUDED: not fused by the coordinator)."""
    return [dataclasses.replace(r, target=dataclasses.replace(r.target, status=TargetStatus.OCCLUDED))
            for r in reports]


def run(core, scene, points, t0, t1, seen):
    """Plans every PERIOD from t0 to t1 (exclusive): [(t, plan or None)]."""
    out = []
    for k in range(round((t1 - t0) / PERIOD)):
        t = t0 + PERIOD * k
        reports = scene.reports(t, ROBOTS, points, walked(t))
        out.append((t, core.step(reports if seen else unseen(reports), t)))
    return out


def test_unseen_target_plans_go_on_around_the_predicted_estimate_until_search_timeout(scene):
    core = FleetCore(FleetConfig(search_timeout=6.0))
    walls = scene.wall((-6, 2.5), (6, 2.5))
    run(core, scene, walls, 0.0, 2.0, seen=True)
    last_seen = 1.8
    hidden = run(core, scene, walls, 2.0, 10.0, seen=False)
    searched = [(t, p) for t, p in hidden if t - last_seen <= 6.0 - 1e-9]
    after = [p for t, p in hidden if t - last_seen > 6.0 + 1e-9]
    assert all(p is not None for _, p in searched)
    statuses = [p.target.status for _, p in searched]
    assert TargetStatus.OCCLUDED in statuses and TargetStatus.LOST in statuses  # LOST beyond lost_timeout
    for t, p in searched:
        assert p.target.status is (TargetStatus.LOST if t - last_seen > 2.0 + 1e-9 else TargetStatus.OCCLUDED)
        # constant-velocity prediction: the target walked on at 0.4 m/s, the estimate with it
        assert np.hypot(p.target.x - SPEED * t, p.target.y) <= 0.1, (t, p.target.x)
        # the formation stands around the estimate, not where the robots were
        distance = np.hypot(*(p.goals - p.target.position).T)
        assert (distance <= 3.5).all(), (t, distance)
    assert searched[-1][1].target.x > SPEED * last_seen + 2.0  # the goals moved on with the estimate
    assert after and all(p is None for p in after)
    assert not core.searching


def test_a_target_seen_again_during_the_search_ends_it_with_a_tracked_plan(scene):
    core = FleetCore(FleetConfig(search_timeout=8.0))
    walls = scene.corridor(3.0)
    run(core, scene, walls, 0.0, 2.0, seen=True)
    hidden = run(core, scene, walls, 2.0, 7.0, seen=False)
    assert hidden[-1][1].target.status is TargetStatus.LOST and core.searching
    t, plan = run(core, scene, walls, 7.0, 7.2, seen=True)[0]
    assert plan.target.status is TargetStatus.TRACKING and not core.searching
    assert np.hypot(plan.target.x - SPEED * t, plan.target.y) <= 0.05


def test_without_search_no_plan_once_the_track_is_lost(scene):
    core = FleetCore(FleetConfig(search_timeout=0.0))
    walls = scene.wall((-6, 2.5), (6, 2.5))
    run(core, scene, walls, 0.0, 2.0, seen=True)
    hidden = run(core, scene, walls, 2.0, 5.0, seen=False)
    assert [p is not None for t, p in hidden] == [t - 1.8 <= 2.0 + 1e-9 for t, _ in hidden]


def test_a_tracked_or_briefly_occluded_target_is_planned_for_exactly_as_without_search(scene):
    """Plans for a target in sight (and hidden less than lost_timeout) do not depend on the search."""
    walls = scene.wall((-6, -2.0), (6, -2.0))
    plans = []
    for cfg in (FleetConfig(), FleetConfig(search_timeout=0.0)):
        core = FleetCore(cfg)
        plans.append(
            run(core, scene, walls, 0.0, 2.0, seen=True)
            + run(core, scene, walls, 2.0, 3.4, seen=False)
            + run(core, scene, walls, 3.4, 5.0, seen=True)
        )
    for (t, a), (_, b) in zip(*plans, strict=True):
        assert a is not None and b is not None, t
        assert a.target.status is b.target.status and a.robot_ids == b.robot_ids
        assert np.array_equal(a.goals, b.goals), t
        assert np.array_equal(a.target.covariance, b.target.covariance)
        assert (a.target.x, a.target.y, a.target.vx, a.target.vy) == (b.target.x, b.target.y, b.target.vx,
                                                                      b.target.vy)


def _lone_estimate_after_a_search(scene, offset):
    """A search 3 s long, then r1 alone reports TRACKING at `offset` (x, y) from r0's reported position."""
    core = FleetCore(FleetConfig(search_timeout=8.0))
    walls = scene.corridor(3.0)
    run(core, scene, walls, 0.0, 2.0, seen=True)
    run(core, scene, walls, 2.0, 5.0, seen=False)
    t = 5.0
    reports = unseen(scene.reports(t, ROBOTS, walls, walked(t)))
    lone = scene.estimate(t, ROBOTS[0][0] + offset[0], ROBOTS[0][1] + offset[1], 0.0, 0.0)
    reports[1] = dataclasses.replace(reports[1], target=lone)
    return core, core.step(reports, t), t


# r1's lock on r0's body: the fit's offset (0.15 m), and one seen in the SIL with the robots' drift (0.4 m)
@pytest.mark.parametrize("offset", [(0.15, 0.0), (0.0, -0.4)])
def test_a_lost_track_is_not_restarted_on_a_robot_that_another_robot_took_for_the_target(scene, offset):
    core, plan, t = _lone_estimate_after_a_search(scene, offset)
    assert plan.target.status is TargetStatus.LOST and core.searching
    assert np.hypot(plan.target.x - SPEED * t, plan.target.y) <= 0.1


def test_a_lost_track_is_restarted_on_a_lone_estimate_clear_of_the_robots(scene):
    core, plan, t = _lone_estimate_after_a_search(scene, (0.0, -0.6))  # a person beside r0, not on it
    assert plan.target.status is TargetStatus.TRACKING and not core.searching
    assert np.hypot(plan.target.x - ROBOTS[0][0], plan.target.y - (ROBOTS[0][1] - 0.6)) <= 0.05
