"""A target pose from a ROS 2 topic (geometry_msgs/PoseStamped), validated before a robot may use it.

Any peer on the zenoh network can publish on the topic, so every sample is judged as hostile: larger than
`target_max_bytes`, not CDR of the type, a frame other than fleet / odom / base_link, a coordinate that is
not finite or beyond `limits.extent`, a stamp more than `max_clock_skew` ahead of the robot's clock or older
than `target_max_age`, or older than the pose kept: refused, counted by reason in the process's
`Rejections`, never handed on. `take()` gives the loop the newest accepted pose once.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from msgs.geometry import Pose2D
from msgs.messages import TargetEstimate, TargetStatus
from msgs.rejections import Rejections
from ros2face import messages
from ros2face.settings import RobotRos2Settings

TYPE = "geometry_msgs/msg/PoseStamped"
FRAMES = ("fleet", "odom", "base_link")
UNKNOWN_SPEED_VAR = 4.0  # (m/s)^2: a pose says nothing of the target's velocity


@dataclass(frozen=True, slots=True)
class TargetPose:
    stamp: float  # UNIX s
    frame_id: str  # one of FRAMES
    x: float  # m
    y: float


class TargetInput:
    """`on_sample` (a zenoh thread) validates and keeps; `take()` (the loop) hands the newest over once."""

    def __init__(self, settings: RobotRos2Settings, extent: float, max_clock_skew: float,
                 clock: Callable[[], float], rejections: Rejections) -> None:
        self.settings = settings
        self.extent = extent
        self.max_clock_skew = max_clock_skew
        self.clock = clock
        self.rejections = rejections
        self.accepted = 0
        self._lock = threading.Lock()
        self._kept: TargetPose | None = None
        self._fresh = False

    def check(self, payload: bytes, now: float) -> TargetPose | str:
        """The pose in `payload`, or why it is refused."""
        if len(payload) > self.settings.target_max_bytes:
            return "too_large"
        try:
            msg = messages.decode(payload, TYPE)
        except Exception:  # rosbags raises assorted errors on a truncated or corrupt buffer
            return "malformed"
        frame = msg.header.frame_id
        if frame not in FRAMES:
            return "frame_unknown"
        stamp = messages.stamp_seconds(msg.header.stamp)
        x, y = float(msg.pose.position.x), float(msg.pose.position.y)
        if not all(math.isfinite(v) for v in (x, y, stamp)):
            return "not_finite"
        if abs(x) > self.extent or abs(y) > self.extent:
            return "out_of_range"
        age = now - stamp
        if age < -self.max_clock_skew:
            return "stamp_future"
        if age > self.settings.target_max_age:
            return "stamp_stale"
        return TargetPose(stamp, frame, x, y)

    def on_sample(self, key: str, payload: bytes, _attachment: bytes | None) -> None:
        result = self.check(payload, self.clock())
        if isinstance(result, str):
            self.rejections.count(key, f"ros2_target_{result}", f"bytes={len(payload)}")
            return
        with self._lock:
            if self._kept is not None and result.stamp <= self._kept.stamp:
                refused = True
            else:
                refused = False
                self._kept, self._fresh = result, True
                self.accepted += 1
        if refused:
            self.rejections.count(key, "ros2_target_out_of_order", f"stamp={result.stamp:.3f}")

    def take(self) -> TargetPose | None:
        with self._lock:
            if not self._fresh:
                return None
            self._fresh = False
            return self._kept


def to_fleet(target: TargetPose, anchor: Pose2D, odom_pose_at: Callable[[float], Pose2D],
             sigma: float) -> TargetEstimate:
    """The pose as a fleet-frame measurement of the target (TRACKING, velocity unknown), for the core's
    fleet-target input. `odom_pose_at(t)` is the robot's odometry pose at `t` (for base_link)."""
    xy = np.array([[target.x, target.y]])
    if target.frame_id == "base_link":
        xy = anchor.compose(odom_pose_at(target.stamp)).apply(xy)
    elif target.frame_id == "odom":
        xy = anchor.apply(xy)
    covariance = np.diag([sigma**2, sigma**2, UNKNOWN_SPEED_VAR, UNKNOWN_SPEED_VAR])
    return TargetEstimate(target.stamp, float(xy[0, 0]), float(xy[0, 1]), 0.0, 0.0, covariance,
                          TargetStatus.TRACKING)
