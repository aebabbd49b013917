"""One control cycle of the robot, wiring odometry, perception, tracking, goal, planner and safety together.

Pure: no IO, no clock. The process (`onboard.cli run`), the SIL and the fast simulator all call
`OnboardCore.step(scan, wheel_state, plan, fleet_target, now)` once per scan and `handle_command` for fleet
commands; an optional `clock` argument only measures the stages (the benchmark). `step` is `sense`, the
policy, then `finish`: the fast fleet calls the two halves itself to run all robots' policies in one batch.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from msgs.config import param
from msgs.geometry import Pose2D
from msgs.messages import (
    CommandKind,
    FleetCommand,
    FormationPlan,
    LaserScan,
    RobotMode,
    RobotReport,
    TargetEstimate,
    TargetStatus,
    WheelState,
)
from onboard.classical_planner import DwaConfig, DynamicWindowPlanner
from onboard.clusters import ClusterConfig, segment
from onboard.goal_source import Goal, GoalConfig, GoalSource
from onboard.observation import ObservationSpec, build_observation
from onboard.odometry import DiffDriveOdometry, OdometryConfig, PoseHistory
from onboard.perception import MapStack, base_to_odom, beams_in_base, to_body
from onboard.policy import OnnxPolicy
from onboard.safety import SafetyAction, SafetyConfig, SafetyGovernor, SafetyResult
from onboard.scan_match import ScanMatchConfig, ScanMatcher
from onboard.scan_motion import ScanMotion
from onboard.target_tracker import TargetTracker, TrackerConfig

STAGES = ("odometry", "perception", "tracking", "goal", "policy", "safety", "report")


@dataclass(frozen=True)
class OnboardConfig:
    robot_id: str = param("r0", "this robot's id in the fleet's key space")
    anchor: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), "pose (x, y, theta) of this robot's odom frame in the fleet frame: its start pose"
    )
    lidar_mount: tuple[float, float, float] = param((0.05, 0.0, 0.0), "lidar pose (x, y, theta) in base_link")
    model_path: str = param("", "ONNX policy file; empty: the dynamic-window planner drives")
    target_hint: tuple[float, ...] = param(
        (),
        "fleet-frame (x, y) of the target at start; empty: wait for a "
        "designate command or the fleet's estimate",
    )
    report_points: int = param(90, "scan points per RobotReport (evenly decimated)", lo=0, hi=4096)
    fleet_target_scale: float = param(
        2.0,
        "the fleet estimate's covariance is inflated by this before use "
        "(it already contains this robot's own measurement)",
        lo=1.0,
        hi=100.0,
    )
    fleet_target_timeout: float = param(
        0.5, "a fleet estimate older than this is ignored", "s", lo=0.01, hi=10.0
    )
    odometry: OdometryConfig = param(OdometryConfig(), "wheel odometry")
    scan_match: ScanMatchConfig = param(ScanMatchConfig(), "heading correction from the lidar")
    clusters: ClusterConfig = param(ClusterConfig(), "scan segmentation")
    tracker: TrackerConfig = param(TrackerConfig(), "target tracker")
    goal: GoalConfig = param(GoalConfig(), "goal source")
    safety: SafetyConfig = param(SafetyConfig(), "safety governor")
    dwa: DwaConfig = param(DwaConfig(), "dynamic-window planner (used when model_path is empty)")


@dataclass(frozen=True, slots=True)
class StepOutput:
    left: float  # wheel speed command, rad/s (per-wheel sign applied)
    right: float
    v: float  # the governed body command, m/s, rad/s
    w: float
    report: RobotReport
    safety: SafetyResult
    planner_v: float  # what the planner asked for, before the governor
    planner_w: float
    stage_s: dict[str, float] = field(default_factory=dict)  # per-stage seconds, only with a clock


class StageClock:
    """Seconds per stage of one cycle, when given a clock (the benchmark); does nothing without one."""

    __slots__ = ("clock", "times", "_t0")

    def __init__(self, clock: Callable[[], float] | None) -> None:
        self.clock = clock
        self.times: dict[str, float] = {}
        self._t0 = clock() if clock else 0.0

    def mark(self, stage: str) -> None:
        if self.clock:
            t1 = self.clock()
            self.times[stage] = t1 - self._t0
            self._t0 = t1


@dataclass(frozen=True, slots=True, eq=False)
class PendingStep:
    """A cycle sensed up to the planner (`OnboardCore.sense`), waiting for its (v, w) (`finish`)."""

    now: float
    pose: np.ndarray  # (3,) odom-frame pose at `now`
    goal: Goal
    est: TargetEstimate | None  # the onboard track, odom frame
    observation: dict[str, np.ndarray] | None  # the policy's input; None: no policy, or no goal
    command: tuple[float, float]  # the (v, w) to use when there is no observation
    stages: StageClock


@functools.lru_cache(maxsize=64)
def rotations(theta: float) -> tuple[np.ndarray, np.ndarray]:
    """(2, 2) rotation by theta and the (4, 4) one that turns a [x, y, vx, vy] state, read-only: a robot's
    anchor is fixed, so its core rotates by the same angle every cycle."""
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    big = np.zeros((4, 4))
    big[:2, :2] = big[2:, 2:] = rot
    rot.flags.writeable = big.flags.writeable = False
    return rot, big


def target_to_fleet(est: TargetEstimate, anchor: Pose2D) -> TargetEstimate:
    """odom-frame estimate -> fleet frame: rotate position, velocity and both covariance blocks."""
    rot, big = rotations(anchor.theta)
    p = anchor.apply(np.array([est.x, est.y]))[0]
    vel = rot @ np.array([est.vx, est.vy])
    cov = big @ est.covariance @ big.T
    return TargetEstimate(
        est.stamp, float(p[0]), float(p[1]), float(vel[0]), float(vel[1]), cov, est.status, "fleet"
    )


class OnboardCore:
    def __init__(
        self, cfg: OnboardConfig, spec: ObservationSpec | None = None, policy: OnnxPolicy | None = None
    ) -> None:
        self.cfg = cfg
        self.spec = spec or ObservationSpec()
        self.anchor = Pose2D(*cfg.anchor)
        self.mount = Pose2D(*cfg.lidar_mount)
        if policy is None and cfg.model_path:
            policy = OnnxPolicy(cfg.model_path, self.spec)
        self.policy = policy
        self.planner = DynamicWindowPlanner(cfg.dwa)
        self.odometry = DiffDriveOdometry(cfg.odometry)
        self.history = PoseHistory()
        self.scan_match = ScanMatcher(cfg.scan_match)
        self._unmatched: tuple[np.ndarray, np.ndarray] | None = None  # the last scan, for correct_heading
        self.maps = MapStack(self.spec)
        self.tracker = TargetTracker(cfg.tracker)
        self.goals = GoalSource(cfg.goal, cfg.robot_id, self.anchor)
        self.governor = SafetyGovernor(cfg.safety)
        self.goal_history: deque[np.ndarray] = deque(maxlen=self.spec.goal_history)
        self.scan_stamp: float | None = None
        self.scan_points: np.ndarray | None = None  # latest raw scan, base_link
        self.scan_motion = ScanMotion()
        self.scan_speeds: np.ndarray | None = None  # how fast each of scan_points moves, None = unknown
        self.scan_fleet: np.ndarray = np.zeros((0, 2), dtype=np.float32)
        self.odom_stamp: float | None = None
        self._fleet_target_stamp = -math.inf
        # (plan stamp, (K, 2) odom frame): where the last plan put the fleet's robots, for the tracker
        self._allies: tuple[float, np.ndarray | None] = (-math.inf, None)
        if len(cfg.target_hint) == 2:
            self.designate(np.array(cfg.target_hint))

    def designate(self, fleet_xy: np.ndarray) -> None:
        self.tracker.designate(self.anchor.inverse().apply(np.asarray(fleet_xy, dtype=np.float64))[0])

    def handle_command(self, cmd: FleetCommand) -> None:
        if cmd.robot_id not in ("", self.cfg.robot_id):
            return
        if cmd.kind is CommandKind.ESTOP:
            self.governor.estop("estop:fleet")
        elif cmd.kind is CommandKind.RELEASE:
            self.governor.release()
        elif cmd.kind is CommandKind.DESIGNATE_TARGET and math.isfinite(cmd.x) and math.isfinite(cmd.y):
            self.designate(np.array([cmd.x, cmd.y]))

    # --- stages ---------------------------------------------------------------------------------------------

    def _odometry(self, ws: WheelState | None) -> None:
        if ws is None:
            return
        odom = self.odometry.update(ws)
        if odom is not None:
            self.history.add(odom)
            self.odom_stamp = odom.stamp
        elif not all(
            math.isfinite(x)
            for x in (ws.stamp, ws.left_position, ws.right_position, ws.left_velocity, ws.right_velocity)
        ):
            self.odom_stamp = math.nan  # the governor stops on it until a valid message arrives

    def _perception(self, scan: LaserScan | None) -> np.ndarray | None:
        """New scan -> map stack; returns its beams in the odom frame (NaN = no return) for the tracker."""
        if scan is None or (self.scan_stamp is not None and scan.stamp <= self.scan_stamp):
            return None
        if not (math.isfinite(scan.stamp) and not np.isnan(scan.ranges).any()):
            self.scan_points = np.array([[math.nan, math.nan]])  # the governor stops on it
            self.scan_speeds = None
            self.scan_motion.reset()
            self.scan_stamp = scan.stamp if math.isfinite(scan.stamp) else self.scan_stamp
            return None
        self.scan_stamp = scan.stamp
        base = beams_in_base(scan, self.mount)
        valid = ~np.isnan(base[:, 0])
        self.scan_points = base[valid]
        self.scan_speeds = None
        if not len(self.history):
            return None
        n = len(scan.ranges)
        robot = self.history.at(scan.stamp)
        if scan.time_increment > 0:
            poses = self.history.at(scan.stamp + scan.time_increment * np.arange(n))  # one per beam
        else:
            poses = robot
        beams = base_to_odom(base, poses)
        returns = beams[valid]
        self._unmatched = (returns, robot)
        self.scan_speeds = self.scan_motion.update(self.scan_points, returns, robot[:2], scan.stamp)
        self.maps.add(beams)
        step = max(1, n // self.cfg.report_points) if self.cfg.report_points else 0
        if step:
            pts = beams[::step]
            self.scan_fleet = self.anchor.apply(pts[np.isfinite(pts[:, 0])]).astype(np.float32)
        return beams

    def correct_heading(self) -> None:
        """Match the last scan to the keyframe (`onboard.scan_match`) and turn the odometry and the pose
        history by what it finds, about the robot's scan-time position. Callers run it after the cycle's
        command is out: it takes about 1 ms, off the scan-to-command path, and the next cycle starts from the
        corrected heading (this scan's map points keep the uncorrected one, a per-scan correction of a few
        hundredths of a degree)."""
        if self._unmatched is None:
            return
        points, robot = self._unmatched
        self._unmatched = None
        match = self.scan_match.correct(points, robot)
        if match is not None:
            self.odometry.turn(robot[:2], match.rotation)
            self.history.turn(robot[:2], match.rotation)

    def _tracking(
        self,
        scan: LaserScan | None,
        beams: np.ndarray | None,
        fleet_target: TargetEstimate | None,
        now: float,
    ) -> TargetEstimate | None:
        if beams is not None:
            ranges = np.where(np.isfinite(beams[:, 0]), np.asarray(scan.ranges, dtype=np.float64), np.inf)
            clusters = segment(ranges, beams, scan.angle_increment, self.cfg.clusters)
            sensor = self.history.pose_at(scan.stamp).compose(self.mount)
            stamp, allies = self._allies
            # the plan's positions age like its target estimate: the same timeout
            fresh = abs(scan.stamp - stamp) <= self.cfg.fleet_target_timeout
            self.tracker.step(clusters, np.array([sensor.x, sensor.y]), scan.stamp, allies if fresh else None)
        if (
            fleet_target is not None
            and fleet_target.stamp > self._fleet_target_stamp
            and now - fleet_target.stamp <= self.cfg.fleet_target_timeout
            and self._fleet_target_usable(fleet_target.status, now)
        ):
            self._fleet_target_stamp = fleet_target.stamp
            self._fuse_fleet_target(fleet_target)
        return self.tracker.estimate(now)

    def _fleet_target_usable(self, status: TargetStatus, now: float) -> bool:
        """A tracked or occluded fleet estimate always (an occluded one corrects a track, and re-designates
        none: `TargetTracker.update_external`); a search plan's (LOST: no robot sees the target, fleet.core)
        only into a track that still coasts. On a lost track it would re-designate, and a designation takes
        the nearest target-sized body near it: while the target is hidden, that is another robot of the
        formation around the estimate (seen in the fast fleet). The lost track coasts on instead, and its
        gate takes the target where it comes out."""
        if status in (TargetStatus.TRACKING, TargetStatus.OCCLUDED):
            return True
        return status is TargetStatus.LOST and self.tracker.status(now) is TargetStatus.OCCLUDED

    def _fuse_fleet_target(self, ft: TargetEstimate) -> None:
        inv = self.anchor.inverse()
        rot, _ = rotations(inv.theta)
        t = max(ft.stamp, self.tracker.t)
        # carry a late estimate forward to the filter's time with its own velocity
        p_fleet = np.array([ft.x + ft.vx * (t - ft.stamp), ft.y + ft.vy * (t - ft.stamp)])
        z = inv.apply(p_fleet)[0]
        r = rot @ np.asarray(ft.covariance)[:2, :2] @ rot.T * self.cfg.fleet_target_scale
        self.tracker.update_external(z, r, t, measured=ft.status is TargetStatus.TRACKING)

    def _plan_input(
        self, goal_odom: np.ndarray | None, pose: np.ndarray
    ) -> tuple[dict[str, np.ndarray] | None, tuple[float, float]]:
        """(the policy's observation, None without a policy or a goal; the command when there is no
        observation: the dynamic-window planner's, or zero without a goal)."""
        if goal_odom is None:
            self.goal_history.clear()
            return None, (0.0, 0.0)
        self.goal_history.append(goal_odom)
        goals = list(self.goal_history)
        goals = [goals[0]] * (self.spec.goal_history - len(goals)) + goals
        goals_body = to_body(np.array(goals), pose)
        if self.policy is None:
            pts = self.scan_points if self.scan_points is not None else np.zeros((0, 2))
            return None, self.planner.plan(pts, goals_body[-1], (self.odometry.v, self.odometry.w))
        obs = build_observation(
            self.spec, self.maps.grids(pose), goals_body, np.array([self.odometry.v, self.odometry.w])
        )
        return obs, (0.0, 0.0)

    # --- the cycle ------------------------------------------------------------------------------------------

    def step(
        self,
        scan: LaserScan | None,
        wheel_state: WheelState | None,
        plan: FormationPlan | None,
        fleet_target: TargetEstimate | None,
        now: float,
        clock: Callable[[], float] | None = None,
    ) -> StepOutput:
        """One control cycle at time `now`. Any input may be None (nothing new this cycle)."""
        pending = self.sense(scan, wheel_state, plan, fleet_target, now, clock)
        obs = pending.observation
        return self.finish(pending, self.policy.act(obs) if obs is not None else pending.command)

    def sense(
        self,
        scan: LaserScan | None,
        wheel_state: WheelState | None,
        plan: FormationPlan | None,
        fleet_target: TargetEstimate | None,
        now: float,
        clock: Callable[[], float] | None = None,
    ) -> PendingStep:
        """`step` up to the planner: odometry, perception, tracking, goal and the policy's input. The caller
        runs the policy on `observation` (if any) and passes its (v, w), or `command`, to `finish`; the fast
        fleet runs all its robots' observations through the shared policy in one batch."""
        stages = StageClock(clock)
        self._odometry(wheel_state)
        stages.mark("odometry")
        beams = self._perception(scan)
        stages.mark("perception")
        if plan is not None:
            self.goals.offer_plan(plan)
            if len(plan.robot_positions):
                self._allies = (plan.stamp, self.anchor.inverse().apply(plan.robot_positions))
        est = self._tracking(scan, beams, fleet_target, now)
        stages.mark("tracking")
        pose = self.history.at(now) if len(self.history) else np.zeros(3)
        goal = self.goals.goal(now, est, self.tracker.last_seen if self.tracker.active else None, pose[:2])
        stages.mark("goal")
        obs, command = self._plan_input(goal.position, pose) if len(self.history) else (None, (0.0, 0.0))
        return PendingStep(now, pose, goal, est, obs, command, stages)

    def finish(self, pending: PendingStep, command: tuple[float, float]) -> StepOutput:
        """The rest of the cycle from the planner's (v, w): safety governor, wheel speeds and the report."""
        now, pose, goal, est, stages = pending.now, pending.pose, pending.goal, pending.est, pending.stages
        pv, pw = command
        stages.mark("policy")
        stamps: dict[str, float | None] = {"scan": self.scan_stamp, "odom": self.odom_stamp}
        if goal.mode is RobotMode.FOLLOW_PLAN:
            stamps["plan"] = goal.source_stamp
        elif goal.mode is RobotMode.FOLLOW_LOCAL:
            stamps["target"] = goal.source_stamp
        res = self.governor.step(pv, pw, now, self.scan_points, stamps, self.scan_speeds)
        left, right = self.odometry.wheel_speeds(res.v, res.w)
        stages.mark("safety")
        if res.action is SafetyAction.ESTOP:
            mode = RobotMode.ESTOP
        elif res.action is SafetyAction.STOP:
            mode = RobotMode.STOPPED
        else:
            mode = goal.mode
        fleet_pose = self.anchor.compose(Pose2D(float(pose[0]), float(pose[1]), float(pose[2])))
        target = target_to_fleet(est, self.anchor) if est is not None else None
        reason = res.reason or goal.reason
        report = RobotReport(
            self.cfg.robot_id,
            now,
            fleet_pose,
            self.odometry.v,
            self.odometry.w,
            mode,
            target,
            self.scan_fleet,
            reason,
        )
        stages.mark("report")
        return StepOutput(left, right, res.v, res.w, report, res, pv, pw, stages.times)
