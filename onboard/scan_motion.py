"""How fast each nearby return of the scan closes in on the robot: the safety governor's estimate of how fast
something ahead can close a gap (people walk; walls, and robots driving away, do not close in).

Both scans are in the odom frame (ego-motion compensated by the wheel odometry), so a wall's returns land on
the previous scan's and a person's move by their own displacement. A return is matched to the closest return
of the previous scan; its closing speed is how much nearer to the robot's current position it is than its
match, over the time between the scans: the radial part of its motion, which is what shrinks the gap to a
round body (motion along a surface, like a wall sliding past a beam, does not show). Measurement noise and
beam spacing move static returns a little; `noise` is subtracted. Only returns within `reach` of the robot are
measured: the governor's cap binds nowhere else, and the pairwise distances stay a small matrix (brute force
beats a k-d tree at this size).
"""

from __future__ import annotations

import numpy as np

# s: the previous scan's returns are kept out to where something at max_speed could come from within reach
# in this long (two periods of a 10 Hz lidar)
MAX_SCAN_GAP = 0.2


class ScanMotion:
    def __init__(self, reach: float = 1.5, noise: float = 0.02, max_speed: float = 3.0) -> None:
        self.reach = reach  # m from the robot's centre
        self.noise = noise  # m of apparent displacement of a static surface between two scans
        self.max_speed = max_speed  # m/s: anything faster is a different object, not a moving one
        self._prev: np.ndarray | None = None  # previous scan's returns near the robot, odom frame
        self._prev_stamp: float | None = None

    def reset(self) -> None:
        self._prev, self._prev_stamp = None, None

    def update(
        self, base: np.ndarray, odom: np.ndarray, robot_xy: np.ndarray, stamp: float
    ) -> np.ndarray | None:
        """base, odom: the same valid returns (N, 2) in base_link and odom; robot_xy: the robot in odom.
        Returns (N,) closing speeds in m/s (0 beyond `reach`), or None when there is no earlier scan to
        compare."""
        bx, by = base[:, 0], base[:, 1]  # plain products: einsum's set-up costs more than these few points
        near = bx * bx + by * by <= self.reach * self.reach
        prev, prev_stamp = self._prev, self._prev_stamp
        reach_prev = self.reach + self.max_speed * MAX_SCAN_GAP
        rx, ry = robot_xy[0], robot_xy[1]
        dx, dy = odom[:, 0] - rx, odom[:, 1] - ry
        self._prev = odom[dx * dx + dy * dy <= reach_prev * reach_prev]
        self._prev_stamp = stamp
        if prev is None or not stamp > prev_stamp:
            return None
        dt = stamp - prev_stamp
        speeds = np.zeros(len(base))
        if not len(prev):
            speeds[near] = self.max_speed
            return speeds
        on = odom[near]
        gx = on[:, 0, None] - prev[:, 0]
        gy = on[:, 1, None] - prev[:, 1]
        match = (gx * gx + gy * gy).argmin(axis=1)
        now_r = np.hypot(dx[near], dy[near])
        pm = prev[match]
        then_r = np.hypot(pm[:, 0] - rx, pm[:, 1] - ry)
        speeds[near] = np.minimum(np.maximum(then_r - now_r - self.noise, 0.0) / dt, self.max_speed)
        return speeds
