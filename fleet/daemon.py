"""`follow-fleet run`: the coordinator process, the imperative shell around fleet.core.FleetCore.

One zenoh session. zenoh's callback threads only store: the latest report per robot, joins and leaves
(liveliness), fleet commands seen; a fleet command is also relayed at once to every robot linked here
(fleet.command_relay), so an operator linked to the coordinator alone reaches the whole fleet. The main
thread runs the plan loop at `plan_rate`: the members' latest reports -> FleetCore.step(reports, now) -> the
FormationPlan on sf/<fleet>/plan -> the recording -> systemd.
A robot whose token vanishes wakes the loop, so the next plan, made at once, leaves it out.

The recording (--record, --foxglove) is written on a thread of its own (fleet.record_queue): a cycle hands
over what it saw and decided (the new reports and commands, the plan and its PlanSnapshot, the status inputs)
and goes on; the writer turns them into Foxglove messages and the MCAP. Its queue holds RECORD_QUEUE cycles;
when the writer falls that far behind the oldest cycle is dropped, counted in the status answer under
"recording" ({"queued", "written", "dropped", "errors"}) and logged. On the way out the queue is drained for
at most RECORD_DRAIN s (systemd's TimeoutStopSec is 5 s).

Membership: a robot is planned for while it holds its liveliness token and its last valid report is younger
than `robot_lease`. A report is valid when it decodes within `limits` (msgs.validate), comes from its robot's
own key, is stamped at most `max_clock_skew` s ahead and `robot_lease` s behind the coordinator's clock, and
is not older than the one kept; anything else is counted in `rejections` by key and reason, and a bad report
marks its robot `invalid` in the status for a lease. Stamps are UNIX time (robots are NTP-synchronised).
With `[ros2] enabled` each plan also goes to the ROS 2 face's own thread (ros2face.coordinator).

SIGTERM and SIGINT wake the loop, which stops, withdraws the token and closes the session.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import secrets
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import zenoh

from fleet.command_relay import CommandRelay
from fleet.core import FleetCore, PlanSnapshot
from fleet.fleet_config import CoordinatorConfig
from fleet.record_queue import RecordQueue
from fleet.status_schema import status_snapshot
from msgs import keys, validate
from msgs.errors import DecodeError
from msgs.messages import CommandKind, FleetCommand, FormationPlan, RobotReport, TargetEstimate, TargetStatus
from msgs.parent_watch import watch_parent
from msgs.rejections import Rejections
from msgs.transport_security import require_secure
from msgs.zenoh_session import (
    RobotPresence,
    TypedPublisher,
    TypedSubscriber,
    declare_alive,
    open_session,
    serve_json,
)
from onboard.sd_notify import SystemdNotifier, WatchdogGate

log = logging.getLogger(__name__)

_PENDING_MAX = 10_000  # reports / commands queued for the recording between two cycles; older ones dropped
RECORD_QUEUE = 50  # cycles waiting for the recording's writer (5-10 s; a cycle's snapshot is ~0.25 MB)
RECORD_DRAIN = 2.0  # s: the longest the recording's writer is given at shutdown to write what is queued
ERROR_LOG_EVERY = 10.0  # s: a cycle that keeps failing logs its traceback this often, not every cycle


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class _Cycle:
    """What one cycle hands the recording: immutable values, turned into messages on the writer thread."""

    now: float
    reports: list[RobotReport]  # new since the last cycle
    commands: list[FleetCommand]  # seen since the last cycle
    plan: FormationPlan | None
    snapshot: PlanSnapshot | None  # what `plan` was made from (FleetCore.last)
    status: Callable[[], dict[str, Any]]  # the status snapshot at the end of the cycle


def members(alive: Iterable[str], reports: Mapping[str, RobotReport], now: float,
            lease: float) -> list[RobotReport]:
    """The reports to plan with: robots holding a token whose last report is at most `lease` s old."""
    alive = set(alive)
    return [r for rid, r in sorted(reports.items()) if rid in alive and now - r.stamp <= lease]


class Coordinator:
    """The coordinator on an open zenoh `session`. `run(stop)` plans until `stop` is set; `close()` withdraws
    everything it declared (the session stays open: it belongs to the caller).

    `fleet_log` (fleet.recording.FleetLog) receives everything seen and decided, for --record/--foxglove, on
    the recording's own thread, and so does `ros2_log` (fleet.recording.Ros2Log); `record_queue` cycles wait
    for them at most. `close()` drains them.
    """

    def __init__(self, cfg: CoordinatorConfig, session: zenoh.Session, fleet_log: Any = None,
                 notifier: SystemdNotifier | None = None, record_queue: int = RECORD_QUEUE,
                 ros2_log: Any = None) -> None:
        self.cfg = cfg
        self.epoch = secrets.randbits(64)  # plans of this run; a robot tells a restarted coordinator by it
        self.core = FleetCore(cfg.core, self.epoch)
        self.fleet_log = fleet_log
        self._logs = [sink for sink in (fleet_log, ros2_log) if sink is not None]
        self._recording = None if not self._logs else RecordQueue(self._write, record_queue)
        self.notifier = notifier if notifier is not None else SystemdNotifier(None)
        self._watchdog = WatchdogGate(self.notifier.watchdog_interval)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._reports: dict[str, RobotReport] = {}
        self._pending_reports: deque[RobotReport] = deque(maxlen=_PENDING_MAX)
        self._pending_commands: deque[FleetCommand] = deque(maxlen=_PENDING_MAX)
        self.rejections = Rejections()
        self._invalid: dict[str, tuple[str, float]] = {}  # robot id -> (why its report was refused, when)
        self._plan: FormationPlan | None = None
        self._target: TargetEstimate | None = None
        self._status_text = ""
        self.cycles = 0
        self.errors = 0
        self._error_logged_at = -math.inf

        fleet = cfg.fleet
        self._plan_pub = TypedPublisher(session, keys.plan(fleet))
        self._presence = RobotPresence(session, fleet, on_leave=self._on_leave)
        self._report_sub = TypedSubscriber(session, keys.all_reports(fleet), RobotReport, self._on_report,
                                           cfg.limits, self.rejections, self._on_bad_report)
        self._command_sub = TypedSubscriber(session, keys.command(fleet), FleetCommand, self._on_command,
                                            cfg.limits, self.rejections)
        self._relay = CommandRelay(session, fleet)
        self._status = serve_json(session, keys.coordinator_status(fleet), self.status)
        self._token = declare_alive(session, keys.coordinator_alive(fleet))
        self._ros2 = None
        if cfg.ros2.enabled:
            from ros2face.coordinator import CoordinatorFace  # rosbags, with the `fleet` extra

            self._ros2 = CoordinatorFace(session, cfg.ros2)
        log.info("coordinator up fleet=%s mode=%s plan_rate_hz=%.1f robot_lease_s=%.2f epoch=%016x", fleet,
                 self.core.mode, cfg.plan_rate, cfg.robot_lease, self.epoch)

    # zenoh threads: store and return.

    def _on_report(self, key: str, report: RobotReport) -> None:
        """Keep a robot's newest valid report: from its own key, stamped within the clock tolerance, and
        never one that is older than the report kept (a late duplicate must not mask a newer one)."""
        try:
            key_id = keys.robot_id_from_key(key)
        except ValueError:
            key_id = None
        if key_id != report.robot_id:  # a robot reports only for itself: its id is in its key
            self.rejections.count(key, "id_mismatch", f"robot_id={report.robot_id}")
            return
        try:
            validate.check_stamp("RobotReport", report.stamp, time.time(), self.cfg.max_clock_skew,
                                 self.cfg.robot_lease)
        except DecodeError as exc:
            self._on_bad_report(key, exc)
            self.rejections.count(key, exc.reason, str(exc))
            return
        with self._lock:
            kept = self._reports.get(report.robot_id)
            if kept is None and len(self._reports) >= self.cfg.limits.max_robots:
                refused = "too_many_robots"
            elif kept is not None and report.stamp < kept.stamp:
                refused = "out_of_order"
            else:
                refused = None
                self._reports[report.robot_id] = report
                if self._recording is not None:
                    self._pending_reports.append(report)
        if refused is not None:
            self.rejections.count(key, refused, f"robot_id={report.robot_id} stamp={report.stamp:.3f}")

    def _on_bad_report(self, key: str, error: DecodeError) -> None:
        """A report under a robot's key that did not decode or validate: the status marks that robot invalid
        for a lease (at most max_robots ids are kept)."""
        try:
            robot_id = keys.robot_id_from_key(key)
        except ValueError:
            return
        with self._lock:
            if robot_id in self._invalid or len(self._invalid) < self.cfg.limits.max_robots:
                self._invalid[robot_id] = (str(error)[:120], time.time())

    def _on_leave(self, _robot_id: str) -> None:
        self._wake.set()

    def _on_command(self, key: str, command: FleetCommand) -> None:
        if command.kind is not CommandKind.ESTOP:  # a stop is relayed whatever its stamp
            try:
                validate.check_stamp("FleetCommand", command.stamp, time.time(), self.cfg.max_clock_skew,
                                     self.cfg.max_command_age)
            except DecodeError as exc:
                self.rejections.count(key, exc.reason, f"kind={command.kind.name} {exc}")
                return
        relayed = self._relay.offer(command)  # first: a stop must not wait for the log line
        log.info("fleet command seen kind=%s robot_id=%s x=%.2f y=%.2f relayed=%s", command.kind.name,
                 command.robot_id or "*", command.x, command.y, relayed)
        if self._recording is not None:
            with self._lock:
                self._pending_commands.append(command)

    def status(self) -> dict[str, Any]:
        """The status snapshot (fleet.operator schema), with the recording's counts under "recording" while
        there is one. Thread-safe: the queryable calls it."""
        status = self._deferred_status()()
        if self._recording is not None:
            status["recording"] = self._recording.counts()
        if self._ros2 is not None:
            status["ros2"] = self._ros2.counts()
        return status

    def _deferred_status(self) -> Callable[[], dict[str, Any]]:
        """The status snapshot as of now, to be built later (on whichever thread needs it)."""
        now = time.time()
        with self._lock:
            lease = self.cfg.robot_lease
            invalid = {rid: why for rid, (why, at) in self._invalid.items() if now - at <= lease}
            return functools.partial(status_snapshot, self.cfg.fleet, now, self.core.mode,
                                     self._presence.alive(), dict(self._reports), self._plan, self._target,
                                     epoch=self.epoch, rejected=self.rejections.snapshot(), invalid=invalid)

    @property
    def malformed(self) -> dict[str, int]:
        """Messages refused so far, per source key (the reasons are in `rejections`)."""
        return self.rejections.snapshot()["by_key"]

    # The loop.

    def wake(self) -> None:
        self._wake.set()

    def run(self, stop: threading.Event) -> None:
        """Plan every 1 / plan_rate s until `stop` is set (and `wake()` called, or the next tick)."""
        self.notifier.ready(self._describe())
        period = self.cfg.plan_period
        next_tick = time.monotonic()
        while not stop.is_set():
            self.cycle()
            next_tick = max(next_tick + period, time.monotonic())
            self._wake.wait(max(0.0, next_tick - time.monotonic()))
            self._wake.clear()
        self.notifier.stopping()

    def cycle(self) -> FormationPlan | None:
        """One plan from the members' latest reports at the current time; published if there is one."""
        now = time.time()
        with self._lock:
            alive = self._presence.alive()
            self._forget(now, alive)
            planned = members(alive, self._reports, now, self.cfg.robot_lease)
            new_reports = list(self._pending_reports)
            commands = list(self._pending_commands)
            self._pending_reports.clear()
            self._pending_commands.clear()
        try:
            plan = self.core.step(planned, now)
            if plan is not None:
                self._plan_pub.publish(plan)
        except Exception:  # a bug must not end the process nor the next cycle; no watchdog ping for this one
            self.errors += 1
            self._log_error(f"plan failed cycle={self.cycles} robots={len(planned)}")
            return None
        with self._lock:
            self._plan = plan if plan is not None else self._plan
            self._target = self._target_state(plan, now)
        self.cycles += 1
        if self._ros2 is not None and plan is not None:
            self._hand_ros2(plan)
        if self._recording is not None:
            snapshot = self.core.last if plan is not None else None
            self._recording.put(_Cycle(now, new_reports, commands, plan, snapshot, self._deferred_status()))
        if self._watchdog.cycle(True, time.monotonic()):
            self.notifier.watchdog()
        text = self._describe()
        if text != self._status_text:
            self.notifier.status(text)
            self._status_text = text
        return plan

    def _hand_ros2(self, plan: FormationPlan) -> None:
        from ros2face.coordinator import PlanState

        snap, grid = self.core.last, self.core.field.grid
        self._ros2.hand(PlanState(plan.stamp, snap.target_pose, plan.goals, snap.occupancy, grid.resolution,
                                  grid.half))

    def _log_error(self, what: str) -> None:
        """The traceback the first time and then once per ERROR_LOG_EVERY s (a cycle is 0.1-0.2 s)."""
        now = time.monotonic()
        if now - self._error_logged_at >= ERROR_LOG_EVERY:
            self._error_logged_at = now
            log.exception("%s errors=%d", what, self.errors)

    def _forget(self, now: float, alive: frozenset[str]) -> None:
        """Drop robots without a token whose last report is older than forget_after from the status, and
        invalid marks older than a lease."""
        for robot_id, report in list(self._reports.items()):
            if robot_id not in alive and now - report.stamp > self.cfg.forget_after:
                del self._reports[robot_id]
        for robot_id, (_why, at) in list(self._invalid.items()):
            if now - at > self.cfg.robot_lease:
                del self._invalid[robot_id]

    def _target_state(self, plan: FormationPlan | None, now: float) -> TargetEstimate | None:
        if plan is not None:
            return plan.target
        last = self.core.fusion.last_measured
        if self._target is not None and (last is None or now - last > self.cfg.core.fusion.lost_timeout):
            return dataclasses.replace(self._target, status=TargetStatus.LOST)
        return self._target

    def _write(self, cycle: _Cycle) -> None:
        """On the recording's thread: one cycle into each log (the field's geometry is fixed)."""
        status = cycle.status()
        for fleet_log in self._logs:
            fleet_log.reports(cycle.reports, cycle.now)
            for command in cycle.commands:
                fleet_log.command(command, cycle.now)
            if cycle.plan is not None:
                fleet_log.plan_from(cycle.plan, cycle.snapshot, self.core.field, cycle.now)
            fleet_log.status(status, cycle.now)

    def _describe(self) -> str:
        plan = self._plan
        target = "none" if self._target is None else self._target.status.name
        robots = len(plan.robot_ids) if plan is not None else 0
        seq = plan.seq if plan is not None else "-"
        return f"mode={self.core.mode} planned={robots} alive={len(self._presence.alive())} plan={seq} " \
               f"target={target}"

    def close(self) -> None:
        """Withdraw the token first (robots see the coordinator go at once), then everything else; last, let
        the recording write what is queued (for at most RECORD_DRAIN s)."""
        self._token.undeclare()
        self._status.undeclare()
        self._command_sub.close()
        self._relay.close()
        self._report_sub.close()
        self._presence.close()
        self._plan_pub.close()
        if self._ros2 is not None:
            self._ros2.close()
        if self._recording is not None:
            self._recording.close(RECORD_DRAIN)


def open_sinks(cfg: CoordinatorConfig, record: str | Path | None, foxglove_port: int | None,
               foxglove_host: str) -> tuple[Any, Any, Any, Any]:
    """(fleet_log, its MCAP writer, the live view's server, ros2_log), each None where not asked for: the
    Foxglove log feeds the file (`record` unless `[ros2] record = "ros2"`) and the live view
    (`foxglove_port`); the ROS 2 log writes `record` (`"ros2"`) or beside it (`"both"`)."""
    fleet_log = writer = server = ros2_log = None
    schemas = cfg.ros2.record
    foxglove_file = record is not None and schemas != "ros2"
    if foxglove_file or foxglove_port is not None:
        from fleet.recording import FleetLog  # the `fleet` extra; robots never need it
        from fleet.recording import record as open_record

        fleet_log = FleetLog()
        if foxglove_file:
            writer = open_record(fleet_log, record)
            log.info("recording path=%s schemas=foxglove", record)
        if foxglove_port is not None:
            from fleet.foxglove_live import serve

            server = serve(fleet_log, foxglove_port, foxglove_host)
    if record is not None and schemas != "foxglove":
        from fleet.recording import Ros2Log, ros2_path

        path = ros2_path(record) if schemas == "both" else Path(record)
        ros2_log = Ros2Log(path)
        log.info("recording path=%s schemas=ros2", path)
    return fleet_log, writer, server, ros2_log


def main(cfg: CoordinatorConfig, record: str | Path | None = None, foxglove_port: int | None = None,
         foxglove_host: str = "127.0.0.1") -> int:
    """The process: signals, session, coordinator, recording and live view; returns the exit status.
    Raises ConfigError, before anything starts, without TLS and access control (msgs.transport_security)."""
    require_secure(cfg.zenoh, "follow-fleet run", "coordinator")
    stop = threading.Event()
    fleet_log, writer, server, ros2_log = open_sinks(cfg, record, foxglove_port, foxglove_host)
    notifier = SystemdNotifier.from_env()
    coordinator: Coordinator | None = None

    def on_signal(signum: int, _frame: object) -> None:
        log.info("signal=%s: stopping", signal.Signals(signum).name)
        stop.set()
        if coordinator is not None:
            coordinator.wake()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    watch_parent()  # under the SIL: stop if the harness dies without stopping this process
    try:
        with open_session(cfg.zenoh) as session:
            coordinator = Coordinator(cfg, session, fleet_log, notifier, ros2_log=ros2_log)
            try:
                coordinator.run(stop)
            finally:
                coordinator.close()
        ros2 = "" if coordinator._ros2 is None else f" ros2={coordinator._ros2.counts()}"
        log.info("coordinator stopped cycles=%d errors=%d %s%s", coordinator.cycles, coordinator.errors,
                 coordinator.rejections.summary(), ros2)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if writer is not None:
            writer.close()
        if ros2_log is not None:
            ros2_log.close()
        if server is not None:
            server.stop()
        notifier.close()
    return 0
