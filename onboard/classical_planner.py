"""A dynamic-window local planner (Fox, Burgard & Thrun 1997) on the same scan and goal as the learned policy.

Two uses: the baseline the learned policy is measured against, and the robot's planner when no model is
configured. Each cycle: the window of (v, w) reachable within one control period under the acceleration
limits,
sampled on a grid; each sample's constant-(v, w) arc over `horizon` is checked against the scan points
(`onboard.safety.path_distances`: admissible when it can stop before the first obstacle on its path); among
the
admissible ones, the lowest cost = distance from the arc's end to the goal - clearance bonus - speed bonus.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from msgs.config import param
from onboard.safety import path_distances, stopping_distance


@dataclass(frozen=True)
class DwaConfig:
    v_max: float = param(0.7, "highest linear speed", "m/s", lo=0.0, hi=5.0)
    w_max: float = param(1.5, "highest yaw rate", "rad/s", lo=0.0, hi=10.0)
    a_max: float = param(1.0, "linear acceleration limit", "m/s^2", lo=0.01, hi=20.0)
    alpha_max: float = param(3.0, "yaw acceleration limit", "rad/s^2", lo=0.01, hi=50.0)
    period: float = param(
        0.1, "control period: the window is what is reachable within it", "s", lo=0.01, hi=1.0
    )
    horizon: float = param(1.5, "how far ahead each arc is simulated", "s", lo=0.1, hi=10.0)
    v_samples: int = param(7, "samples of v in the window", lo=2, hi=100)
    w_samples: int = param(15, "samples of w in the window", lo=2, hi=200)
    robot_radius: float = param(0.2, "robot body radius", "m", lo=0.01, hi=5.0)
    clearance_margin: float = param(0.1, "extra half-width of the swept path", "m", lo=0.0, hi=2.0)
    clearance_weight: float = param(
        0.3, "cost bonus per metre of free path (capped at clearance_cap)", lo=0.0
    )
    clearance_cap: float = param(1.5, "free path beyond this earns no more bonus", "m", lo=0.1, hi=20.0)
    speed_weight: float = param(0.2, "cost bonus per m/s of forward speed", lo=0.0)
    goal_tolerance: float = param(
        0.15, "inside this distance the goal counts as reached", "m", lo=0.0, hi=5.0
    )


def arc_end(v: np.ndarray, w: np.ndarray, t: float) -> np.ndarray:
    """(S, 2) end points of constant-(v, w) arcs after t seconds from the origin, heading +x."""
    th = w * t
    small = np.abs(w) < 1e-6
    ws = np.where(small, 1.0, w)
    x = np.where(small, v * t, v * np.sin(th) / ws)
    y = np.where(small, 0.0, v * (1.0 - np.cos(th)) / ws)
    return np.stack([x, y], axis=-1)


class DynamicWindowPlanner:
    def __init__(self, cfg: DwaConfig) -> None:
        self.cfg = cfg

    def plan(
        self, points: np.ndarray, goal: np.ndarray, velocity: tuple[float, float]
    ) -> tuple[float, float]:
        """points: (N, 2) scan points in base_link; goal: (2,) in base_link; velocity: current (v, w)."""
        c = self.cfg
        g = np.asarray(goal, dtype=np.float64)
        if np.hypot(*g) <= c.goal_tolerance:
            return 0.0, 0.0
        v0, w0 = velocity
        vs = np.linspace(
            max(0.0, v0 - c.a_max * c.period), min(c.v_max, v0 + c.a_max * c.period), c.v_samples
        )
        ws = np.linspace(
            max(-c.w_max, w0 - c.alpha_max * c.period), min(c.w_max, w0 + c.alpha_max * c.period), c.w_samples
        )
        v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        free = path_distances(points, v, w, c.robot_radius + c.clearance_margin) - c.robot_radius
        admissible = free > stopping_distance(v, c.period, c.a_max)
        end = arc_end(v, w, c.horizon)
        cost = np.hypot(end[:, 0] - g[0], end[:, 1] - g[1])
        cost -= c.clearance_weight * np.minimum(free, c.clearance_cap) + c.speed_weight * v
        if not admissible.any():
            return 0.0, float(np.clip(np.sign(np.arctan2(g[1], g[0])) * c.w_max, ws[0], ws[-1]))
        cost[~admissible] = np.inf
        k = int(np.argmin(cost))
        return float(v[k]), float(w[k])
