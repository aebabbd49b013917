import math

import numpy as np
import pytest

from msgs.geometry import Pose2D
from msgs.messages import Odometry, WheelState
from onboard.odometry import DiffDriveOdometry, OdometryConfig, PoseHistory

CFG = OdometryConfig(wheel_radius=0.05, track_width=0.3)


def drive(odo, v, w, seconds, dt=0.01, t0=0.0, pos=(0.0, 0.0)):
    wl = (v - 0.5 * w * CFG.track_width) / CFG.wheel_radius
    wr = (v + 0.5 * w * CFG.track_width) / CFG.wheel_radius
    left, right = pos
    out = None
    for k in range(int(round(seconds / dt)) + 1):
        t = t0 + k * dt
        out = odo.update(WheelState(t, left + wl * k * dt, right + wr * k * dt, wl, wr))
    return out


def test_straight_line_travels_v_times_t():
    odom = drive(DiffDriveOdometry(CFG), 0.5, 0.0, 2.0)
    assert odom.pose.x == pytest.approx(1.0) and odom.pose.y == pytest.approx(0.0)
    assert odom.v == pytest.approx(0.5) and odom.w == pytest.approx(0.0)


def test_constant_arc_lands_on_the_circle_exactly():
    # v = 0.5, w = 0.5: radius 1 m; after pi seconds a quarter circle: (1, 1), heading pi/2
    odom = drive(DiffDriveOdometry(CFG), 0.5, 0.5, math.pi, dt=math.pi / 50)
    assert odom.pose.x == pytest.approx(1.0) and odom.pose.y == pytest.approx(1.0)
    assert odom.pose.theta == pytest.approx(math.pi / 2)


def test_turn_in_place_does_not_translate():
    odom = drive(DiffDriveOdometry(CFG), 0.0, 1.0, 1.0)
    assert np.hypot(odom.pose.x, odom.pose.y) < 1e-12 and odom.pose.theta == pytest.approx(1.0)


def test_wheel_sign_flips_a_reversed_motor():
    flipped = DiffDriveOdometry(OdometryConfig(wheel_radius=0.05, track_width=0.3, left_sign=-1))
    wr = 10.0
    flipped.update(WheelState(0.0, 0.0, 0.0, 0.0, 0.0))
    odom = flipped.update(WheelState(0.1, -1.0, 1.0, -wr, wr))  # raw left encoder counts backwards
    assert odom.pose.theta == pytest.approx(0.0) and odom.pose.x == pytest.approx(0.05)


def test_non_finite_or_old_wheel_state_is_rejected_and_keeps_the_pose():
    odo = DiffDriveOdometry(CFG)
    drive(odo, 0.5, 0.0, 1.0)
    before = odo.pose
    assert odo.update(WheelState(2.0, math.nan, 0.0, 0.0, 0.0)) is None
    assert odo.update(WheelState(0.5, 100.0, 100.0, 0.0, 0.0)) is None
    assert odo.pose == before


def test_wheel_speeds_invert_the_kinematics():
    odo = DiffDriveOdometry(CFG)
    left, right = odo.wheel_speeds(0.4, -0.8)
    odo.update(WheelState(0.0, 0.0, 0.0, left, right))
    assert odo.v == pytest.approx(0.4) and odo.w == pytest.approx(-0.8)


def test_pose_history_interpolates_and_unwraps_heading():
    h = PoseHistory()
    h.add(Odometry(0.0, Pose2D(0.0, 0.0, 3.0), 1.0, 0.0))
    h.add(Odometry(1.0, Pose2D(1.0, 2.0, -3.0), 1.0, 0.0))  # +0.28 rad across the +-pi seam
    x, y, th = h.at(0.5)
    assert (x, y) == pytest.approx((0.5, 1.0))
    assert math.remainder(th - (3.0 + 0.5 * (2 * math.pi - 6.0)), 2 * math.pi) == pytest.approx(
        0.0, abs=1e-12
    )
    np.testing.assert_allclose(h.at(np.array([0.0, 1.0]))[:, :2], [[0.0, 0.0], [1.0, 2.0]])


def test_pose_history_extrapolates_a_short_way_with_the_last_velocity():
    h = PoseHistory(max_extrapolation=0.2)
    h.add(Odometry(0.0, Pose2D(0.0, 0.0, 0.0), 1.0, 0.0))
    h.add(Odometry(1.0, Pose2D(1.0, 0.0, 0.0), 1.0, 0.0))
    assert h.at(1.1)[0] == pytest.approx(1.1)
    assert h.at(5.0)[0] == pytest.approx(1.2)  # capped
