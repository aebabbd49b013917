"""Where the robot drives to this cycle: the coordinator's formation goal, or a local fallback, or nowhere.

The plan's goal is in the fleet frame; the robot's anchor (the pose of its odom frame in the fleet frame)
takes
it into odom: g_odom = anchor^-1 (g_fleet). When the plan is older than `plan_timeout` (coordinator down, link
lost), `fallback = "local"` puts the goal `follow_distance` behind the tracked target, opposite its velocity
(or on the robot's side of it when the target stands still); `fallback = "stop"` gives no goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from msgs.config import param
from msgs.geometry import Pose2D
from msgs.messages import FormationPlan, RobotMode, TargetEstimate, TargetStatus


@dataclass(frozen=True)
class GoalConfig:
    plan_timeout: float = param(1.0, "a plan older than this is stale", "s", lo=0.01, hi=60.0)
    fallback: str = param("local", "what to do when the plan is stale", choices=("local", "stop"))
    follow_distance: float = param(
        1.0, "local fallback goal: distance behind the target", "m", lo=0.0, hi=10.0
    )
    still_speed: float = param(
        0.1, "below this target speed the fallback goal lies toward the robot", "m/s", lo=0.0, hi=5.0
    )


@dataclass(frozen=True, slots=True)
class Goal:
    position: np.ndarray | None  # (2,) odom frame, None = no goal (stop)
    mode: RobotMode
    source_stamp: float | None  # stamp of the plan or the target measurement the goal rests on
    reason: str


def plan_goal_odom(plan: FormationPlan, robot_id: str, anchor: Pose2D) -> np.ndarray | None:
    g = plan.goal_for(robot_id)
    if g is None or not np.isfinite(g).all():
        return None
    return anchor.inverse().apply(np.asarray(g, dtype=np.float64))[0]


def local_goal(target: TargetEstimate, robot_xy: np.ndarray, cfg: GoalConfig) -> np.ndarray:
    """`follow_distance` behind the target (odom frame), along -velocity, or toward the robot when still."""
    p = np.array([target.x, target.y])
    if target.speed >= cfg.still_speed:
        back = -np.array([target.vx, target.vy]) / target.speed
    else:
        d = np.asarray(robot_xy, dtype=np.float64) - p
        n = float(np.hypot(*d))
        back = d / n if n > 1e-6 else np.zeros(2)
    return p + cfg.follow_distance * back


class GoalSource:
    def __init__(self, cfg: GoalConfig, robot_id: str, anchor: Pose2D) -> None:
        self.cfg = cfg
        self.robot_id = robot_id
        self.anchor = anchor
        self.plan: FormationPlan | None = None

    def offer_plan(self, plan: FormationPlan) -> None:
        """Follow `plan` if it has a goal for this robot. The caller offers plans newest last (the daemon's
        onboard.plan_gate orders them by epoch and sequence, which a coordinator's clock cannot upset)."""
        if plan.goal_for(self.robot_id) is None or not math.isfinite(plan.stamp):
            return
        self.plan = plan

    def goal(
        self, now: float, target: TargetEstimate | None, target_seen: float | None, robot_xy: np.ndarray
    ) -> Goal:
        """target: the onboard track (odom frame) or None; target_seen: stamp of its last measurement."""
        if self.plan is not None and now - self.plan.stamp <= self.cfg.plan_timeout:
            g = plan_goal_odom(self.plan, self.robot_id, self.anchor)
            if g is not None:
                return Goal(g, RobotMode.FOLLOW_PLAN, self.plan.stamp, "")
        why = "no plan" if self.plan is None else f"plan stale ({now - self.plan.stamp:.2f}s)"
        if self.cfg.fallback == "stop":
            return Goal(None, RobotMode.IDLE, None, why)
        if target is None or target.status in (TargetStatus.NONE, TargetStatus.LOST):
            return Goal(None, RobotMode.IDLE, None, f"{why}, no target track")
        return Goal(local_goal(target, robot_xy, self.cfg), RobotMode.FOLLOW_LOCAL, target_seen, why)
