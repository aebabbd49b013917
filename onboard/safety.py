"""The safety governor: last in the chain, independent of whatever planner produced the command.

After the Nav2 collision monitor: every input has a timeout, stale or invalid data blocks motion, and each
cycle reports which rule acted (`SafetyAction`). Rules, in order:
 1. ESTOP     a latched e-stop holds zero until `release()`;
 2. STOP      a non-finite command or input, or any required input older than its timeout: zero, immediately;
 3. LIMIT     velocity limits, then acceleration limits against the last output;
 4. SLOWDOWN  an obstacle on the path within the slow-down distance scales v down; and anything beside or
              ahead of the robot that closes in caps v at the speed that still stops short of it while it
              closes in at its measured speed u (`onboard.scan_motion`): d(v) + u (T + v/a) <= gap -
              near_margin (a person stepping in beside the path is not on the arc yet, but is where the arc
              goes next, and closes in faster than a robot at full speed can brake);
 5. STOP      an obstacle on the path within the stopping distance d(v) = v*T + v^2 / (2 a) + margin, or
              anything ahead too close to stop short of at any speed, zeroes v
              (w stays: the round robot can turn in place away from it).
Stops (2, 5) are immediate, not rate-limited: the acceleration limit governs every other output.
"Path" is the arc the command drives, swept by the robot's radius plus a margin, from the latest raw scan; a
return already within that half-width on the robot's forward side lies on every path, at its forward distance.
A robot already nearer a return than that half-width (beside a wall) sweeps its current clearance less
`inside_slack` instead, never less than its radius plus `inside_slack`: it may drive on where it comes no
nearer to anything, rather than only turn in place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from msgs.config import param


class SafetyAction(IntEnum):
    PASS = 0
    LIMIT = 1
    SLOWDOWN = 2
    STOP = 3
    ESTOP = 4


@dataclass(frozen=True)
class SafetyConfig:
    v_min: float = param(
        0.0, "lowest linear speed (the paper's v >= 0: no reversing)", "m/s", lo=-2.0, hi=0.0
    )
    v_max: float = param(0.7, "highest linear speed", "m/s", lo=0.0, hi=5.0)
    w_max: float = param(1.5, "highest yaw rate magnitude", "rad/s", lo=0.0, hi=10.0)
    a_max: float = param(
        1.0, "linear acceleration limit (and the braking deceleration in d(v))", "m/s^2", lo=0.01, hi=20.0
    )
    alpha_max: float = param(3.0, "yaw acceleration limit", "rad/s^2", lo=0.01, hi=50.0)
    max_dt: float = param(
        0.2, "longest interval the acceleration limit integrates over", "s", lo=0.01, hi=2.0
    )
    scan_timeout: float = param(0.25, "scan older than this stops the robot", "s", lo=0.01, hi=10.0)
    odom_timeout: float = param(0.25, "odometry older than this stops the robot", "s", lo=0.01, hi=10.0)
    target_timeout: float = param(
        3.5, "target measurement older than this stops a robot that follows it", "s", lo=0.01, hi=60.0
    )
    plan_timeout: float = param(
        1.0, "formation plan older than this stops a robot that follows it", "s", lo=0.01, hi=60.0
    )
    robot_radius: float = param(0.2, "robot body radius", "m", lo=0.01, hi=5.0)
    lateral_margin: float = param(0.05, "extra half-width of the swept path", "m", lo=0.0, hi=2.0)
    reaction_time: float = param(
        0.2, "T in d(v) = v*T + v^2/(2a): one control cycle plus actuation", "s", lo=0.0, hi=5.0
    )
    stop_margin: float = param(0.05, "added to the stopping distance", "m", lo=0.0, hi=2.0)
    slowdown_distance: float = param(
        0.6, "slow-down zone extends this far beyond the stopping distance", "m", lo=0.0, hi=10.0
    )
    slowdown_ratio: float = param(0.5, "v is scaled by this inside the slow-down zone", lo=0.0, hi=1.0)
    closing_speed: float = param(
        0.5, "speed at which anything ahead is taken to come towards the robot when the scan's motion is "
        "unknown (the first scan)", "m/s", lo=0.0, hi=3.0,
    )
    near_margin: float = param(
        0.05, "v is capped so that d(v) stays this much short of anything beside or ahead that closes in",
        "m", lo=0.0, hi=2.0,
    )
    inside_slack: float = param(
        0.01, "a robot nearer a return than robot_radius + lateral_margin sweeps its path with its clearance "
        "less this (at least robot_radius plus this): it may drive on where it comes no nearer", "m",
        lo=0.001, hi=0.5,
    )


@dataclass(frozen=True, slots=True)
class SafetyResult:
    v: float
    w: float
    action: SafetyAction
    reason: str  # "" on PASS, else which rule and which input


def stopping_distance(v, reaction_time: float, decel: float):
    """d(v) = v*T + v^2 / (2a): travel during the reaction time plus braking at constant deceleration.
    Works on floats and arrays."""
    v = abs(v)
    return v * reaction_time + v * v / (2.0 * decel)


def stoppable_speed(distance, reaction_time: float, decel: float, closing=0.0):
    """The largest v with d(v) + u * (T + v / a) <= distance: the robot stops (`stopping_distance`) before
    something coming towards it at `closing` speed u closes the rest of the gap; 0 where no speed does.
    Works on floats and arrays."""
    u = np.asarray(closing, dtype=np.float64)
    b = reaction_time + u / decel
    c = np.minimum(u * reaction_time - np.asarray(distance, dtype=np.float64), 0.0)
    # the positive root of v^2 / (2 a) + b v + c = 0, as -2c / (sqrt(b^2 - 2c/a) + b): the textbook
    # a (sqrt(b^2 - 2c/a) - b) cancels to 0 when c is tiny beside b (a gap just wider than u T)
    with np.errstate(invalid="ignore", divide="ignore"):  # c = 0 and b = 0: 0 / 0, masked below
        v = np.where(c < 0.0, -2.0 * c / (np.sqrt(b * b - 2.0 * c / decel) + b), 0.0)
    return float(v) if v.ndim == 0 else v


def near_speed_cap(points: np.ndarray, speeds: np.ndarray | None, cfg: SafetyConfig) -> tuple[float, float]:
    """(cap, gap): the highest v that stops short of every return beside or ahead of the robot
    (x > -robot_radius) that closes in on it, each at its measured speed (`onboard.scan_motion`), or at
    `cfg.closing_speed` where `speeds` is None; and the body-to-return gap of the return that sets it.
    (inf, inf) when nothing there closes in.
    A return measured standing still cannot step into the path: the path rules alone judge it (a wall beside
    a robot in a corridor must not hold it to a crawl)."""
    closing = np.full(len(points), cfg.closing_speed) if speeds is None else speeds
    ahead = (points[:, 0] > -cfg.robot_radius) & (closing > 0.0)
    if not ahead.any():
        return math.inf, math.inf
    near = points[ahead]
    gaps = np.sqrt(np.einsum("ij,ij->i", near, near)) - cfg.robot_radius
    caps = stoppable_speed(gaps - cfg.near_margin, cfg.reaction_time, cfg.a_max, closing[ahead])
    k = int(np.argmin(caps))
    return float(caps[k]), float(gaps[k])


def path_distances(points: np.ndarray, v: np.ndarray, w: np.ndarray, half_width: float) -> np.ndarray:
    """For each command (v[k], w[k]): the arc length along the path of constant (v, w) (forward if v >= 0) to
    the first of `points` (N, 2, base_link) within `half_width` of the path; inf where none is.

    Straight: s = x, lateral = |y|. Turning with radius R = v / w about (0, R): lateral = | |p - c| - |R| |,
    s = |R| * (angle swept about the centre from the robot to the point, in the direction of travel).
    Vectorised over commands x points (the dynamic-window planner scores a whole window in one call)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    v = np.atleast_1d(np.asarray(v, dtype=np.float64))
    w = np.atleast_1d(np.asarray(w, dtype=np.float64))
    if pts.size == 0:
        return np.full(np.broadcast(v, w).shape, np.inf)
    sign = np.where(v < 0.0, -1.0, 1.0)[:, None]  # reversing: mirror x so the forward formula applies
    x = pts[None, :, 0] * sign
    y = np.broadcast_to(pts[None, :, 1], x.shape)
    va, wa = np.abs(v)[:, None], (w * np.where(v < 0.0, -1.0, 1.0))[:, None]
    straight = (np.abs(wa) < 1e-6) | (va > 1e3 * np.abs(wa))
    r = np.where(straight, 1.0, va / np.where(straight, 1.0, wa))
    dy = y - r
    lateral_arc = np.abs(np.hypot(x, dy) - np.abs(r))
    ang = np.mod(np.where(r > 0, np.arctan2(x, -dy), np.arctan2(x, dy)), 2.0 * np.pi)
    s = np.where(straight, x, np.abs(r) * ang)
    s = np.where(_touching(x, y, half_width), np.minimum(s, x), s)
    on = np.where(straight, (np.abs(y) <= half_width) & (x >= 0.0), lateral_arc <= half_width)
    return np.where(on, s, np.inf).min(axis=1)


def path_distance(points: np.ndarray, v: float, w: float, half_width: float) -> float:
    """`path_distances` for one command, with the same formulas on (N,) arrays: the governor calls this
    twice a cycle, and the (commands x points) broadcasting costs more than the arithmetic for one command."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.size == 0:
        return math.inf
    x, y = (pts[:, 0], pts[:, 1]) if v >= 0.0 else (-pts[:, 0], pts[:, 1])
    va, wa = abs(v), (w if v >= 0.0 else -w)
    if abs(wa) < 1e-6 or va > 1e3 * abs(wa):
        s = x[(np.abs(y) <= half_width) & (x >= 0.0)]
    else:
        r = va / wa
        dy = y - r
        on = np.abs(np.hypot(x, dy) - abs(r)) <= half_width
        xo, dyo = x[on], dy[on]
        s = abs(r) * np.mod(np.arctan2(xo, -dyo if r > 0 else dyo), 2.0 * np.pi)
        s = np.minimum(s, np.where(_touching(xo, y[on], half_width), xo, np.inf))
    return float(s.min()) if s.size else math.inf


def _touching(x: np.ndarray, y: np.ndarray, half_width: float) -> np.ndarray:
    """Points already within half_width of the robot's centre, on its forward side (x >= 0, base_link;
    mirrored when reversing). Every path starts overlapping them, so they count at their forward distance
    x, as on a straight path. The arc formula alone takes the angle swept about the turn's centre, which on
    a tight turn (a radius below half_width) puts a point touching the robot's side most of a circle away:
    in the fast fleet a (0.1 m/s, 0.71 rad/s) turn passed with a person's return at (0.01, 0.19) m, and
    drove into them."""
    return (x >= 0.0) & (x * x + y * y <= half_width * half_width)


def _swept_half_width(points: np.ndarray, cfg: SafetyConfig) -> float:
    """robot_radius + lateral_margin, or, when a return is already nearer the robot's centre than that, the
    nearest return's distance less inside_slack, at least robot_radius + inside_slack. With the full margin
    every forward path of a robot beside a wall overlaps the wall, and the planners (the policy above all)
    rarely turn in place out of it: in the fast fleet's hard scenes 3-8 % of robot steps stood still so."""
    full = cfg.robot_radius + cfg.lateral_margin
    if not len(points):
        return full
    clearance = math.sqrt(float(np.einsum("ij,ij->i", points, points).min()))
    return min(full, max(clearance - cfg.inside_slack, cfg.robot_radius + cfg.inside_slack))


class SafetyGovernor:
    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg
        self.latched = False
        self.latch_reason = ""
        self.last_v = 0.0
        self.last_w = 0.0
        self.last_time: float | None = None

    def estop(self, reason: str = "estop") -> None:
        self.latched = True
        self.latch_reason = reason

    def release(self) -> None:
        self.latched = False
        self.latch_reason = ""

    def _out(self, v: float, w: float, action: SafetyAction, reason: str, now: float) -> SafetyResult:
        self.last_v, self.last_w, self.last_time = v, w, now
        return SafetyResult(v, w, action, reason)

    def step(
        self,
        v: float,
        w: float,
        now: float,
        scan_points: np.ndarray | None,
        stamps: dict[str, float | None],
        point_speeds: np.ndarray | None = None,
    ) -> SafetyResult:
        """v, w: the planner's command; scan_points: the latest raw scan in base_link (N, 2);
        stamps: the stamp of every input this command depends on, by name ("scan", "odom", "target",
        "plan"); None = never seen. point_speeds: (N,) how fast each return moves (`onboard.scan_motion`),
        None = unknown (every return ahead is taken to close in at `closing_speed`)."""
        c = self.cfg
        if self.latched:
            return self._out(0.0, 0.0, SafetyAction.ESTOP, self.latch_reason, now)
        if not math.isfinite(now):
            return self._out(
                0.0,
                0.0,
                SafetyAction.STOP,
                "nonfinite:clock",
                now if self.last_time is None else self.last_time,
            )
        if not (math.isfinite(v) and math.isfinite(w)):
            return self._out(0.0, 0.0, SafetyAction.STOP, "nonfinite:command", now)
        if scan_points is None:
            return self._out(0.0, 0.0, SafetyAction.STOP, "missing:scan", now)
        pts = np.asarray(scan_points, dtype=np.float64)
        if not np.isfinite(pts).all():
            return self._out(0.0, 0.0, SafetyAction.STOP, "nonfinite:scan", now)
        if point_speeds is not None:
            point_speeds = np.asarray(point_speeds, dtype=np.float64)
            if point_speeds.shape != pts.shape[:1] or not (point_speeds >= 0.0).all():
                return self._out(0.0, 0.0, SafetyAction.STOP, "malformed:scan_motion", now)
        timeouts = {
            "scan": c.scan_timeout,
            "odom": c.odom_timeout,
            "target": c.target_timeout,
            "plan": c.plan_timeout,
        }
        for name, stamp in stamps.items():
            if stamp is None:
                return self._out(0.0, 0.0, SafetyAction.STOP, f"missing:{name}", now)
            if not math.isfinite(stamp):
                return self._out(0.0, 0.0, SafetyAction.STOP, f"nonfinite:{name}", now)
            if now - stamp > timeouts[name]:
                return self._out(0.0, 0.0, SafetyAction.STOP, f"stale:{name}", now)

        action, reason = SafetyAction.PASS, ""
        vc = min(max(v, c.v_min), c.v_max)
        wc = min(max(w, -c.w_max), c.w_max)
        if (vc, wc) != (v, w):
            action, reason = SafetyAction.LIMIT, "velocity"
        dt = c.max_dt if self.last_time is None else min(max(now - self.last_time, 0.0), c.max_dt)
        half = _swept_half_width(pts, c)
        d_stop = stopping_distance(vc, c.reaction_time, c.a_max) + c.stop_margin
        # obstacle distance is measured from the robot's front, along the path
        s_obst = path_distance(pts, vc, wc, half) - c.robot_radius if vc != 0.0 else math.inf
        checked = (vc, wc, s_obst)  # the final check below reuses it when the command is unchanged
        if vc > 0.0 and s_obst <= d_stop + c.slowdown_distance:
            vc *= c.slowdown_ratio
            action, reason = SafetyAction.SLOWDOWN, f"obstacle:{s_obst:.2f}m"
        near_stop = ""
        if vc > 0.0:
            v_near, gap = near_speed_cap(pts, point_speeds, c)
            if v_near == 0.0:
                near_stop = f"near:{gap:.2f}m"
            elif vc > v_near:
                vc = v_near
                action, reason = SafetyAction.SLOWDOWN, f"near:{gap:.2f}m"
        wa = min(max(wc, self.last_w - c.alpha_max * dt), self.last_w + c.alpha_max * dt)
        if near_stop:
            return self._out(0.0, min(max(wa, -c.w_max), c.w_max), SafetyAction.STOP, near_stop, now)
        va = min(max(vc, self.last_v - c.a_max * dt), self.last_v + c.a_max * dt)
        if (va, wa) != (vc, wc) and action is SafetyAction.PASS:
            action, reason = SafetyAction.LIMIT, "acceleration"
        va = min(max(va, c.v_min), c.v_max)
        wa = min(max(wa, -c.w_max), c.w_max)
        if va != 0.0:
            same = checked[:2] == (va, wa) and checked[0] != 0.0
            s_now = checked[2] if same else path_distance(pts, va, wa, half) - c.robot_radius
            d_now = stopping_distance(va, c.reaction_time, c.a_max) + c.stop_margin
            if s_now <= d_now:
                return self._out(0.0, wa, SafetyAction.STOP, f"obstacle:{s_now:.2f}m", now)
        return self._out(va, wa, action, reason, now)
