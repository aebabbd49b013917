"""The coordinator's status (fleet.status_schema) as one screen of text, no line over WIDTH columns."""

from __future__ import annotations

import math
import unicodedata
from collections.abc import Mapping
from typing import Any

WIDTH = 100  # columns of every line render_status writes
MODE_WIDTH = 13  # "ESTOP+STOPPED"


def _columns(ch: str) -> int:
    if unicodedata.combining(ch):
        return 0
    return 2 if unicodedata.east_asian_width(ch) in "WF" else 1


def _width(text: str) -> int:
    return sum(_columns(c) for c in text)


def clip(text: str, width: int = WIDTH) -> str:
    """`text` on one line of at most `width` terminal columns: characters that are not printable (a newline
    or an escape sequence from a robot's fault text) become "?", and what does not fit is cut, marked "…"."""
    text = "".join(c if c.isprintable() else "?" for c in text)
    if _width(text) <= width:
        return text
    out, used = [], 0
    for c in text:
        used += _columns(c)
        if used > width - 1:
            break
        out.append(c)
    return "".join(out) + "…"


def fmt(value: float | None, spec: str, unit: str = "") -> str:
    return "-" if value is None else f"{value:{spec}}{unit}"


def _rejected_line(rejected: Mapping[str, Mapping[str, int]]) -> str:
    by_reason, by_key = rejected.get("by_reason", {}), rejected.get("by_key", {})
    total = sum(by_reason.values()) or sum(by_key.values())
    if not total:
        return "rejected: none"

    def most(counts: Mapping[str, int]) -> str:
        return ", ".join(f"{k} {n}" for k, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))

    keys_part = f"; from {most(by_key)}" if by_key else ""
    return clip(f"rejected: {total} ({most(by_reason)}{keys_part})")


def _robot_row(r: Mapping[str, Any]) -> list[str]:
    pose = "-" if r["pose"] is None else "({:.2f}, {:.2f}, {:.2f})".format(*r["pose"])
    goal = "-" if r["goal"] is None else "({:.2f}, {:.2f})".format(*r["goal"])
    row = (f"  {clip(r['id'], 12):<12} {'yes' if r['alive'] else 'no':<5} {r['mode'] or '-':<{MODE_WIDTH}} "
           f"{fmt(r['report_age'], '.2f', ' s'):>7}  {pose:<23} {goal:<16} {fmt(r.get('rearms'), 'd'):>7}")
    beside = f"{row}  {r['health']}"
    if _width(beside) <= WIDTH:
        return [clip(beside)]
    return [clip(row), clip(f"      health: {r['health']}")]


def render_status(status: Mapping[str, Any]) -> str:
    """One screen of text, no line over WIDTH columns: the plan, the target, the rejected reports, then one
    row per robot (its health on a line of its own under the row when it does not fit beside it)."""
    plan = ("no plan yet" if status["plan_seq"] is None
            else f"plan #{status['plan_seq']} {fmt(status['plan_age'], '.2f', ' s')} old")
    head = f"fleet {status['fleet']}  mode {status['mode']}  {plan}"
    if status.get("epoch"):
        head += f"  epoch {status['epoch']}"
    rec = status.get("recording")
    if isinstance(rec, dict):
        head += f"  recording: {rec.get('written')} written, {rec.get('dropped')} dropped"
    lines = [clip(head)]
    t = status["target"]
    if t is None:
        lines.append("target: none designated")
    else:
        speed = math.hypot(t["vx"], t["vy"])
        lines.append(clip(f"target: {t['status']} at ({t['x']:.2f}, {t['y']:.2f}) m, {speed:.2f} m/s, "
                          f"{t['age']:.2f} s old"))
    robots = sorted(status["robots"], key=lambda r: not r["alive"])  # stable: an old coordinator's order
    alive = sum(1 for r in robots if r["alive"])
    lines.append(f"robots: {alive} alive of {len(robots)} seen")
    lines.append(_rejected_line(status.get("rejected") or {}))
    lines.append(f"  {'id':<12} {'alive':<5} {'mode':<{MODE_WIDTH}} {'age':>7}  {'pose (x, y, th)':<23} "
                 f"{'goal':<16} {'re-arms':>7}  health")
    for r in robots:
        lines.extend(_robot_row(r))
    return "\n".join(lines)
