"""The `[ros2]` table of robot.toml and fleet.toml: whether and how a process shows itself to ROS 2.

Off by default. Imports nothing outside the standard library, msgs and ros2face.graph, so a robot without
the `ros2` extra (rosbags, xxhash) still loads its config; with `enabled` and the extra missing, the load
fails naming ros2.enabled, before anything starts.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

from msgs.config import param
from msgs.errors import ConfigError
from ros2face import graph


def _check(value: str, check, key: str) -> None:
    try:
        check(value)
    except ValueError as exc:
        raise ConfigError(f"{key}: {exc}") from exc


@dataclass(frozen=True)
class Ros2Settings:
    enabled: bool = param(False, "publish this process's topics as rmw_zenoh does, with their liveliness "
                                 "tokens, so ROS 2 tools see them (docs/ros2.md)")
    domain_id: int = param(0, "ROS_DOMAIN_ID of the ROS 2 machines that should see this process", lo=0,
                           hi=graph.MAX_DOMAIN_ID)
    namespace: str = param("", "ROS 2 namespace of this process's node and topics; empty: /<robot id> on a "
                               "robot, /fleet on the coordinator")

    def __post_init__(self) -> None:
        if self.namespace:
            _check(self.namespace, graph.check_namespace, "ros2.namespace")
        if self.enabled:
            missing = [m for m in ("rosbags", "xxhash") if importlib.util.find_spec(m) is None]
            if missing:
                raise ConfigError(f"ros2.enabled: the ROS 2 face needs {' and '.join(missing)}: pip install "
                                  "'socialfollow[ros2]'")


@dataclass(frozen=True)
class RobotRos2Settings(Ros2Settings):
    cmd_vel_stamped: bool = param(True, "cmd_vel as geometry_msgs/TwistStamped (Jazzy's Nav2 default); "
                                        "false: geometry_msgs/Twist")
    target_topic: str = param("", "take the target from this geometry_msgs/PoseStamped topic (relative to "
                                  "the namespace unless it starts with /), frames fleet, odom or base_link; "
                                  "empty: off")
    target_max_age: float = param(0.5, "a target pose older than this on arrival is refused (and counted)",
                                  "s", lo=0.01, hi=10.0)
    target_sigma: float = param(0.3, "position standard deviation given to a target pose from ROS 2", "m",
                                lo=0.01, hi=10.0)
    target_max_bytes: int = param(1024, "a larger target pose sample is refused unread", "B", lo=64,
                                  hi=65536)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.target_topic:
            _check(self.target_topic, lambda t: graph.fully_qualified("/", t), "ros2.target_topic")


@dataclass(frozen=True)
class CoordinatorRos2Settings(Ros2Settings):
    record: str = param("foxglove", "what --record writes: Foxglove schemas (protobuf), ROS 2 schemas "
                                    "(ros2msg + CDR, for ros2 bag and Foxglove's ROS 2 panels), or both (the "
                                    "ROS 2 file beside, <name>.ros2.mcap)",
                        choices=("foxglove", "ros2", "both"))
