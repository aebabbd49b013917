"""What the coordinator shows ROS 2: node `follow_fleet` in its namespace (default /fleet), publishing

    target  geometry_msgs/msg/PoseStamped  the planned target pose (fused position, plan heading), frame fleet
    goals   geometry_msgs/msg/PoseArray    one goal per planned robot in the plan's order, facing the target
    map     nav_msgs/msg/OccupancyGrid     the target-centred obstacle map, placed in the fleet frame

once per plan. The plan loop hands a `PlanState`; the courier's thread builds, serializes and publishes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import zenoh

from msgs.geometry import Pose2D
from ros2face import graph, messages
from ros2face.node import Face, Ros2Node
from ros2face.settings import Ros2Settings

NODE_NAME = "follow_fleet"
DEFAULT_NAMESPACE = "/fleet"
FLEET_FRAME = "fleet"


@dataclass(frozen=True, slots=True, eq=False)
class PlanState:
    stamp: float  # the plan's stamp, UNIX s
    target: Pose2D  # fleet frame
    goals: np.ndarray  # (N, 2) fleet frame
    occupancy: np.ndarray  # (cells, cells) [ix, iy] in [0, 1], target frame
    resolution: float  # m per cell
    half: float  # m: the map spans [-half, half) about the target on both axes


def goal_poses(target: Pose2D, goals: np.ndarray) -> list[Pose2D]:
    """Each goal facing the target."""
    return [Pose2D(float(x), float(y), math.atan2(target.y - y, target.x - x))
            for x, y in np.asarray(goals, dtype=np.float64).reshape(-1, 2)]


def map_origin(target: Pose2D, half: float) -> Pose2D:
    """Where cell (0, 0)'s corner lies in the fleet frame: (-half, -half) in the target frame."""
    return target.compose(Pose2D(-half, -half, 0.0))


class CoordinatorFace(Face[PlanState]):
    def __init__(self, session: zenoh.Session, settings: Ros2Settings) -> None:
        node = Ros2Node(session, settings.domain_id, settings.namespace or DEFAULT_NAMESPACE, NODE_NAME)
        types = {name: messages.ros_type(t) for name, t in (
            ("target", "geometry_msgs/msg/PoseStamped"), ("goals", "geometry_msgs/msg/PoseArray"),
            ("map", "nav_msgs/msg/OccupancyGrid"))}
        super().__init__(node, node.advertise_all(types, {"map": graph.QoS(depth=1)}))

    def _publish(self, s: PlanState) -> None:
        pubs = self.publishers
        pubs["target"].publish(messages.cdr(messages.pose_stamped(s.stamp, FLEET_FRAME, s.target)))
        goals = messages.pose_array(s.stamp, FLEET_FRAME, goal_poses(s.target, s.goals))
        pubs["goals"].publish(messages.cdr(goals))
        grid = messages.occupancy_grid(s.stamp, FLEET_FRAME, map_origin(s.target, s.half), s.resolution,
                                       s.occupancy)
        pubs["map"].publish(messages.cdr(grid))
