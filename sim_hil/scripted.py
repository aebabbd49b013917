"""Scripted followers for the demo and tests: drive to a slot behind the target, turn away from close returns.

Not the project's planner (that is the learned policy in onboard); a baseline that needs only ground truth.
"""

from __future__ import annotations

import math

import numpy as np

from sim_hil.world.specs import RobotSpec


def slot_behind(
    target_pose: np.ndarray, index: int, count: int, distance: float = 1.5, spacing: float = 0.9
) -> np.ndarray:
    """A point `distance` behind the target along its heading, robots spread `spacing` apart sideways."""
    x, y, th = target_pose
    side = (index - 0.5 * (count - 1)) * spacing
    return np.array(
        [x - distance * math.cos(th) - side * math.sin(th), y - distance * math.sin(th) + side * math.cos(th)]
    )


def go_to_goal(
    pose: np.ndarray,
    goal: np.ndarray,
    ranges: np.ndarray,
    angles: np.ndarray,
    spec: RobotSpec,
    stop_distance: float = 0.45,
) -> np.ndarray:
    """(v, w) towards `goal`: turn to face it, slow near it; veer off and slow down for returns in front."""
    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    dist = math.hypot(dx, dy)
    err = math.remainder(math.atan2(dy, dx) - pose[2], 2.0 * math.pi)
    v = min(spec.v_max, 0.6 * dist) * max(0.0, math.cos(err))
    w = 2.0 * err
    front = np.abs(angles) < 0.6
    near = front & (ranges < stop_distance + spec.radius + 0.3)
    if near.any():
        closest = float(np.min(ranges[near]))
        side = float(np.sum(np.sign(angles[near]) / np.maximum(ranges[near], 0.05)))
        w -= 1.5 * math.copysign(1.0, side if side != 0 else 1.0)
        v *= max(0.0, (closest - stop_distance) / 0.3)
    if dist < 0.15:
        v, w = 0.0, 0.0
    return np.array([np.clip(v, 0.0, spec.v_max), np.clip(w, -spec.w_max, spec.w_max)])
