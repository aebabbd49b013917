"""What a robot shows ROS 2: node `follow_onboard` in its namespace (default /<robot id>), publishing

    scan     sensor_msgs/msg/LaserScan       each revolution as the lidar gave it, frame laser (sensor QoS)
    odom     nav_msgs/msg/Odometry           odometry pose in odom, measured (v, w) in base_link
    tf       tf2_msgs/msg/TFMessage          odom -> base_link (odometry), base_link -> laser (the mount)
    cmd_vel  geometry_msgs/msg/TwistStamped  what the robot commanded after its safety governor (or Twist)

relative names, so /r1/tf holds r1's frames under their plain names (the Nav2 multi-robot convention), and,
with `target_topic` set, a subscription to a target pose (ros2face.target_input). The loop hands a
`RobotState` per cycle; the courier's thread serializes and publishes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import zenoh

from msgs.geometry import Pose2D
from msgs.messages import LaserScan
from ros2face import graph, messages
from ros2face.node import Face, Ros2Node
from ros2face.settings import RobotRos2Settings
from ros2face.target_input import TYPE as TARGET_TYPE
from ros2face.target_input import TargetInput

NODE_NAME = "follow_onboard"
ODOM_FRAME, BASE_FRAME, LASER_FRAME = "odom", "base_link", "laser"


@dataclass(frozen=True, slots=True, eq=False)
class RobotState:
    """One cycle as the loop saw it."""

    stamp: float  # UNIX s of the cycle
    scan: LaserScan | None  # the revolution this cycle used, if a new one
    odom_pose: Pose2D  # odometry pose, odom frame
    v: float  # measured body speed, m/s
    w: float  # rad/s
    cmd_v: float  # commanded (governed) body speed
    cmd_w: float


def namespace(settings: RobotRos2Settings, robot_id: str) -> str:
    return settings.namespace or f"/{robot_id}"


class RobotFace(Face[RobotState]):
    def __init__(self, session: zenoh.Session, settings: RobotRos2Settings, robot_id: str, mount: Pose2D,
                 target: TargetInput | None = None) -> None:
        self.settings = settings
        self.mount = mount
        node = Ros2Node(session, settings.domain_id, namespace(settings, robot_id), NODE_NAME)
        cmd_type = "geometry_msgs/msg/TwistStamped" if settings.cmd_vel_stamped else "geometry_msgs/msg/Twist"
        types = {name: messages.ros_type(t) for name, t in (
            ("scan", "sensor_msgs/msg/LaserScan"), ("odom", "nav_msgs/msg/Odometry"),
            ("tf", "tf2_msgs/msg/TFMessage"), ("cmd_vel", cmd_type))}
        publishers = node.advertise_all(types, {"scan": graph.SENSOR_QOS, "tf": graph.TF_QOS})
        self.target = target
        if settings.target_topic and target is not None:
            t = messages.ros_type(TARGET_TYPE)
            node.subscribe(settings.target_topic, t.name, t.hash, graph.DEFAULT_QOS, target.on_sample)
        super().__init__(node, publishers)

    def _publish(self, s: RobotState) -> None:
        pubs = self.publishers
        if s.scan is not None:
            pubs["scan"].publish(messages.cdr(messages.laser_scan(s.scan, LASER_FRAME)))
        pubs["odom"].publish(messages.cdr(messages.odometry(s.stamp, s.odom_pose, s.v, s.w, ODOM_FRAME,
                                                            BASE_FRAME)))
        transforms = [(s.stamp, ODOM_FRAME, BASE_FRAME, s.odom_pose),
                      (s.stamp, BASE_FRAME, LASER_FRAME, self.mount)]
        pubs["tf"].publish(messages.cdr(messages.tf_message(transforms)))
        if self.settings.cmd_vel_stamped:
            cmd = messages.twist_stamped(s.stamp, BASE_FRAME, s.cmd_v, s.cmd_w)
        else:
            cmd = messages.twist(s.cmd_v, s.cmd_w)
        pubs["cmd_vel"].publish(messages.cdr(cmd))
