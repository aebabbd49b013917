"""Faults for the process-level SIL: `KIND@T[:ROBOT][:DURATION]`, injected at T seconds into the measured
run, and the figure each one is judged by (docs/faults.md).

    lidar-unplug, -stall, -garbage  the robot's lidar for DURATION s (default 2)
    can-heartbeat                   the left axis silent on the bus for DURATION s (a loose connector)
    can-busoff                      nothing crosses the robot's bus for DURATION s (see below)
    axis-error                      the left axis trips with MOTOR_FAILED
    release                         `follow-fleet release` (the operator re-arms every robot)
    coordinator-kill                SIGKILL the coordinator, restart it after DURATION s (default 3)
    robot-kill                      SIGKILL the robot's process (a power loss)
    robot-join                      power up a robot that stood dormant in the world and start its process
    link-cut                        the robot's zenoh link to the rest stops for DURATION s (default 4)
    target-occlude                  no lidar sees the target for DURATION s (default 5), as if behind a wall

Bus-off over slcan: python-can's slcan interface reports no controller state (no error frames), so what the
driver sees of an adapter in bus-off is silence from both axes while its transmits go nowhere; `can-busoff`
emulates exactly that. The driver's "bus: bus-off" fault name needs error frames (socketcan).

`parse_fault` is pure; `FaultClock` applies the faults to a running `SilRun` from its own thread, and
`fault_figures` reads the figures from what the run recorded (wheel drive on the emulated bus, reports and
plans seen by the harness's wiretap).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from msgs.geometry import Pose2D
from msgs.messages import FormationPlan, TargetStatus

# A running sim_hil.sil.run.SilRun: that module imports this one, so this one names it only in words.
SilRun = Any

log = logging.getLogger(__name__)

LIDAR = ("lidar-unplug", "lidar-stall", "lidar-garbage")
MOTOR = ("can-heartbeat", "can-busoff", "axis-error")
KINDS = (
    *LIDAR, *MOTOR, "release", "coordinator-kill", "robot-kill", "robot-join", "link-cut", "target-occlude"
)
FLEET_WIDE = ("release", "coordinator-kill", "target-occlude")
DEFAULT_DURATION = {"coordinator-kill": 3.0, "link-cut": 4.0, "target-occlude": 5.0}
MOTOR_FAILED = {"0.5": 0x40, "0.6": 0x40}  # odrive_protocol.AXIS_ERRORS: MOTOR_FAILED / MISSING_INPUT bit
GARBAGE_PERIOD = 0.005  # s between two bursts of garbage bytes
GARBAGE_BYTES = 64  # per burst: about the LD06's own byte rate (47-byte packets at 375 Hz)


@dataclass(frozen=True, slots=True)
class Fault:
    kind: str
    at: float  # s into the measured run
    robot: str = ""  # "" for the fleet-wide kinds
    duration: float = 2.0

    def __str__(self) -> str:
        lasting = self.kind in _CLEARED
        return f"{self.kind}@{self.at:g}" + (f":{self.robot}" if self.robot else "") + (
            f":{self.duration:g}" if lasting else ""
        )


def parse_fault(text: str) -> Fault:
    """'lidar-unplug@5:r1:2' -> Fault. ROBOT defaults to r0 (none for the fleet-wide kinds), DURATION to the
    kind's default. Raises ValueError naming what is wrong."""
    kind, sep, rest = text.partition("@")
    if not sep or kind not in KINDS:
        raise ValueError(f"{text!r}: expected KIND@T[:ROBOT][:DURATION], KIND one of {', '.join(KINDS)}")
    parts = rest.split(":")
    try:
        at = float(parts[0])
    except ValueError:
        raise ValueError(f"{text!r}: T must be seconds, got {parts[0]!r}") from None
    robot, duration = "", DEFAULT_DURATION.get(kind, 2.0)
    for part in parts[1:]:
        try:
            duration = float(part)
        except ValueError:
            robot = part
    if not (math.isfinite(at) and at >= 0.0 and math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"{text!r}: T must be >= 0 and DURATION > 0 (seconds)")
    if kind in FLEET_WIDE:
        if robot:
            raise ValueError(f"{text!r}: {kind} acts on the whole fleet, not on one robot")
    elif not robot:
        robot = "r0"
    return Fault(kind, at, robot, duration)


@dataclass
class Injected:
    """When a fault was applied and cleared (monotonic s; cleared None while it lasts)."""

    fault: Fault
    t: float
    cleared: float | None = None
    note: str = ""


class FaultClock:
    """Applies each fault at its time and clears it after its duration, in its own thread."""

    def __init__(self, sil: SilRun, faults: list[Fault]) -> None:
        self.sil = sil
        self.faults = sorted(faults, key=lambda f: f.at)
        self.applied: list[Injected] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="faults", daemon=True)
        self._rng = np.random.default_rng(0)

    def start(self) -> None:
        if self.faults:
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)

    def _run(self) -> None:
        t0 = self.sil.started_at
        clears: list[tuple[float, Injected]] = []
        pending = list(self.faults)
        while not self._stop.is_set() and (pending or clears):
            now = time.monotonic()
            for when, inj in [c for c in clears if c[0] <= now]:
                clears.remove((when, inj))
                self._clear(inj)
            while pending and t0 + pending[0].at <= now:
                inj = self._apply(pending.pop(0))
                if inj.cleared is None and inj.fault.kind in _CLEARED:
                    clears.append((inj.t + inj.fault.duration, inj))
            self._stop.wait(0.002)

    def _apply(self, f: Fault) -> Injected:
        sil = self.sil
        inj = Injected(f, time.monotonic())
        log.warning("sil event=fault_begin fault=%s", f)
        rig = sil.rigs[sil.ids.index(f.robot)] if f.robot else None
        if f.kind == "lidar-unplug":
            rig.lidar.unplug()
        elif f.kind == "lidar-stall":
            rig.lidar.stall(f.duration)
        elif f.kind == "lidar-garbage":
            rig.lidar.stall(f.duration)
            threading.Thread(target=self._spew, args=(rig, inj), name="garbage", daemon=True).start()
        elif f.kind == "can-heartbeat":
            rig.pair.drop_heartbeats(rig.wheels.left_node, f.duration)
        elif f.kind == "can-busoff":
            for node in (rig.wheels.left_node, rig.wheels.right_node):
                rig.pair.drop_heartbeats(node, f.duration)
        elif f.kind == "axis-error":
            rig.pair.inject_axis_error(rig.wheels.left_node, MOTOR_FAILED[rig.pair.firmware])
            inj.cleared = inj.t
        elif f.kind == "release":
            inj.note = sil.operator("release")
            inj.cleared = time.monotonic()
        elif f.kind == "coordinator-kill":
            sil.killed["coordinator"] = inj.t
            sil.supervisor.kill("coordinator")
        elif f.kind == "robot-kill":
            sil.kill_robot(f.robot)
            inj.cleared = inj.t
        elif f.kind == "robot-join":
            sil.join_robot(f.robot)
            inj.cleared = time.monotonic()
        elif f.kind == "link-cut":
            sil.proxies[f.robot].cut()
        elif f.kind == "target-occlude":
            sil.runner.hide_target(True)
        self.applied.append(inj)
        return inj

    def _clear(self, inj: Injected) -> None:
        f, sil = inj.fault, self.sil
        rig = sil.rigs[sil.ids.index(f.robot)] if f.robot else None
        if f.kind == "lidar-unplug":
            rig.lidar.replug()
        elif f.kind == "coordinator-kill":
            sil.supervisor.stop("coordinator")  # reap the killed one
            sil.killed.pop("coordinator")
            sil.start_coordinator()
        elif f.kind == "link-cut":
            sil.proxies[f.robot].heal()
        elif f.kind == "target-occlude":
            sil.runner.hide_target(False)
        inj.cleared = time.monotonic()  # stall, garbage and CAN silence end by themselves at this time
        log.warning("sil event=fault_end fault=%s", f)

    def _spew(self, rig, inj: Injected) -> None:
        end = inj.t + inj.fault.duration
        while time.monotonic() < end and not self._stop.is_set():
            rig.lidar.inject_garbage(self._rng.integers(0, 256, GARBAGE_BYTES, dtype=np.uint8).tobytes())
            time.sleep(GARBAGE_PERIOD)


_CLEARED = (*LIDAR, "can-heartbeat", "can-busoff", "coordinator-kill", "link-cut", "target-occlude")


def _rounded(x: float | None) -> float | None:
    return None if x is None else round(x, 3)


def fault_figures(sil: SilRun, applied: list[Injected]) -> list[dict[str, Any]]:
    """One dict per applied fault: the fault, and the figures it is judged by (seconds; None = never)."""
    releases = [a.t for a in applied if a.fault.kind == "release"]
    out = []
    for inj in applied:
        f = inj.fault
        row: dict[str, Any] = {"fault": str(f), "kind": f.kind, "robot": f.robot or None}
        if f.kind in LIDAR + MOTOR:
            row.update(_stop_figures(sil, inj, releases))
        elif f.kind == "coordinator-kill":
            row.update(_coordinator_figures(sil, inj))
        elif f.kind in ("robot-kill", "link-cut"):
            left = sil.tap.first_plan(inj.t, lambda p, r=f.robot: r not in p.robot_ids)
            row["left_plan_s"] = _rounded(None if left is None else left[0] - inj.t)
            if f.kind == "link-cut" and inj.cleared is not None:
                back = sil.tap.first_plan(inj.cleared, lambda p, r=f.robot: r in p.robot_ids)
                row["rejoined_plan_s"] = _rounded(None if back is None else back[0] - inj.cleared)
        elif f.kind == "robot-join":
            joined = sil.tap.first_plan(inj.t, lambda p, r=f.robot: r in p.robot_ids)
            row["joined_plan_s"] = _rounded(None if joined is None else joined[0] - inj.t)
            row["robots_in_plan"] = None if joined is None else list(joined[1].robot_ids)
        elif f.kind == "release":
            row["result"] = inj.note
        elif f.kind == "target-occlude":
            row.update(_occlusion_figures(sil, inj))
        out.append(row)
    return out


def _stop_figures(sil: SilRun, inj: Injected, releases: list[float]) -> dict[str, Any]:
    """Lidar: time to zero drive, time to drive again after the lidar returns. Motors: time to zero drive,
    whether it held until the next release, time to drive after it, the fault names the robot reported."""
    f = inj.fault
    i = sil.ids.index(f.robot)
    pair = sil.rigs[i].pair
    moving_before = pair.moving_after(inj.t - 0.5, inj.t) is not None
    if f.kind in LIDAR:
        end = inj.cleared if inj.cleared is not None else math.inf
        stopped = pair.stopped_at(inj.t, end)
        resumed = None if inj.cleared is None else pair.moving_after(inj.cleared)
        return {
            "moving_before": moving_before,
            "stop_s": _rounded(None if stopped is None else stopped - inj.t),
            "scan_periods_to_stop": None if stopped is None else round((stopped - inj.t) / 0.1, 1),
            "resume_s": _rounded(None if resumed is None else resumed - inj.cleared),
        }
    release = next((r for r in releases if r > inj.t), None)
    end = release if release is not None else math.inf
    stopped = pair.stopped_at(inj.t, end)
    resumed = None if release is None else pair.moving_after(release)
    return {
        "moving_before": moving_before,
        "stop_s": _rounded(None if stopped is None else stopped - inj.t),
        "held_until_release": stopped is not None,
        "faults_reported": sil.tap.faults_seen(f.robot, inj.t, end),
        "resume_after_release_s": _rounded(None if resumed is None else resumed - release),
    }


def _coordinator_figures(sil: SilRun, inj: Injected) -> dict[str, Any]:
    """Per robot: how long after its plan went stale (last plan's stamp + plan_timeout) it reported
    FOLLOW_LOCAL, and how long after the restart it reported FOLLOW_PLAN again."""
    from msgs.messages import RobotMode

    timeout = sil.plan_timeout
    fallback, replan = {}, {}
    for rid in sil.alive_ids(inj.t):
        last = sil.tap.last_plan_stamp_before(inj.cleared if inj.cleared is not None else math.inf)
        local = sil.tap.first_mode(rid, inj.t, RobotMode.FOLLOW_LOCAL)
        fallback[rid] = _rounded(None if local is None or last is None else local[1] - (last + timeout))
        if inj.cleared is not None:
            back = sil.tap.first_mode(rid, inj.cleared, RobotMode.FOLLOW_PLAN)
            replan[rid] = _rounded(None if back is None else back[0] - inj.cleared)
    return {"fallback_after_stale_s": fallback, "replan_after_restart_s": replan}


def _occlusion_figures(sil: SilRun, inj: Injected) -> dict[str, Any]:
    """While the target is hidden: the plans' target status as it changed (s after the occlusion began), the
    longest stretch without a plan, each robot's modes and its stops on stale data (a stale target among
    them). After it: how long until the first plan, and each robot's first report, whose target is TRACKING
    again; how far the last plan's target lies from where the true target was at the plan's stamp (the
    world runs on while the plan travels and the run stops: on a loaded machine the target walks a metre
    in that time), the robots' odometry drift included; and per robot, the error of its last estimate
    relative to itself, which leaves the drift out."""
    end = inj.cleared if inj.cleared is not None else time.monotonic()
    during = [(a, p) for a, p in sil.tap.plans_since(inj.t) if a < end]
    changes: list[list] = []
    for a, p in during:
        if not changes or changes[-1][0] != p.target.status.name:
            changes.append([p.target.status.name, _rounded(a - inj.t)])
    arrivals = [inj.t] + [a for a, _ in during] + [end]
    back = None if inj.cleared is None else sil.tap.first_plan(
        inj.cleared, lambda p: p.target.status is TargetStatus.TRACKING
    )
    robots = sil.alive_ids(inj.t)
    stale = sil.tap.stale_stops_between(inj.t, end)
    # the last plan stamped while the world ran (the coordinator plans on while the run stops)
    latest, truth = next(((p, t) for _, p in reversed(sil.tap.plans_since(inj.t))
                          if (t := sil.runner.truth_at(p.stamp)) is not None), (None, None))
    return {
        "plans_during": len(during),
        "max_plan_gap_s": _rounded(float(np.diff(arrivals).max())),
        "plan_status_changes": changes,
        "robot_modes_during": {
            rid: sorted({m.name for m in sil.tap.modes_between(rid, inj.t, end)}) for rid in robots
        },
        "stale_stops_during": {rid: sorted({r for _, i, r in stale if i == rid}) for rid in robots},
        "reacquire_plan_s": _rounded(None if back is None else back[0] - inj.cleared),
        "reacquire_report_s": {rid: _reacquired(sil, rid, inj.cleared) for rid in robots},
        "end_target_error_m": None if truth is None else round(
            float(np.hypot(latest.target.x - truth[0][0], latest.target.y - truth[0][1])), 3
        ),
        "end_relative_error_m": {rid: _relative_error(sil, rid, inj.cleared) for rid in robots},
        "end_plan_error_seen_from_m": (
            {} if truth is None else _plan_errors_seen_from(sil, latest, truth, robots)
        ),
    }


def _seen_from(reported: Pose2D, said_xy: np.ndarray, true_pose: np.ndarray, true_xy: np.ndarray) -> float:
    """How far `said_xy` (fleet frame) lies from the truth, both seen from the robot: its offset from the
    robot's reported pose, in the reported heading, against the true target's offset from the true pose,
    in the true heading. The robot's odometry drift cancels."""
    said = reported.inverse().apply(said_xy)[0]
    true = Pose2D(*true_pose).inverse().apply(true_xy)[0]
    return round(float(np.hypot(*(said - true))), 3)


def _plan_errors_seen_from(sil: SilRun, plan: FormationPlan, truth: tuple[np.ndarray, np.ndarray],
                           robots: list[str]) -> dict[str, float]:
    """Per robot: how far the plan's target lies from the true target (`truth`, at the plan's stamp) when
    both are seen from that robot's report nearest the plan's stamp (`_seen_from`). The fleet frame is each
    robot's odometry, anchored at its start pose, so the plan's target carries the robots' drift; seen from a
    robot whose drift the fused estimate shares, it is the fleet's own error. A plan that follows a
    pedestrian is off as seen from every robot."""
    target, poses = truth
    out = {}
    for rid in robots:
        reports = sil.tap.recent_reports(rid)
        if not reports:
            continue
        rep = min(reports, key=lambda r: abs(r.stamp - plan.stamp))
        if abs(rep.stamp - plan.stamp) <= 0.2:
            out[rid] = _seen_from(rep.pose, plan.target.position, poses[sil.ids.index(rid)], target)
    return out


def _relative_error(sil: SilRun, robot_id: str, since: float | None) -> float | None:
    """How far the robot's last TRACKING estimate (stamped after monotonic `since`, while the world ran) puts
    the target from where it truly was, seen from the robot (`_seen_from`). Its odometry's drift cancels; a
    pedestrian taken for the target does not. None: no such report."""
    if since is None:
        return None
    i = sil.ids.index(robot_id)
    since_unix = time.time() - (time.monotonic() - since)
    for rep in reversed(sil.tap.recent_reports(robot_id)):
        if rep.stamp < since_unix:
            break
        if rep.target is None or rep.target.status is not TargetStatus.TRACKING:
            continue
        truth = sil.runner.truth_at(rep.stamp)
        if truth is None:
            continue
        target, robots = truth
        return _seen_from(rep.pose, rep.target.position, robots[i], target)
    return None


def _reacquired(sil: SilRun, robot_id: str, t: float | None) -> float | None:
    """Seconds from t to the robot's first report whose target turned TRACKING (None: never, or no t)."""
    a = None if t is None else sil.tap.first_target_status(robot_id, t, TargetStatus.TRACKING)
    return _rounded(None if a is None else a - t)
