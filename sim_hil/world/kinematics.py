"""Differential-drive kinematics: command limits, acceleration limits and exact arc integration.

All functions are vectorised over any leading shape (..., 2) of (v, w) and (..., 3) of (x, y, theta).
`limit_velocity` and `integrate_arc` are the plain numpy references; `drive` is both in one numba pass, the
world's fast path.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def limit_velocity(
    command: np.ndarray,
    current: np.ndarray,
    v_max: float,
    w_max: float,
    a_max: float,
    alpha_max: float,
    dt: float,
) -> np.ndarray:
    """The (v, w) the wheels reach after one period: the command clipped to v in [0, v_max],
    |w| <= w_max, then approached from `current` no faster than a_max and alpha_max allow."""
    cmd = np.nan_to_num(np.asarray(command, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    v = np.clip(cmd[..., 0], 0.0, v_max)
    w = np.clip(cmd[..., 1], -w_max, w_max)
    dv = np.clip(v - current[..., 0], -a_max * dt, a_max * dt)
    dw = np.clip(w - current[..., 1], -alpha_max * dt, alpha_max * dt)
    out = np.empty(cmd.shape)
    # Clip again: a `current` outside the limits (a collision stop is not) must still come out inside.
    out[..., 0] = np.clip(current[..., 0] + dv, 0.0, v_max)
    out[..., 1] = np.clip(current[..., 1] + dw, -w_max, w_max)
    return out


def integrate_arc(pose: np.ndarray, velocity: np.ndarray, dt: float) -> np.ndarray:
    """Exact pose after driving constant (v, w) for dt: a circular arc, or a straight line when w ~ 0."""
    x, y, th = pose[..., 0], pose[..., 1], pose[..., 2]
    v, w = velocity[..., 0], velocity[..., 1]
    th1 = th + w * dt
    straight = np.abs(w) < 1e-6
    w_safe = np.where(straight, 1.0, w)
    # Arc: x' = x + v/w (sin th1 - sin th), y' = y - v/w (cos th1 - cos th). For |w| < 1e-6 that difference
    # cancels badly; the straight limit with the midpoint heading is then exact to O(v dt (w dt)^2).
    dx = np.where(straight, v * dt * np.cos(th + 0.5 * w * dt), v / w_safe * (np.sin(th1) - np.sin(th)))
    dy = np.where(straight, v * dt * np.sin(th + 0.5 * w * dt), -v / w_safe * (np.cos(th1) - np.cos(th)))
    out = np.empty(np.shape(pose))
    out[..., 0] = x + dx
    out[..., 1] = y + dy
    out[..., 2] = (th1 + np.pi) % (2.0 * np.pi) - np.pi
    return out


def wheel_speeds(velocity: np.ndarray, wheel_radius: float, track_width: float) -> np.ndarray:
    """(..., 2) body (v, w) -> (..., 2) wheel angular speeds (left, right), rad/s."""
    v, w = velocity[..., 0], velocity[..., 1]
    return np.stack(
        [(v - 0.5 * track_width * w) / wheel_radius, (v + 0.5 * track_width * w) / wheel_radius], axis=-1
    )


@numba.njit(cache=True, error_model="numpy")
def _drive_kernel(command, current, pose, v_max, w_max, a_max, alpha_max, dt, vel_out, pose_out):
    dv_max, dw_max = a_max * dt, alpha_max * dt
    for i in range(command.shape[0]):
        v, w = command[i, 0], command[i, 1]
        v = 0.0 if not math.isfinite(v) else v  # nan_to_num(nan=0, posinf=0, neginf=0)
        w = 0.0 if not math.isfinite(w) else w
        v = min(max(v, 0.0), v_max)
        w = min(max(w, -w_max), w_max)
        dv = min(max(v - current[i, 0], -dv_max), dv_max)
        dw = min(max(w - current[i, 1], -dw_max), dw_max)
        v = min(max(current[i, 0] + dv, 0.0), v_max)
        w = min(max(current[i, 1] + dw, -w_max), w_max)
        vel_out[i, 0], vel_out[i, 1] = v, w
        x, y, th = pose[i, 0], pose[i, 1], pose[i, 2]
        th1 = th + w * dt
        if abs(w) < 1e-6:
            mid = th + 0.5 * w * dt
            dx, dy = v * dt * math.cos(mid), v * dt * math.sin(mid)
        else:
            dx, dy = v / w * (math.sin(th1) - math.sin(th)), -v / w * (math.cos(th1) - math.cos(th))
        pose_out[i, 0], pose_out[i, 1] = x + dx, y + dy
        pose_out[i, 2] = (th1 + math.pi) % (2.0 * math.pi) - math.pi


def drive(
    command: np.ndarray,
    current: np.ndarray,
    pose: np.ndarray,
    v_max: float,
    w_max: float,
    a_max: float,
    alpha_max: float,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """`limit_velocity` then `integrate_arc` from `pose` at the velocity it gives, in one pass: (velocity,
    pose), the same numbers bit for bit (the same operations in the same order; sin and cos are libm's in
    both), without the dozens of small temporaries."""
    shape = np.shape(pose)
    command = np.ascontiguousarray(command, dtype=np.float64).reshape(-1, 2)
    current = np.ascontiguousarray(current, dtype=np.float64).reshape(-1, 2)
    vel, new = np.empty(command.shape), np.empty((len(command), 3))
    _drive_kernel(command, current, np.ascontiguousarray(pose, dtype=np.float64).reshape(-1, 3),
                  float(v_max), float(w_max), float(a_max), float(alpha_max), float(dt), vel, new)
    return vel.reshape(shape[:-1] + (2,)), new.reshape(shape)
