"""Every message we build decodes, with the right fields, by two readers: rosbags' Jazzy typestore and
mcap-ros2-support's CDR decoder working from nothing but our ros2msg schema text."""

import math

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from msgs.geometry import Pose2D
from msgs.messages import LaserScan
from ros2face import messages

STAMP = 1_700_000_000.25


def yaw(q) -> float:
    """The rotation about z of a quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def both(msg):
    """(rosbags' decode, mcap_ros2's decode) of the CDR of `msg`."""
    t = messages.ros_type(msg.__msgtype__)
    data = messages.cdr(msg)
    schema = Schema(id=1, name=t.name, encoding="ros2msg", data=t.schema.encode())
    return messages.decode(data, t.name), DecoderFactory().decoder_for("cdr", schema)(data)


def test_a_scan_keeps_every_range_with_no_return_as_inf_and_its_timing():
    ranges = np.array([1.0, np.inf, 2.5, 12.0], dtype=np.float32)
    scan = LaserScan(STAMP, -math.pi, 0.5, 0.1, 12.0, ranges, np.array([10, 0, 20, 30], np.float32),
                     time_increment=1e-4, scan_time=0.1)
    for m in both(messages.laser_scan(scan, "laser")):
        assert m.header.frame_id == "laser"
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1_700_000_000, 250_000_000)
        np.testing.assert_array_equal(np.asarray(m.ranges, np.float32), ranges)
        np.testing.assert_array_equal(np.asarray(m.intensities), [10, 0, 20, 30])
        assert m.angle_min == pytest.approx(-math.pi) and m.angle_max == pytest.approx(-math.pi + 1.5)
        assert m.angle_increment == pytest.approx(0.5) and m.range_max == pytest.approx(12.0)
        assert m.time_increment == pytest.approx(1e-4) and m.scan_time == pytest.approx(0.1)


def test_odometry_puts_the_pose_in_odom_and_the_measured_twist_in_base_link():
    msg = messages.odometry(STAMP, Pose2D(1.0, -2.0, 2.5), 0.4, -0.3, "odom", "base_link")
    for m in both(msg):
        assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_link")
        p = m.pose.pose
        assert (p.position.x, p.position.y, p.position.z) == (1.0, -2.0, 0.0)
        assert yaw(p.orientation) == pytest.approx(2.5)
        assert (m.twist.twist.linear.x, m.twist.twist.angular.z) == (0.4, -0.3)
        assert len(m.pose.covariance) == 36


def test_tf_carries_each_transform_with_its_frames_and_planar_pose():
    msg = messages.tf_message([(STAMP, "odom", "base_link", Pose2D(1.0, 2.0, -1.0)),
                               (STAMP + 1.0, "base_link", "laser", Pose2D(0.05, 0.0, math.pi))])
    for m in both(msg):
        a, b = m.transforms
        assert (a.header.frame_id, a.child_frame_id, b.header.frame_id, b.child_frame_id) == (
            "odom", "base_link", "base_link", "laser")
        assert (a.transform.translation.x, a.transform.translation.y) == (1.0, 2.0)
        assert yaw(a.transform.rotation) == pytest.approx(-1.0)
        assert abs(yaw(b.transform.rotation)) == pytest.approx(math.pi)
        assert b.header.stamp.sec == 1_700_000_001


def test_cmd_vel_is_a_stamped_twist_or_a_bare_one():
    for m in both(messages.twist_stamped(STAMP, "base_link", 0.5, 1.2)):
        assert m.header.frame_id == "base_link"
        assert (m.twist.linear.x, m.twist.linear.y, m.twist.angular.z) == (0.5, 0.0, 1.2)
    for m in both(messages.twist(-0.1, 0.2)):
        assert (m.linear.x, m.angular.z) == (-0.1, 0.2)


def test_the_target_and_goals_are_poses_in_the_fleet_frame():
    for m in both(messages.pose_stamped(STAMP, "fleet", Pose2D(3.0, 1.0, 0.5))):
        assert (m.header.frame_id, m.pose.position.x, m.pose.position.y) == ("fleet", 3.0, 1.0)
        assert yaw(m.pose.orientation) == pytest.approx(0.5)
    poses = [Pose2D(1.0, 1.0, 0.0), Pose2D(-1.0, 2.0, 1.0)]
    for m in both(messages.pose_array(STAMP, "fleet", poses)):
        assert [(p.position.x, p.position.y) for p in m.poses] == [(1.0, 1.0), (-1.0, 2.0)]
        assert yaw(m.poses[1].orientation) == pytest.approx(1.0)


def test_the_occupancy_grid_is_row_major_along_y_in_percent_with_unknown_as_minus_one():
    occ = np.zeros((4, 3))  # [ix, iy]: 4 cells along x, 3 along y
    occ[2, 0] = 1.0
    occ[1, 2] = 0.5
    occ[0, 1] = 1e-3  # a fading trail mark still shows
    occ[3, 1] = np.nan
    msg = messages.occupancy_grid(STAMP, "fleet", Pose2D(-2.0, -1.5, 0.0), 0.1, occ)
    for m in both(msg):
        assert (m.info.width, m.info.height) == (4, 3)
        assert m.info.resolution == pytest.approx(0.1)
        assert (m.info.origin.position.x, m.info.origin.position.y) == (-2.0, -1.5)
        data = np.asarray(m.data, dtype=np.int8).reshape(3, 4)  # data[iy * width + ix]
        assert data[0, 2] == 100 and data[2, 1] == 50 and data[1, 3] == -1 and data[1, 0] == 1
        assert (data == 0).sum() == 8


def test_a_point_cloud_holds_the_planar_points_as_float32_xyz():
    xy = np.array([[1.0, 2.0], [-3.0, 0.5]])
    for m in both(messages.point_cloud(STAMP, "fleet", xy)):
        assert (m.width, m.height, m.point_step) == (2, 1, 12)
        assert [f.name for f in m.fields] == ["x", "y", "z"] and all(f.datatype == 7 for f in m.fields)
        pts = np.frombuffer(bytes(m.data), dtype="<f4").reshape(-1, 3)
        np.testing.assert_array_equal(pts, [[1.0, 2.0, 0.0], [-3.0, 0.5, 0.0]])


def test_a_stamp_rounds_its_nanoseconds_into_the_seconds():
    t = messages.stamp_msg(1.9999999999)
    assert (t.sec, t.nanosec) == (2, 0)
    assert messages.stamp_seconds(messages.stamp_msg(12.5)) == 12.5
