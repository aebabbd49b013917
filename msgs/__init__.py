"""The interfaces every socialfollow process speaks: messages, SE(2) geometry, wire codec, key space."""

from msgs.errors import ConfigError, DecodeError
from msgs.geometry import Pose2D, wrap_angle
from msgs.messages import (
    CommandKind,
    FleetCommand,
    FormationPlan,
    LaserScan,
    Odometry,
    RobotMode,
    RobotReport,
    TargetEstimate,
    TargetStatus,
    WheelState,
)

__all__ = [
    "CommandKind",
    "ConfigError",
    "DecodeError",
    "FleetCommand",
    "FormationPlan",
    "LaserScan",
    "Odometry",
    "Pose2D",
    "RobotMode",
    "RobotReport",
    "TargetEstimate",
    "TargetStatus",
    "WheelState",
    "wrap_angle",
]
