"""Driving the onboard core with the simulated world (sim_hil.world) in tests."""

from __future__ import annotations

import numpy as np

from msgs.geometry import Pose2D
from onboard.core import OnboardConfig, OnboardCore


def core_for(world, robot: int = 0, **overrides) -> OnboardCore:
    """A core configured like the world's robot: its spawn pose as anchor, its lidar mount and wheels."""
    spec = world.robot_spec
    m = spec.lidar.mount
    from onboard.odometry import OdometryConfig

    cfg = OnboardConfig(anchor=tuple(float(x) for x in world.robot_poses[robot]), lidar_mount=(m.x, m.y, m.theta),
                        odometry=OdometryConfig(wheel_radius=spec.wheel_radius, track_width=spec.track_width),
                        **overrides)
    return OnboardCore(cfg)


def scan_points_fleet(world, robot: int = 0) -> np.ndarray:
    """The robot's current valid returns in the fleet frame, through its true pose (ground truth)."""
    scan = world.scan(robot)
    ok = np.isfinite(scan.ranges)
    a, r = scan.angles()[ok], scan.ranges[ok].astype(np.float64)
    laser = Pose2D(*world.robot_poses[robot]).compose(world.robot_spec.lidar.mount)
    return laser.apply(np.stack([r * np.cos(a), r * np.sin(a)], axis=-1))
