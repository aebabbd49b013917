"""`follow-onboard run`: the robot's process, the imperative shell around `onboard.core.OnboardCore`.

Threads: the lidar thread blocks in `read_scan` and leaves each revolution in a latest-value slot; zenoh's
threads leave plans and fleet commands in slots too. The control loop (the main thread) alone touches the
core and the motors: it wakes on a new scan, a command or every `poll_period`, polls the CAN bus without
blocking, acts on commands at once (an ESTOP zeroes the wheels in the same wake, not at the next scan), and
runs one core cycle per scan (or after `cycle_timeout` without one, so a dead lidar still stops the wheels
and still reports). Nothing the loop waits on can block it for longer than `poll_period`.

The motors are armed once the loop has run a cycle with fresh scan and wheel state (`arm_at_start`), not
when the devices open: the controllers' watchdog starts counting only when something feeds it.

Motor faults (axis error, heartbeat loss, bus-off, lost bus) latch the governor's e-stop with reason
"fault:motors" and show as RobotMode.FAULT with the driver's fault names; only a RELEASE command re-arms,
except a fault that is only the controllers' watchdog (`motors.auto_rearm_watchdog`, onboard.watchdog_rearm):
that one the loop clears itself once its inputs have been fresh for 1 s, at most 3 times a minute, unless the
fleet e-stopped the robot.

With `[ros2] enabled` the robot also shows itself to ROS 2 (ros2face.robot): each cycle hands its scan,
odometry and command to the face's own thread and goes on. With `ros2.target_topic` a validated target pose
from ROS 2 stands in for the plan's target in the cycle that takes it (ros2face.target_input).

SIGTERM / SIGINT: wheels to zero, axes idle, devices closed, token withdrawn, session closed.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from msgs import keys
from msgs.messages import (
    CommandKind,
    FleetCommand,
    FormationPlan,
    LaserScan,
    RobotMode,
    RobotReport,
    TargetEstimate,
    WheelState,
)
from msgs.parent_watch import watch_parent
from msgs.rejections import Rejections
from msgs.zenoh_session import TypedPublisher, TypedSubscriber, declare_alive, open_session, serve_json
from onboard.core import OnboardCore, StepOutput
from onboard.drivers import make_lidar, make_motors
from onboard.plan_gate import PlanGate
from onboard.robot_config import RobotConfig
from onboard.sd_notify import SystemdNotifier, WatchdogGate
from onboard.watchdog_rearm import WatchdogRearm

log = logging.getLogger(__name__)

FAULT_REASON = "fault:motors"
FAULT_CHARS = 200  # msgs.wire caps a string at 255 bytes; a driver message may name a long device path


class ScanReader:
    """The lidar thread: `read_scan` in a loop, the newest revolution kept in a slot (older ones dropped:
    the core wants the latest view of the world, not a backlog)."""

    def __init__(self, driver: Any, read_timeout: float, on_scan: Callable[[], None]) -> None:
        self.driver = driver
        self.read_timeout = read_timeout
        self._on_scan = on_scan
        self._lock = threading.Lock()
        self._scan: LaserScan | None = None
        self._fresh = False
        self.count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lidar", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            scan = self.driver.read_scan(timeout=self.read_timeout)
            if scan is None:
                continue
            with self._lock:
                self._scan, self._fresh = scan, True
                self.count += 1
            self._on_scan()

    def take(self) -> LaserScan | None:
        """The newest scan if it was not taken yet, else None."""
        with self._lock:
            if not self._fresh:
                return None
            self._fresh = False
            return self._scan

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0 * self.read_timeout + 0.5)


class Inbox:
    """What zenoh's threads hand to the loop: the newest plan the gate (onboard.plan_gate) lets through and
    the fleet commands, in order. Refused plans are counted in `rejections`."""

    def __init__(self, wake: threading.Event, clock: Callable[[], float], gate: PlanGate,
                 rejections: Rejections) -> None:
        self._wake = wake
        self._clock = clock
        self.gate = gate
        self.rejections = rejections
        self._lock = threading.Lock()
        self._plan: FormationPlan | None = None
        self._commands: list[FleetCommand] = []

    def on_plan(self, key: str, plan: FormationPlan) -> None:
        with self._lock:
            refused = self.gate.offer(plan, self._clock())
            if refused is None:
                self._plan = plan
        if refused is not None:
            detail = f"epoch={plan.epoch:016x} seq={plan.seq} stamp={plan.stamp:.3f}"
            self.rejections.count(key, refused, detail)

    def on_command(self, _key: str, cmd: FleetCommand) -> None:
        with self._lock:
            self._commands.append(cmd)
        self._wake.set()

    def take(self) -> tuple[FormationPlan | None, list[FleetCommand]]:
        with self._lock:
            plan, self._plan = self._plan, None
            commands, self._commands = self._commands, []
        return plan, commands


class OnboardDaemon:
    """open() -> run(stop) -> close(). `clock` is UNIX time (stamps cross processes, DESIGN.md 3)."""

    def __init__(
        self,
        cfg: RobotConfig,
        notifier: SystemdNotifier | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.cfg = cfg
        self.clock = clock
        self.notifier = notifier or SystemdNotifier.from_env()
        self.gate = WatchdogGate(self.notifier.watchdog_interval)
        self.core = OnboardCore(cfg.core)
        self.robot_id = cfg.core.robot_id
        self.wake = threading.Event()
        self.rejections = Rejections()
        self.inbox = Inbox(self.wake, clock, PlanGate(cfg.max_clock_skew, cfg.max_plan_age), self.rejections)
        self.lidar = make_lidar(cfg.lidar, clock=clock)
        self.motors = make_motors(cfg.motors, clock=clock)
        self.reader = ScanReader(self.lidar, cfg.lidar_read_timeout, self.wake.set)
        self.session = None
        self._closers: list[Callable[[], None]] = []
        self._report_pub: TypedPublisher | None = None
        self._wheels: WheelState | None = None
        self._wheels_fresh = False
        self._pending_plan: FormationPlan | None = None
        self._fault_latched = False
        self._estopped = False  # a fleet ESTOP holds until a RELEASE, whatever else happens
        self._arm_pending = cfg.arm_at_start  # armed by the first cycle with fresh inputs
        self.watchdog_rearm = WatchdogRearm()
        self._rearm_refused_logged = False
        self._status_text = ""
        self._status_lock = threading.Lock()
        self._status: dict[str, Any] = {}
        self.cycles = 0
        self.plans_received = 0
        self.last_plan_seq: int | None = None
        self.last_plan_stamp: float | None = None
        self.last_output: StepOutput | None = None
        self.last_report: RobotReport | None = None  # as published
        self.ros2_face: Any = None  # ros2face.robot.RobotFace, with [ros2] enabled
        self.ros2_target: Any = None  # ros2face.target_input.TargetInput, with [ros2] target_topic

    # -- lifecycle ---------------------------------------------------------------------------------------
    def open(self) -> None:
        """Devices, then the session; READY=1 once both are up. Raises DriverError / zenoh errors."""
        cfg = self.cfg
        # The session first: it is the slow part, and the CAN driver counts heartbeat silence from the moment
        # the bus opens, so the loop must start polling right after the motors open.
        self.session = open_session(cfg.zenoh)
        self._closers.append(self.session.close)
        fleet = cfg.fleet
        token = declare_alive(self.session, keys.robot_alive(fleet, self.robot_id))
        self._closers.append(token.undeclare)
        self._report_pub = TypedPublisher(self.session, keys.report(fleet, self.robot_id))
        self._closers.append(self._report_pub.close)
        for key, kind, handler in (
            (keys.plan(fleet), FormationPlan, self.inbox.on_plan),
            (keys.command(fleet), FleetCommand, self.inbox.on_command),
        ):
            sub = TypedSubscriber(self.session, key, kind, handler, cfg.limits, self.rejections)
            self._closers.append(sub.close)
        queryable = serve_json(self.session, keys.robot_status(fleet, self.robot_id), self.status)
        self._closers.append(queryable.undeclare)
        if cfg.ros2.enabled:
            self._open_ros2()
        self.lidar.open()
        self._closers.append(self.lidar.close)
        self.motors.open()
        self._closers.append(self._stop_motors)
        self.reader.start()
        self._closers.append(self.reader.stop)
        log.info(
            "onboard event=ready robot_id=%s fleet=%s lidar=%s motors=%s:%s arm_at_start=%s planner=%s",
            self.robot_id,
            fleet,
            cfg.lidar.model,
            cfg.motors.interface,
            cfg.motors.channel,
            cfg.arm_at_start,
            "policy" if self.core.policy is not None else "dwa",
        )
        self.notifier.ready(status=f"{RobotMode.IDLE.name}: devices and session up")

    def _open_ros2(self) -> None:
        from ros2face.robot import RobotFace, RobotState  # the `ros2` extra: robots with the face on only
        from ros2face.target_input import TargetInput

        ros2 = self.cfg.ros2
        if ros2.target_topic:
            self.ros2_target = TargetInput(ros2, self.cfg.limits.extent, self.cfg.max_clock_skew, self.clock,
                                           self.rejections)
        self.ros2_face = RobotFace(self.session, ros2, self.robot_id, self.core.mount, self.ros2_target)
        self._ros2_state, self._unanchor = RobotState, self.core.anchor.inverse()  # per cycle, looked up once
        self._closers.append(self.ros2_face.close)
        log.info("onboard event=ros2_face domain_id=%d namespace=%s target_topic=%s", ros2.domain_id,
                 self.ros2_face.node.name.namespace, ros2.target_topic or "-")

    def _ros2_fleet_target(self) -> TargetEstimate | None:
        """The newest validated ROS 2 target pose as a fleet-frame estimate, once; None if none is new."""
        from ros2face.target_input import to_fleet

        pose = self.ros2_target.take()
        if pose is None:
            return None
        try:
            return to_fleet(pose, self.core.anchor, self.core.history.pose_at, self.cfg.ros2.target_sigma)
        except LookupError:  # a base_link pose before the first odometry: nowhere to put it
            self.rejections.count(self.cfg.ros2.target_topic, "ros2_target_no_odometry")
            return None

    def _stop_motors(self) -> None:
        self.motors.set_velocity(0.0, 0.0)
        self.motors.close()  # idles both axes, then releases the bus

    def close(self) -> None:
        """Wheels to zero and axes idle first, then everything else, newest first. Safe to call twice."""
        self.notifier.stopping()
        self.reader.stop()  # no new scans while closing
        closers, self._closers = self._closers, []
        if self._stop_motors in closers:  # the wheels before anything slower
            closers.remove(self._stop_motors)
            self._stop_motors()
        for close in reversed(closers):
            try:
                close()
            except Exception:  # keep closing the rest: a failed undeclare must not leave the bus open
                log.exception("onboard event=close_failed step=%s", getattr(close, "__qualname__", close))
        self.notifier.close()

    # -- the loop ----------------------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        last_cycle = time.monotonic()
        while not stop.is_set():
            self.wake.wait(self.cfg.poll_period)
            self.wake.clear()
            if stop.is_set():
                break
            self._poll_motors()
            plan, commands = self.inbox.take()
            for cmd in commands:
                self._command(cmd)
            if plan is not None:
                self._keep_plan(plan)  # the core gets it with the next cycle
            self._check_faults()
            scan = self.reader.take()
            now_m = time.monotonic()
            if scan is None and now_m - last_cycle < self.cfg.cycle_timeout:
                continue
            last_cycle = now_m
            self.cycle(scan, self._accepted_plan())

    def _poll_motors(self) -> None:
        ws = self.motors.poll(timeout=0.0)
        if ws is not None:
            self._wheels, self._wheels_fresh = ws, True

    def _keep_plan(self, plan: FormationPlan) -> None:
        self._pending_plan = plan  # the gate let it through: it is newer than any before it

    def _accepted_plan(self) -> FormationPlan | None:
        plan, self._pending_plan = self._pending_plan, None
        if plan is None:
            return None
        age = self.clock() - plan.stamp  # a plan from the future never gets here: the gate refused it
        if not age <= self.cfg.max_plan_age:  # it aged while the loop was busy
            self.rejections.count(keys.plan(self.cfg.fleet), "plan_stale", f"seq={plan.seq} age_s={age:.3f}")
            return None
        if plan.goal_for(self.robot_id) is not None:
            self.plans_received += 1
        self.last_plan_seq, self.last_plan_stamp = plan.seq, plan.stamp
        return plan

    def _command(self, cmd: FleetCommand) -> None:
        if cmd.robot_id not in ("", self.robot_id):
            return
        age = self.clock() - cmd.stamp
        fresh = -self.cfg.max_clock_skew <= age <= self.cfg.max_command_age
        if cmd.kind is not CommandKind.ESTOP and not fresh:
            reason = "command_future" if age < 0 else "command_stale"
            detail = f"kind={cmd.kind.name} age_s={age:.3f}"
            self.rejections.count(keys.command(self.cfg.fleet), reason, detail)
            return
        log.info("onboard event=command kind=%s age_s=%.3f", cmd.kind.name, age)
        self.core.handle_command(cmd)
        if cmd.kind is CommandKind.ESTOP:
            self._estopped = True
            self.motors.set_velocity(0.0, 0.0)  # now, not at the next scan: the latch holds it from here
        elif cmd.kind is CommandKind.RELEASE:
            self._estopped = False
            if self._fault_latched or not self.motors.armed:
                self._fault_latched = self._arm_pending = False
                self._rearm_refused_logged = False
                self.motors.rearm()

    def _check_faults(self) -> None:
        if self.motors.faulted and not self._fault_latched:
            self._fault_latched = True
            self.core.governor.estop(FAULT_REASON)
            self.motors.set_velocity(0.0, 0.0)  # refused by a faulted driver; kept for a half-faulted bus
            log.error("onboard event=fault faults=%s", "; ".join(self.motors.faults))

    def _arm_when_ready(self, healthy: bool, now_m: float) -> None:
        """Arm at start once the inputs are fresh; re-arm after a watchdog-only fault (module docstring)."""
        if self._arm_pending:
            if healthy and not self._estopped:
                self._arm_pending = False
                self.motors.rearm()
            return
        recoverable = (
            self._fault_latched
            and self.cfg.motors.auto_rearm_watchdog
            and not self._estopped  # a fleet e-stop, before or after the fault, holds
            and self.motors.watchdog_only
        )
        if self.watchdog_rearm.due(now_m, recoverable, healthy):
            log.warning(
                "onboard event=rearm reason=watchdog faults=%r rearms=%d",
                "; ".join(self.motors.faults),
                self.watchdog_rearm.count,
            )
            self._fault_latched = False
            self.core.governor.release()
            self.motors.rearm()
        elif recoverable and self.watchdog_rearm.exhausted(now_m) and not self._rearm_refused_logged:
            self._rearm_refused_logged = True
            log.error(
                "onboard event=rearm_refused rearms=%d window_s=%.0f: latched until a fleet RELEASE",
                self.watchdog_rearm.max_rearms,
                self.watchdog_rearm.window,
            )

    def faults(self) -> tuple[str, ...]:
        found = tuple(self.motors.faults)
        if self.lidar.status == "disconnected":
            found += (f"lidar: {self.lidar.last_error or 'disconnected'}",)
        return tuple(f[:FAULT_CHARS] for f in found)

    def cycle(self, scan: LaserScan | None, plan: FormationPlan | None) -> StepOutput:
        """One core cycle: step, wheels, report, watchdog, status."""
        now = self.clock()
        wheels = self._wheels if self._wheels_fresh else None
        self._wheels_fresh = False
        target = plan.target if plan is not None else None
        if self.ros2_target is not None:
            target = self._ros2_fleet_target() or target
        out = self.core.step(scan, wheels, plan, target, now)
        self.motors.set_velocity(out.left, out.right)
        report = dataclasses.replace(out.report, rearms=self.watchdog_rearm.count, estopped=self._estopped)
        faults = self.faults()
        if self.motors.faulted:
            report = dataclasses.replace(report, mode=RobotMode.FAULT, faults=faults)
        elif faults:
            report = dataclasses.replace(report, faults=faults)
        if self._report_pub is not None:
            self._report_pub.publish(report)
        self.last_report = report
        if self.ros2_face is not None:
            self._hand_ros2(scan, report, out)
        self.cycles += 1
        self.last_output = out
        healthy = self._inputs_fresh(now)
        now_m = time.monotonic()
        self._arm_when_ready(healthy, now_m)
        if self.gate.cycle(healthy, now_m):
            self.notifier.watchdog()
        text = report.mode_text + (f": {report.safety_reason}" if report.safety_reason else "")
        if report.faults:
            text += f" [{'; '.join(report.faults)}]"
        if text != self._status_text:
            self._status_text = text
            self.notifier.status(text)
            log.info("onboard event=mode status=%r", text)
        self._publish_status(report, out, now, healthy)
        self.core.correct_heading()  # off the scan-to-command path: the motors have their command
        return out

    def _hand_ros2(self, scan: LaserScan | None, report: RobotReport, out: StepOutput) -> None:
        odom_pose = self._unanchor.compose(report.pose)  # the report's pose is anchored
        self.ros2_face.hand(self._ros2_state(report.stamp, scan, odom_pose, report.v, report.w, out.v, out.w))

    def _inputs_fresh(self, now: float) -> bool:
        s = self.cfg.core.safety
        scan, odom = self.core.scan_stamp, self.core.odom_stamp
        return (
            scan is not None
            and odom is not None
            and math.isfinite(odom)
            and now - scan <= s.scan_timeout
            and now - odom <= s.odom_timeout
        )

    def _publish_status(self, report: RobotReport, out: StepOutput, now: float, healthy: bool) -> None:
        def age(stamp: float | None) -> float | None:
            return None if stamp is None or not math.isfinite(stamp) else round(now - stamp, 3)

        snapshot = {
            "robot_id": self.robot_id,
            "fleet": self.cfg.fleet,
            "stamp": now,
            "mode": report.mode_text,
            "safety_reason": report.safety_reason,
            "faults": list(report.faults),
            "healthy": healthy,
            "pose": [report.pose.x, report.pose.y, report.pose.theta],
            "v": report.v,
            "w": report.w,
            "command": {"v": out.v, "w": out.w, "left": out.left, "right": out.right},
            "target": None
            if report.target is None
            else {"status": report.target.status.name, "x": report.target.x, "y": report.target.y},
            "plans_received": self.plans_received,
            "plan_seq": self.last_plan_seq,
            "plan_epoch": None if self.inbox.gate.epoch is None else f"{self.inbox.gate.epoch:016x}",
            "plan_age": age(self.last_plan_stamp),
            "scan_age": age(self.core.scan_stamp),
            "odom_age": age(self.core.odom_stamp),
            "lidar": self.lidar.status,
            "motors_armed": self.motors.armed,
            "estopped": self._estopped,
            "rejected": self.rejections.snapshot(),
            "rearms": self.watchdog_rearm.count,
            "cycles": self.cycles,
            "scans": self.reader.count,
        }
        if self.ros2_face is not None:
            snapshot["ros2"] = self.ros2_face.counts()
        with self._status_lock:
            self._status = snapshot

    def status(self) -> dict[str, Any]:
        """The status queryable's answer (sf/<fleet>/status/robot/<id>): a copy of the last cycle's."""
        with self._status_lock:
            return dict(self._status) if self._status else {"robot_id": self.robot_id, "mode": None}


def run_daemon(cfg: RobotConfig) -> int:
    """The whole process: open, loop until SIGTERM/SIGINT, close. Exit code 0 on a clean stop."""
    stop = threading.Event()
    daemon = OnboardDaemon(cfg)

    def on_signal(signum: int, _frame: object) -> None:
        log.info("onboard event=signal signal=%s", signal.Signals(signum).name)
        stop.set()
        daemon.wake.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    watch_parent()  # under the SIL: stop if the harness dies without stopping this process
    try:
        daemon.open()
        daemon.run(stop)
    finally:
        t0 = time.monotonic()
        daemon.close()
        matcher = daemon.core.scan_match
        log.info(
            "onboard event=stopped robot_id=%s close_s=%.3f cycles=%d scan_matches=%d "
            "scan_matches_refused=%d %s%s",
            daemon.robot_id,
            time.monotonic() - t0,
            daemon.cycles,
            matcher.accepted,
            matcher.rejected,
            daemon.rejections.summary(),
            "" if daemon.ros2_face is None else f" ros2={daemon.ros2_face.counts()}",
        )
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
