"""Physical ranges of every message field, checked by `msgs.wire.decode` after the structural checks.

A decoded message is finite everywhere and every value lies where a real robot could put it: positions
within `Limits.extent` of the fleet origin, speeds within the robots' and people's, counts within their
caps, stamps between 0 and year 2286. A value outside raises `DecodeError` with `reason = "out_of_range"`
and `field` naming it (`pose.x`, `goals`, `target.covariance`). The ranges are generous on purpose: they
never reject a message a working robot sends, and they keep one absurd but finite value (1e300) out of the
planner's arithmetic. Stamps against the receiver's clock are the receiver's check (`check_stamp`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from msgs.config import param
from msgs.errors import DecodeError
from msgs.messages import (
    FleetCommand,
    FormationPlan,
    LaserScan,
    Odometry,
    RobotReport,
    TargetEstimate,
    WheelState,
)

STAMP_MAX = 1e10  # s: UNIX time in the year 2286; simulations count from 0
ANGLE_MAX = 4 * math.pi  # rad: headings arrive wrapped; a beam's angle within two turns
PLAN_MODES = ("potential", "fixed", "single")
_ID = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")  # msgs.keys' token: an id is a key level


@dataclass(frozen=True, slots=True)
class Limits:
    """The `[limits]` table of robot.toml and fleet.toml: what a received message may say."""

    extent: float = param(10_000.0, "largest |x| or |y| of a fleet-frame position (goals, poses, points)",
                          "m", lo=1.0, hi=1e6)
    max_speed: float = param(10.0, "largest |v| a robot may report", "m/s", lo=0.1, hi=100.0)
    max_yaw_rate: float = param(20.0, "largest |w| a robot may report", "rad/s", lo=0.1, hi=200.0)
    max_target_speed: float = param(20.0, "largest target speed component in a track", "m/s", lo=0.1,
                                    hi=100.0)
    max_covariance: float = param(1e8, "largest |entry| of a track's covariance", "m^2", lo=1.0, hi=1e12)
    max_robots: int = param(256, "most robots in a plan, and most robot ids a coordinator keeps", lo=1,
                            hi=65536)
    max_scan_points: int = param(8192, "most points in a report, most beams in a scan", lo=1, hi=65536)
    max_faults: int = param(16, "most fault strings in a report", lo=0, hi=255)


DEFAULT_LIMITS = Limits()


def _fail(kind: str, field: str, detail: str) -> DecodeError:
    return DecodeError(f"{kind}: {field} {detail}", field=field, reason="out_of_range")


def _within(kind: str, field: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    if not lo <= value <= hi:
        raise _fail(kind, field, f"= {value!r} is outside [{lo:g}, {hi:g}]{unit}")


def _array_within(kind: str, field: str, values: np.ndarray, bound: float, unit: str) -> None:
    if values.size and float(np.abs(values).max()) > bound:
        raise _fail(kind, field, f"holds a value beyond +-{bound:g}{unit} ({float(np.abs(values).max()):g})")


def _count(kind: str, field: str, n: int, most: int) -> None:
    if n > most:
        raise _fail(kind, field, f"has {n} entries, more than {most}")


def _robot_id(kind: str, field: str, rid: str, allow_empty: bool = False) -> None:
    if not (allow_empty and rid == "") and not _ID.match(rid):
        raise _fail(kind, field, f"= {rid!r} is not 1-64 characters of [A-Za-z0-9_-]")


def _xy(kind: str, prefix: str, x: float, y: float, lim: Limits) -> None:
    _within(kind, f"{prefix}x", x, -lim.extent, lim.extent, " m")
    _within(kind, f"{prefix}y", y, -lim.extent, lim.extent, " m")


def _target(kind: str, prefix: str, t: TargetEstimate, lim: Limits) -> None:
    _within(kind, f"{prefix}stamp", t.stamp, 0.0, STAMP_MAX, " s")
    _xy(kind, prefix, t.x, t.y, lim)
    _within(kind, f"{prefix}vx", t.vx, -lim.max_target_speed, lim.max_target_speed, " m/s")
    _within(kind, f"{prefix}vy", t.vy, -lim.max_target_speed, lim.max_target_speed, " m/s")
    cov = np.asarray(t.covariance)
    _array_within(kind, f"{prefix}covariance", cov, lim.max_covariance, "")
    if (np.diagonal(cov) < 0).any():
        raise _fail(kind, f"{prefix}covariance", "has a negative variance on its diagonal")


def check(msg, lim: Limits = DEFAULT_LIMITS):
    """`msg` if every field is inside its range; DecodeError naming the first field that is not."""
    kind = type(msg).__name__
    if isinstance(msg, RobotReport):
        _robot_id(kind, "robot_id", msg.robot_id)
        _within(kind, "stamp", msg.stamp, 0.0, STAMP_MAX, " s")
        _xy(kind, "pose.", msg.pose.x, msg.pose.y, lim)
        _within(kind, "pose.theta", msg.pose.theta, -ANGLE_MAX, ANGLE_MAX, " rad")
        _within(kind, "v", msg.v, -lim.max_speed, lim.max_speed, " m/s")
        _within(kind, "w", msg.w, -lim.max_yaw_rate, lim.max_yaw_rate, " rad/s")
        if msg.target is not None:
            _target(kind, "target.", msg.target, lim)
        _count(kind, "scan_points", len(msg.scan_points), lim.max_scan_points)
        _array_within(kind, "scan_points", msg.scan_points, lim.extent, " m")
        _count(kind, "faults", len(msg.faults), lim.max_faults)
    elif isinstance(msg, FormationPlan):
        _within(kind, "stamp", msg.stamp, 0.0, STAMP_MAX, " s")
        if msg.mode not in PLAN_MODES:
            raise _fail(kind, "mode", f"= {msg.mode!r} is not one of {', '.join(PLAN_MODES)}")
        _target(kind, "target.", msg.target, lim)
        _count(kind, "robot_ids", len(msg.robot_ids), lim.max_robots)
        for i, rid in enumerate(msg.robot_ids):
            _robot_id(kind, f"robot_ids[{i}]", rid)
        if len(set(msg.robot_ids)) != len(msg.robot_ids):
            raise _fail(kind, "robot_ids", "names a robot twice")
        _array_within(kind, "goals", msg.goals, lim.extent, " m")
        _count(kind, "robot_positions", len(msg.robot_positions), lim.max_robots)
        _array_within(kind, "robot_positions", msg.robot_positions, lim.extent, " m")
    elif isinstance(msg, FleetCommand):
        _within(kind, "stamp", msg.stamp, 0.0, STAMP_MAX, " s")
        _robot_id(kind, "robot_id", msg.robot_id, allow_empty=True)
        _xy(kind, "", msg.x, msg.y, lim)
    elif isinstance(msg, TargetEstimate):
        _target(kind, "", msg, lim)
    elif isinstance(msg, LaserScan):
        _within(kind, "stamp", msg.stamp, 0.0, STAMP_MAX, " s")
        _within(kind, "angle_min", msg.angle_min, -ANGLE_MAX, ANGLE_MAX, " rad")
        _within(kind, "angle_increment", msg.angle_increment, -ANGLE_MAX, ANGLE_MAX, " rad")
        _within(kind, "range_max", msg.range_max, 0.0, lim.extent, " m")
        _within(kind, "time_increment", msg.time_increment, 0.0, 1.0, " s")
        _within(kind, "scan_time", msg.scan_time, 0.0, 60.0, " s")
        _count(kind, "ranges", len(msg.ranges), lim.max_scan_points)
        finite = msg.ranges[np.isfinite(msg.ranges)]
        _array_within(kind, "ranges", finite, lim.extent, " m")
        _array_within(kind, "intensities", msg.intensities, 1e6, "")
    elif isinstance(msg, WheelState):
        _within(kind, "stamp", msg.stamp, 0.0, STAMP_MAX, " s")
        for name in ("left_position", "right_position"):
            _within(kind, name, getattr(msg, name), -1e9, 1e9, " rad")
        for name in ("left_velocity", "right_velocity"):
            _within(kind, name, getattr(msg, name), -1e4, 1e4, " rad/s")
    elif isinstance(msg, Odometry):
        _within(kind, "stamp", msg.stamp, 0.0, STAMP_MAX, " s")
        _xy(kind, "pose.", msg.pose.x, msg.pose.y, lim)
        _within(kind, "pose.theta", msg.pose.theta, -ANGLE_MAX, ANGLE_MAX, " rad")
        _within(kind, "v", msg.v, -lim.max_speed, lim.max_speed, " m/s")
        _within(kind, "w", msg.w, -lim.max_yaw_rate, lim.max_yaw_rate, " rad/s")
    return msg


def check_stamp(kind: str, stamp: float, now: float, max_skew: float, max_age: float) -> None:
    """DecodeError (reason "stamp_future" or "stamp_stale") unless now - max_age <= stamp <= now + max_skew:
    the receiver's test, on its own clock."""
    if stamp - now > max_skew:
        raise DecodeError(f"{kind}: stamp is {stamp - now:.3f} s in the future (tolerance {max_skew:g} s)",
                          field="stamp", reason="stamp_future")
    if now - stamp > max_age:
        raise DecodeError(f"{kind}: stamp is {now - stamp:.3f} s old (at most {max_age:g} s)", field="stamp",
                          reason="stamp_stale")
