"""ROS 2 messages from our data, serialized to CDR by rosbags' Jazzy typestore (not by hand).

Each builder returns a rosbags message object; `cdr(msg)` is what goes on the wire and into a ROS 2 MCAP
(little-endian CDR with its 4-byte encapsulation header, as rmw_zenoh and rosbag2 write it). `TYPES` holds
every type we use with its RIHS01 hash and ros2msg schema text. SI units, REP-103 frames; a planar pose is
a rotation about z.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from msgs.geometry import Pose2D
from msgs.messages import LaserScan


@cache
def typestore() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True, slots=True)
class RosType:
    name: str  # "sensor_msgs/msg/LaserScan"
    hash: str  # "RIHS01_<64 hex>"
    schema: str  # ros2msg text: the definition, then each dependency under a "MSG: pkg/Type" banner


@cache
def ros_type(name: str) -> RosType:
    ts = typestore()
    return RosType(name, ts.hash_rihs01(name), ts.generate_msgdef(name, ros_version=2)[0])


def cdr(msg: Any) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def decode(data: bytes, name: str) -> Any:
    """The message of type `name` in `data`; raises what rosbags raises on a malformed buffer."""
    return typestore().deserialize_cdr(data, name)


def _t(name: str) -> Any:
    return typestore().types[name]


def stamp_msg(t: float) -> Any:
    """builtin_interfaces/Time of UNIX seconds `t`, nanoseconds rounded (carried into the seconds). Split
    before scaling: t * 1e9 of a UNIX time is beyond float64's integer precision (256 ns steps)."""
    sec = math.floor(t)
    ns = round((t - sec) * 1e9)
    return _t("builtin_interfaces/msg/Time")(sec=sec + ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def header(t: float, frame_id: str) -> Any:
    return _t("std_msgs/msg/Header")(stamp=stamp_msg(t), frame_id=frame_id)


def quaternion(theta: float) -> Any:
    return _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def pose(p: Pose2D) -> Any:
    point = _t("geometry_msgs/msg/Point")(x=p.x, y=p.y, z=0.0)
    return _t("geometry_msgs/msg/Pose")(position=point, orientation=quaternion(p.theta))


def laser_scan(scan: LaserScan, frame_id: str) -> Any:
    """sensor_msgs/LaserScan: the same fields (an invalid return stays inf, as REP-117 asks)."""
    return _t("sensor_msgs/msg/LaserScan")(
        header=header(scan.stamp, frame_id), angle_min=scan.angle_min, angle_max=scan.angle_max,
        angle_increment=scan.angle_increment, time_increment=scan.time_increment, scan_time=scan.scan_time,
        range_min=scan.range_min, range_max=scan.range_max,
        ranges=np.asarray(scan.ranges, dtype=np.float32),
        intensities=np.asarray(scan.intensities, dtype=np.float32))


def odometry(t: float, p: Pose2D, v: float, w: float, frame_id: str, child_frame_id: str) -> Any:
    """nav_msgs/Odometry: pose in `frame_id`, twist (v along x, w about z) in `child_frame_id`. Covariances
    are left zero: our odometry does not estimate them."""
    zeros = np.zeros(36, dtype=np.float64)
    return _t("nav_msgs/msg/Odometry")(
        header=header(t, frame_id), child_frame_id=child_frame_id,
        pose=_t("geometry_msgs/msg/PoseWithCovariance")(pose=pose(p), covariance=zeros),
        twist=_t("geometry_msgs/msg/TwistWithCovariance")(twist=twist(v, w), covariance=zeros.copy()))


def _vector(x: float, y: float, z: float = 0.0) -> Any:
    return _t("geometry_msgs/msg/Vector3")(x=x, y=y, z=z)


def tf_message(transforms: Sequence[tuple[float, str, str, Pose2D]]) -> Any:
    """tf2_msgs/TFMessage of (stamp, parent, child, child's pose in parent)."""
    transform, stamped = _t("geometry_msgs/msg/Transform"), _t("geometry_msgs/msg/TransformStamped")
    ts = [stamped(header=header(t, parent), child_frame_id=child,
                  transform=transform(translation=_vector(p.x, p.y), rotation=quaternion(p.theta)))
          for t, parent, child, p in transforms]
    return _t("tf2_msgs/msg/TFMessage")(transforms=ts)


def twist(v: float, w: float) -> Any:
    """geometry_msgs/Twist of a differential drive: v along x, w about z."""
    return _t("geometry_msgs/msg/Twist")(linear=_vector(v, 0.0), angular=_vector(0.0, 0.0, w))


def twist_stamped(t: float, frame_id: str, v: float, w: float) -> Any:
    return _t("geometry_msgs/msg/TwistStamped")(header=header(t, frame_id), twist=twist(v, w))


def pose_stamped(t: float, frame_id: str, p: Pose2D) -> Any:
    return _t("geometry_msgs/msg/PoseStamped")(header=header(t, frame_id), pose=pose(p))


def pose_array(t: float, frame_id: str, poses: Sequence[Pose2D]) -> Any:
    return _t("geometry_msgs/msg/PoseArray")(header=header(t, frame_id), poses=[pose(p) for p in poses])


def occupancy_grid(t: float, frame_id: str, origin: Pose2D, resolution: float, occupancy: np.ndarray) -> Any:
    """nav_msgs/OccupancyGrid of `occupancy` ([ix, iy] in [0, 1], NaN unknown): cell (0, 0)'s corner at
    `origin`, rows along y (the message is row-major: data[iy * width + ix]), 1-100 for any mark (rounded
    up: a fading trail mark of 0.001 still shows), 0 free, -1 unknown."""
    occ = np.asarray(occupancy, dtype=np.float64)
    cells = np.where(np.isfinite(occ), np.clip(np.ceil(occ * 100.0), 0, 100), -1).astype(np.int8)
    width, height = occ.shape
    info = _t("nav_msgs/msg/MapMetaData")(map_load_time=stamp_msg(t), resolution=float(resolution),
                                         width=width, height=height, origin=pose(origin))
    return _t("nav_msgs/msg/OccupancyGrid")(header=header(t, frame_id), info=info,
                                           data=np.ascontiguousarray(cells.T).reshape(-1))


def point_cloud(t: float, frame_id: str, xy: np.ndarray) -> Any:
    """sensor_msgs/PointCloud2 of planar points: fields x, y, z (float32, z = 0), one unordered row."""
    pts = np.zeros((len(xy), 3), dtype="<f4")
    pts[:, :2] = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
    field = _t("sensor_msgs/msg/PointField")
    fields = [field(name=n, offset=4 * i, datatype=field.FLOAT32, count=1) for i, n in enumerate("xyz")]
    return _t("sensor_msgs/msg/PointCloud2")(
        header=header(t, frame_id), height=1, width=len(pts), fields=fields, is_bigendian=False,
        point_step=12, row_step=12 * len(pts), data=pts.reshape(-1).view(np.uint8), is_dense=True)


def string(text: str) -> Any:
    return _t("std_msgs/msg/String")(data=text)
