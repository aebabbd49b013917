"""A target pose from ROS 2 is judged hostile: each bad sample is refused and counted by its reason, only a
valid one is handed to the loop, once, and it lands in the fleet frame whichever frame it came in."""

import math

import numpy as np
import pytest

from msgs.geometry import Pose2D
from msgs.rejections import Rejections
from ros2face import messages
from ros2face.settings import RobotRos2Settings
from ros2face.target_input import TargetInput, TargetPose, to_fleet

NOW = 1_700_000_000.0
KEY = "0/target_pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_x"


def sample(x=2.0, y=1.0, stamp=NOW - 0.05, frame="fleet") -> bytes:
    msg = messages.pose_stamped(0.0, frame, Pose2D(0.0, 0.0, 0.0))
    msg.pose.position.x, msg.pose.position.y = x, y
    if math.isfinite(stamp):
        msg.header.stamp = messages.stamp_msg(stamp)
    return messages.cdr(msg)


@pytest.fixture
def inbox():
    return TargetInput(RobotRos2Settings(enabled=True, target_topic="/target_pose"), extent=100.0,
                       max_clock_skew=0.5, clock=lambda: NOW, rejections=Rejections())


@pytest.mark.parametrize(("payload", "reason"), [
    (sample(x=math.nan), "not_finite"),
    (sample(y=math.inf), "not_finite"),
    (sample(x=1e6), "out_of_range"),
    (sample(stamp=NOW + 5.0), "stamp_future"),
    (sample(stamp=NOW - 5.0), "stamp_stale"),
    (sample(stamp=0.0), "stamp_stale"),
    (sample(frame="map"), "frame_unknown"),
    (sample(frame="r2/base_link"), "frame_unknown"),
    (b"\x00\x01\x00\x00" + b"\xff" * 8, "malformed"),
    (b"", "malformed"),
    (sample() + b"\x00" * 2000, "too_large"),
])
def test_a_hostile_target_pose_is_refused_and_counted_by_reason(inbox, payload, reason):
    inbox.on_sample(KEY, payload, None)
    assert inbox.take() is None
    snapshot = inbox.rejections.snapshot()
    assert snapshot["by_reason"] == {f"ros2_target_{reason}": 1}
    assert snapshot["by_key"] == {KEY: 1}


def test_a_valid_pose_is_taken_once_and_an_older_one_never_replaces_it(inbox):
    inbox.on_sample(KEY, sample(x=3.0, stamp=NOW - 0.1), None)
    inbox.on_sample(KEY, sample(x=9.0, stamp=NOW - 0.2), None)
    assert inbox.take() == TargetPose(pytest.approx(NOW - 0.1), "fleet", 3.0, 1.0)
    assert inbox.take() is None
    assert inbox.rejections.snapshot()["by_reason"] == {"ros2_target_out_of_order": 1}
    assert inbox.accepted == 1


def test_a_pose_in_odom_or_base_link_is_moved_into_the_fleet_frame():
    anchor = Pose2D(10.0, 0.0, math.pi / 2)  # odom's origin at (10, 0) in the fleet frame, x along fleet +y
    robot = Pose2D(1.0, 0.0, math.pi / 2)  # in odom: 1 m along odom x, facing odom +y

    def at(_t: float) -> Pose2D:
        return robot

    fleet = to_fleet(TargetPose(NOW, "fleet", 2.0, 3.0), anchor, at, 0.3)
    odom = to_fleet(TargetPose(NOW, "odom", 2.0, 0.0), anchor, at, 0.3)
    base = to_fleet(TargetPose(NOW, "base_link", 2.0, 0.0), anchor, at, 0.3)
    assert (fleet.x, fleet.y) == (2.0, 3.0)
    assert (odom.x, odom.y) == pytest.approx((10.0, 2.0))
    # 2 m ahead of the robot (odom (1, 2)) is fleet (10 - 2, 1)
    assert (base.x, base.y) == pytest.approx((8.0, 1.0))
    assert fleet.status.name == "TRACKING" and fleet.frame_id == "fleet"
    np.testing.assert_allclose(np.diag(fleet.covariance)[:2], [0.09, 0.09])
