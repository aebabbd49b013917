import math

import numpy as np

from msgs.geometry import Pose2D
from msgs.messages import FormationPlan, RobotMode, TargetEstimate, TargetStatus
from onboard.goal_source import GoalConfig, GoalSource

ANCHOR = Pose2D(2.0, 1.0, math.pi / 2)  # the robot's odom frame sits at (2, 1) in the fleet, turned left


def target(x=1.0, y=0.0, vx=0.0, vy=0.0, stamp=0.0):
    return TargetEstimate(stamp, x, y, vx, vy, np.eye(4), TargetStatus.TRACKING, "odom")


def plan(stamp, goal=(2.0, 4.0)):
    return FormationPlan(stamp, 1, "potential", target(), ("r0", "r1"), np.array([goal, [9.0, 9.0]]))


def test_plan_goal_is_taken_from_the_fleet_frame_into_odom():
    src = GoalSource(GoalConfig(), "r0", ANCHOR)
    src.offer_plan(plan(10.0))
    g = src.goal(10.5, None, None, np.zeros(2))
    assert g.mode is RobotMode.FOLLOW_PLAN
    np.testing.assert_allclose(g.position, [3.0, 0.0], atol=1e-12)  # 3 m ahead along fleet +y


def test_stale_plan_falls_back_to_a_goal_behind_the_moving_target():
    src = GoalSource(GoalConfig(follow_distance=1.0), "r0", ANCHOR)
    src.offer_plan(plan(10.0))
    g = src.goal(11.5, target(4.0, 2.0, vx=0.5), 11.4, np.zeros(2))
    assert g.mode is RobotMode.FOLLOW_LOCAL and g.source_stamp == 11.4
    np.testing.assert_allclose(g.position, [3.0, 2.0])


def test_a_standing_target_is_approached_from_the_robots_side():
    src = GoalSource(GoalConfig(follow_distance=1.0), "r0", ANCHOR)
    g = src.goal(0.0, target(3.0, 0.0), 0.0, np.zeros(2))
    np.testing.assert_allclose(g.position, [2.0, 0.0])


def test_stale_plan_with_stop_fallback_or_without_a_track_gives_no_goal():
    stop = GoalSource(GoalConfig(fallback="stop"), "r0", ANCHOR)
    stop.offer_plan(plan(0.0))
    assert stop.goal(5.0, target(), 5.0, np.zeros(2)).position is None
    local = GoalSource(GoalConfig(), "r0", ANCHOR)
    assert local.goal(5.0, None, None, np.zeros(2)).position is None


def test_the_plan_offered_last_is_followed_whatever_its_stamp():
    """The order is the plan gate's (epoch and sequence): a restarted coordinator whose clock runs 1 s behind
    the old one's is followed at once."""
    src = GoalSource(GoalConfig(), "r0", ANCHOR)
    src.offer_plan(plan(10.0, goal=(5.0, 5.0)))
    src.offer_plan(plan(9.5, goal=(2.0, 4.0)))
    np.testing.assert_allclose(src.goal(10.1, None, None, np.zeros(2)).position, [3.0, 0.0], atol=1e-12)
