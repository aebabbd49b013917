"""The simulated robot's hardware: body, drive limits (the paper's action ranges), lidar and encoders.

Frozen dataclasses made with `msgs.config.param`, so a scenario's `[robot]` table is validated like any
config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from msgs.config import param
from msgs.geometry import Pose2D


@dataclass(frozen=True, slots=True)
class LidarSpec:
    fov: float = param(
        2.0 * math.pi, "field of view, centred on the lidar's x axis", "rad", lo=0.01, hi=2.0 * math.pi
    )
    beams: int = param(360, "beams per revolution", lo=2, hi=8192)
    range_min: float = param(0.1, "returns nearer than this are invalid (inf)", "m", lo=0.0)
    range_max: float = param(10.0, "returns farther than this are invalid (inf)", "m", lo=0.1)
    noise_std: float = param(0.01, "Gaussian range noise, standard deviation", "m", lo=0.0)
    dropout_prob: float = param(0.01, "probability that a valid return is dropped (inf)", lo=0.0, hi=1.0)
    mount: Pose2D = param(Pose2D(0.05, 0.0, 0.0), "lidar pose in base_link")
    rate_hz: float = param(10.0, "revolutions per second", "Hz", lo=0.1)

    @property
    def full_circle(self) -> bool:
        return self.fov >= 2.0 * math.pi - 1e-9

    @property
    def angle_min(self) -> float:
        return -math.pi if self.full_circle else -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        """A full circle spaces `beams` evenly without repeating the seam; a sector includes both edges."""
        return 2.0 * math.pi / self.beams if self.full_circle else self.fov / (self.beams - 1)


@dataclass(frozen=True, slots=True)
class EncoderSpec:
    noise_std: float = param(0.02, "white noise on each wheel's measured speed", "rad/s", lo=0.0)
    slip_std: float = param(
        0.02, "per-step multiplicative slip on each wheel's travel (fraction)", lo=0.0, hi=0.5
    )
    radius_error_std: float = param(
        0.005, "per-episode wheel radius error (fraction): odometry drifts", lo=0.0, hi=0.1
    )


@dataclass(frozen=True, slots=True)
class RobotSpec:
    radius: float = param(0.2, "body radius (collision and lidar footprint)", "m", lo=0.01)
    wheel_radius: float = param(0.05, "nominal wheel radius", "m", lo=0.005)
    track_width: float = param(0.3, "distance between the wheels", "m", lo=0.01)
    v_max: float = param(0.7, "linear speed limit; the paper's v in [0, 0.7]", "m/s", lo=0.0)
    w_max: float = param(1.5, "yaw rate limit; the paper's w in [-1.5, 1.5]", "rad/s", lo=0.0)
    a_max: float = param(1.0, "linear acceleration limit", "m/s^2", lo=0.0)
    alpha_max: float = param(3.0, "angular acceleration limit", "rad/s^2", lo=0.0)
    lidar: LidarSpec = param(LidarSpec(), "the lidar")
    encoders: EncoderSpec = param(EncoderSpec(), "the wheel encoders")
