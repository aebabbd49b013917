"""The interfaces every socialfollow process speaks: messages, SE(2) geometry, wire codec, key space.

The names below load on first use (PEP 562): `msgs.keys`, `msgs.framing` and `msgs.zenoh_config` import
without numpy, so the operator's e-stop command line starts fast.
"""

import importlib

_HOMES = {
    "ConfigError": "msgs.errors",
    "DecodeError": "msgs.errors",
    "Pose2D": "msgs.geometry",
    "wrap_angle": "msgs.geometry",
    **{name: "msgs.messages" for name in ("CommandKind", "FleetCommand", "FormationPlan", "LaserScan",
                                          "Odometry", "RobotMode", "RobotReport", "TargetEstimate",
                                          "TargetStatus", "WheelState")},
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name not in _HOMES:
        raise AttributeError(f"module 'msgs' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)
