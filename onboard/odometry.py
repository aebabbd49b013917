"""Differential-drive dead reckoning from wheel encoders, and a pose history for scan-time alignment.

Kinematics (REP-103, x forward, y left): with wheel travel dl, dr (metres) over one encoder interval,
ds = (dl + dr) / 2, dtheta = (dr - dl) / track_width, and the pose advances along the exact circular arc
(dx, dy) = ds * (sin(dtheta) / dtheta, (1 - cos(dtheta)) / dtheta) in the body frame at the interval's start.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from msgs.config import param
from msgs.geometry import Pose2D, wrap_angle
from msgs.messages import Odometry, WheelState


@dataclass(frozen=True)
class OdometryConfig:
    wheel_radius: float = param(0.05, "wheel radius", "m", lo=0.005, hi=1.0)
    track_width: float = param(0.3, "distance between the two wheels' contact points", "m", lo=0.05, hi=3.0)
    left_sign: int = param(
        1, "extra sign on the left wheel, for a driver that reports raw motor direction", choices=(-1, 1)
    )
    right_sign: int = param(1, "extra sign on the right wheel", choices=(-1, 1))
    max_step: float = param(
        0.5, "an encoder interval longer than this restarts integration (dropout)", "s", lo=0.01, hi=10.0
    )


def arc_step(pose: Pose2D, ds: float, dtheta: float) -> Pose2D:
    """The pose after driving arc length ds while turning by dtheta (exact arc)."""
    if abs(dtheta) < 1e-9:
        fx, fy = ds, 0.5 * ds * dtheta  # second-order series of the arc
    else:
        fx = ds * math.sin(dtheta) / dtheta
        fy = ds * (1.0 - math.cos(dtheta)) / dtheta
    return pose.compose(Pose2D(fx, fy, dtheta))


class DiffDriveOdometry:
    """State: the pose of base_link in the odom frame. `update(wheel_state)` returns the new `Odometry` or
    None when the message is rejected (non-finite, or not newer than the last one); a rejected message leaves
    the state as it was so the safety governor sees odometry go stale."""

    def __init__(self, cfg: OdometryConfig) -> None:
        self.cfg = cfg
        self.pose = Pose2D()
        self.v = 0.0
        self.w = 0.0
        self.stamp: float | None = None
        self._last: WheelState | None = None

    def update(self, ws: WheelState) -> Odometry | None:
        values = (ws.stamp, ws.left_position, ws.right_position, ws.left_velocity, ws.right_velocity)
        if not all(math.isfinite(v) for v in values):
            return None
        if self._last is not None and ws.stamp <= self._last.stamp:
            return None
        r, b = self.cfg.wheel_radius, self.cfg.track_width
        sl, sr = self.cfg.left_sign, self.cfg.right_sign
        if self._last is not None and ws.stamp - self._last.stamp <= self.cfg.max_step:
            dl = sl * r * (ws.left_position - self._last.left_position)
            dr = sr * r * (ws.right_position - self._last.right_position)
            self.pose = arc_step(self.pose, 0.5 * (dl + dr), (dr - dl) / b)
        self.v = 0.5 * r * (sl * ws.left_velocity + sr * ws.right_velocity)
        self.w = r * (sr * ws.right_velocity - sl * ws.left_velocity) / b
        self._last = ws
        self.stamp = ws.stamp
        return Odometry(ws.stamp, self.pose, self.v, self.w)

    def turn(self, center: np.ndarray, angle: float) -> None:
        """Rotate the pose estimate by `angle` about the odom-frame point `center` (a heading correction):
        the rotation in plain floats."""
        cx, cy = float(center[0]), float(center[1])
        c, s = math.cos(angle), math.sin(angle)
        px, py = self.pose.x - cx, self.pose.y - cy
        self.pose = Pose2D(cx + c * px - s * py, cy + s * px + c * py, wrap_angle(self.pose.theta + angle))

    def wheel_speeds(self, v: float, w: float) -> tuple[float, float]:
        """Body (v, w) -> (left, right) wheel speeds in rad/s, with the same per-wheel signs."""
        r, b = self.cfg.wheel_radius, self.cfg.track_width
        return self.cfg.left_sign * (v - 0.5 * w * b) / r, self.cfg.right_sign * (v + 0.5 * w * b) / r


class PoseHistory:
    """The last `capacity` odometry poses; `at(t)` interpolates (x, y, theta) at any stamp or array of stamps.

    Between samples: linear in x, y and in the unwrapped heading. Past the newest sample: extrapolated with
    the newest body velocity for at most `max_extrapolation` seconds (a scan can be stamped a few ms after the
    last encoder message); before the oldest sample: the oldest pose.

    Heading corrections (`turn`) are applied lazily: each is logged, and a sample is turned by the ones it has
    not had yet when it is read (the same rotation in plain floats), so it holds the same numbers
    as if every correction had turned the whole buffer at once. The core reads the newest sample or two a
    cycle; turning all of them every cycle (an array round trip) cost more than the rest of the bookkeeping.
    """

    def __init__(self, capacity: int = 64, max_extrapolation: float = 0.2) -> None:
        # samples [stamp, x, y, unwrapped theta, v, w, turns applied], oldest first
        self._buf: deque[list[float]] = deque(maxlen=capacity)
        self.max_extrapolation = max_extrapolation
        self._turns: list[tuple[float, float, float, float, float]] = []  # (cx, cy, cos, sin, angle)
        self._first_turn = 0  # the number of the turn at _turns[0]
        self._count = 0  # turns so far

    def __len__(self) -> int:
        return len(self._buf)

    def _fresh(self, e: list[float]) -> list[float]:
        """Sample `e` with every logged turn applied (in place)."""
        if e[6] < self._count:
            x, y, th = e[1], e[2], e[3]
            for cx, cy, c, s, angle in self._turns[int(e[6]) - self._first_turn :]:
                px, py = x - cx, y - cy
                x, y, th = cx + c * px - s * py, cy + s * px + c * py, th + angle
            e[1], e[2], e[3], e[6] = x, y, th, self._count
        return e

    def add(self, odom: Odometry) -> None:
        if self._buf and odom.stamp <= self._buf[-1][0]:
            return
        theta = odom.pose.theta
        if self._buf:  # keep the heading unwrapped so interpolation never goes the long way round
            prev = self._fresh(self._buf[-1])[3]
            theta = prev + math.remainder(theta - prev, 2.0 * math.pi)
        self._buf.append([odom.stamp, odom.pose.x, odom.pose.y, theta, odom.v, odom.w, self._count])

    def turn(self, center: np.ndarray, angle: float) -> None:
        """Rotate every remembered pose by `angle` about the odom-frame point `center`: a heading correction
        moves the trajectory it rests on with it, so that interpolation stays continuous."""
        if not self._buf:
            return
        self._turns.append((float(center[0]), float(center[1]), math.cos(angle), math.sin(angle), angle))
        self._count += 1
        if len(self._turns) > 2 * self._buf.maxlen:
            # forget the turns every sample has had; if one lags far behind (no odometry for a long time)
            # bring all up to date
            first = int(min(e[6] for e in self._buf))
            if self._count - first > self._buf.maxlen:
                for e in self._buf:
                    self._fresh(e)
                first = self._count
            del self._turns[: first - self._first_turn]
            self._first_turn = first

    def at(self, t) -> np.ndarray:
        """(3,) for a scalar stamp, (N, 3) for (N,) stamps. Raises LookupError when empty."""
        if not self._buf:
            raise LookupError("no odometry yet")
        if np.ndim(t) == 0:
            return np.array(self._at_scalar(float(t)))
        a = np.array([self._fresh(e)[:6] for e in self._buf])
        ts = np.asarray(t, dtype=np.float64)
        tq = np.atleast_1d(ts)
        out = np.stack([np.interp(tq, a[:, 0], a[:, k]) for k in (1, 2, 3)], axis=-1)
        ahead = tq > a[-1, 0]
        if ahead.any():
            dt = np.minimum(tq[ahead] - a[-1, 0], self.max_extrapolation)
            _, x, y, th, v, w = a[-1]
            thq = th + w * dt
            # exact arc at constant (v, w): the same model as the odometry itself
            small = np.abs(w) < 1e-9
            safe_w = w if not small else 1.0
            dx = np.where(small, v * dt * np.cos(th), v / safe_w * (np.sin(thq) - np.sin(th)))
            dy = np.where(small, v * dt * np.sin(th), -v / safe_w * (np.cos(thq) - np.cos(th)))
            out[ahead] = np.stack([x + dx, y + dy, thq], axis=-1)
        return out[0] if ts.ndim == 0 else out

    def _at_scalar(self, t: float) -> tuple[float, float, float]:
        """`at` for one stamp in plain floats, with np.interp's arithmetic: the core asks three times a cycle,
        mostly for the newest sample, and converting the buffer to an array costs more than the answer."""
        buf = self._buf
        t_last, x, y, th, v, w, _ = self._fresh(buf[-1])
        if t > t_last:
            dt = min(t - t_last, self.max_extrapolation)
            thq = th + w * dt
            if abs(w) < 1e-9:
                return x + v * dt * math.cos(th), y + v * dt * math.sin(th), thq
            return x + v / w * (math.sin(thq) - math.sin(th)), y - v / w * (math.cos(thq) - math.cos(th)), thq
        if t == t_last:
            return x, y, th
        if t <= buf[0][0]:
            first = self._fresh(buf[0])
            return first[1], first[2], first[3]
        j = len(buf) - 2
        while buf[j][0] > t:  # newest first: queries are mostly recent
            j -= 1
        lo, hi = self._fresh(buf[j]), self._fresh(buf[j + 1])
        if lo[0] == t:
            return lo[1], lo[2], lo[3]
        span = hi[0] - lo[0]
        return tuple((hi[k] - lo[k]) / span * (t - lo[0]) + lo[k] for k in (1, 2, 3))

    def pose_at(self, t: float) -> Pose2D:
        x, y, theta = self.at(t)
        return Pose2D(float(x), float(y), wrap_angle(float(theta)))
