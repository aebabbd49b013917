"""The coordinator's status answer: made by `status_snapshot`, checked by `check_status`.

The coordinator answers sf/<fleet>/status/coordinator with `status_snapshot(...)` as JSON; `check_status`
checks what the operator gets (fleet.operator.StatusReader), fleet.status_screen shows it. Both ends use
this file, so the schema cannot drift between them:

    {"fleet": str, "stamp": float (coordinator UNIX time), "mode": "potential" | "fixed" | "single",
     "plan_seq": int | null, "plan_age": float s | null,
     "epoch": 16 hex digits (the coordinator's plan epoch) | null,
     "rejected": {"by_reason": {reason: int}, "by_key": {key: int}} (messages the coordinator refused),
     "robots": [{"id": str, "alive": bool (holds its liveliness token),
                 "mode": RobotReport.mode_text ("FOLLOW_PLAN", "ESTOP+FAULT", ...) | null,
                 "invalid": why its last report was rejected | null,
                 "health": "ok" | what is wrong ("invalid report: ..." first when invalid),
                 "report_age": float s | null,
                 "pose": [x m, y m, theta rad] | null, "goal": [x m, y m] | null,
                 "rearms": int | null (motor watchdog trips the robot recovered from by itself)}],
                (live robots first, by id, then the others, by id)
     "target": {"status": TargetStatus name, "x", "y" m, "vx", "vy" m/s, "age": float s} | null,
     "recording": {"queued", "written", "dropped", "errors": int} (only while --record/--foxglove is on)}

A coordinator older than "epoch", "rejected" and "invalid" sends none of them: `check_status` reads them as
null / empty. Ages are computed on the coordinator's clock, so the operator's own clock never enters.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from msgs.messages import FormationPlan, RobotMode, RobotReport, TargetEstimate


class StatusError(ValueError):
    """A coordinator status that does not follow the schema above; the message names the field."""


# -- the coordinator's side ---------------------------------------------------------------------------------

def _health(report: RobotReport | None, alive: bool, invalid: str | None) -> str:
    problems = [] if invalid is None else [f"invalid report: {invalid}"]
    if not alive:
        problems.append("gone (no liveliness token)")
    elif report is None:
        problems.append("no report yet")
    else:
        if report.estopped or report.mode is RobotMode.ESTOP:
            problems.append("estop")
        if report.mode is RobotMode.FAULT:
            problems.append("fault")
        problems.extend(report.faults)
        if report.safety_reason:
            problems.append(report.safety_reason)
    return ", ".join(problems) if problems else "ok"


def _age(now: float, stamp: float) -> float:
    return round(max(0.0, now - stamp), 3)


def _rejected(rejected: Mapping[str, Mapping[str, int]] | None) -> dict[str, dict[str, int]]:
    rejected = rejected or {}
    return {part: {str(k): int(v) for k, v in (rejected.get(part) or {}).items()}
            for part in ("by_reason", "by_key")}


def status_snapshot(fleet: str, now: float, mode: str, alive: Iterable[str],
                    reports: Mapping[str, RobotReport], plan: FormationPlan | None,
                    target: TargetEstimate | None, *, epoch: int | None = None,
                    rejected: Mapping[str, Mapping[str, int]] | None = None,
                    invalid: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The coordinator's status (schema in the module docstring). Pure: `now` is the coordinator's time.

    `rejected`: {"by_reason": {reason: count}, "by_key": {key: count}}; `invalid`: robot id -> why its
    last report was rejected."""
    alive = set(alive)
    invalid = dict(invalid or {})
    robots = []
    for robot_id in sorted(alive | set(reports) | set(invalid), key=lambda rid: (rid not in alive, rid)):
        report = reports.get(robot_id)
        goal = None if plan is None else plan.goal_for(robot_id)
        robots.append({
            "id": robot_id,
            "alive": robot_id in alive,
            "mode": None if report is None else report.mode_text,
            "invalid": invalid.get(robot_id),
            "health": _health(report, robot_id in alive, invalid.get(robot_id)),
            "report_age": None if report is None else _age(now, report.stamp),
            "pose": None if report is None else [report.pose.x, report.pose.y, report.pose.theta],
            "goal": None if goal is None else [float(goal[0]), float(goal[1])],
            "rearms": None if report is None else report.rearms,
        })
    return {
        "fleet": fleet,
        "stamp": now,
        "mode": mode,
        "plan_seq": None if plan is None else plan.seq,
        "plan_age": None if plan is None else _age(now, plan.stamp),
        "epoch": None if epoch is None else f"{epoch:016x}",
        "rejected": _rejected(rejected),
        "robots": robots,
        "target": None if target is None else {
            "status": target.status.name, "x": target.x, "y": target.y, "vx": target.vx, "vy": target.vy,
            "age": _age(now, target.stamp)},
    }


# -- checking what came over the wire -----------------------------------------------------------------------

def _need(where: str, value: Any, kinds: tuple[type, ...], optional: bool = False) -> Any:
    if value is None and optional:
        return None
    # bool is an int in Python; in this schema it is only ever its own type.
    ok = (bool in kinds) if isinstance(value, bool) else isinstance(value, kinds)
    if not ok or (isinstance(value, float) and not math.isfinite(value)):
        names = "/".join(k.__name__ for k in kinds) + (" or null" if optional else "")
        raise StatusError(f"status.{where}: expected {names}, got {value!r}")
    return value


def _numbers(where: str, value: Any, n: int) -> None:
    if value is None:
        return
    if not isinstance(value, list) or len(value) != n:
        raise StatusError(f"status.{where}: expected {n} numbers or null, got {value!r}")
    for i, v in enumerate(value):
        _need(f"{where}[{i}]", v, (int, float))


def _counts(where: str, value: Any) -> dict[str, int]:
    _need(where, value, (dict,))
    for name, count in value.items():
        _need(f"{where}[{name!r}]", count, (int,))
    return value


def check_status(status: Any) -> dict[str, Any]:
    """`status` if it follows the schema, with what an older coordinator leaves out filled in ("epoch" and
    every robot's "invalid" null, "rejected" empty); StatusError naming the first bad field otherwise."""
    if not isinstance(status, dict):
        raise StatusError(f"status: expected an object, got {type(status).__name__}")
    _need("fleet", status.get("fleet"), (str,))
    _need("stamp", status.get("stamp"), (int, float))
    _need("mode", status.get("mode"), (str,))
    _need("plan_seq", status.get("plan_seq"), (int,), optional=True)
    _need("plan_age", status.get("plan_age"), (int, float), optional=True)
    epoch = _need("epoch", status.get("epoch"), (str,), optional=True)
    if epoch is not None and (len(epoch) != 16 or any(c not in "0123456789abcdef" for c in epoch)):
        raise StatusError(f"status.epoch: expected 16 hex digits or null, got {epoch!r}")
    rejected = _need("rejected", status.get("rejected", {}), (dict,))
    rejected = {part: _counts(f"rejected.{part}", rejected.get(part, {})) for part in ("by_reason", "by_key")}
    robots = _need("robots", status.get("robots"), (list,))
    checked = []
    for i, robot in enumerate(robots):
        where = f"robots[{i}]"
        _need(where, robot, (dict,))
        _need(f"{where}.id", robot.get("id"), (str,))
        _need(f"{where}.alive", robot.get("alive"), (bool,))
        _need(f"{where}.mode", robot.get("mode"), (str,), optional=True)
        _need(f"{where}.invalid", robot.get("invalid"), (str,), optional=True)
        _need(f"{where}.health", robot.get("health"), (str,))
        _need(f"{where}.report_age", robot.get("report_age"), (int, float), optional=True)
        _numbers(f"{where}.pose", robot.get("pose"), 3)
        _numbers(f"{where}.goal", robot.get("goal"), 2)
        _need(f"{where}.rearms", robot.get("rearms"), (int,), optional=True)
        checked.append({**robot, "invalid": robot.get("invalid")})
    target = _need("target", status.get("target"), (dict,), optional=True)
    if target is not None:
        _need("target.status", target.get("status"), (str,))
        for name in ("x", "y", "vx", "vy", "age"):
            _need(f"target.{name}", target.get(name), (int, float))
    return {**status, "epoch": epoch, "rejected": rejected, "robots": checked}
