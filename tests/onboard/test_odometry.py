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


def _turned(pose, center, angle):
    c, s = math.cos(angle), math.sin(angle)
    px, py = pose[0] - center[0], pose[1] - center[1]
    return np.array([center[0] + c * px - s * py, center[1] + s * px + c * py, pose[2] + angle])


def test_heading_corrections_turn_every_remembered_pose_whichever_are_read_between():
    h = PoseHistory(capacity=8)
    truth = {}
    rng = np.random.default_rng(3)
    for k in range(20):
        pose = np.array([0.1 * k, 0.05 * k, 0.02 * k])
        h.add(Odometry(float(k), Pose2D(*pose), 0.1, 0.02))
        truth[k] = pose
        truth = {t: p for t, p in truth.items() if t > k - 8}  # the history keeps the last 8
        center, angle = rng.normal(size=2), float(rng.normal(0.0, 0.02))
        h.turn(center, angle)
        truth = {t: _turned(p, center, angle) for t, p in truth.items()}
        if k % 3 == 0:  # read a pose now and then: corrections are applied whenever a pose is read
            np.testing.assert_allclose(h.at(float(k)), truth[k], atol=1e-12)
    for t, pose in truth.items():
        np.testing.assert_allclose(h.at(float(t)), pose, atol=1e-12)
    stamps = np.array(sorted(truth), dtype=float)
    np.testing.assert_allclose(h.at(stamps), [truth[t] for t in sorted(truth)], atol=1e-12)


def test_corrections_while_the_wheels_are_silent_all_reach_the_pose():
    h = PoseHistory(capacity=4)
    h.add(Odometry(0.0, Pose2D(1.0, 0.0, 0.0), 0.0, 0.0))
    h.add(Odometry(1.0, Pose2D(2.0, 0.0, 0.0), 0.0, 0.0))
    for _ in range(1000):  # scans keep correcting the heading; no odometry arrives
        h.turn(np.zeros(2), 0.001)
    np.testing.assert_allclose(h.at(0.0), [math.cos(1.0), math.sin(1.0), 1.0], atol=1e-9)
    np.testing.assert_allclose(h.at(1.0), [2 * math.cos(1.0), 2 * math.sin(1.0), 1.0], atol=1e-9)


def test_odometry_turns_about_the_given_point():
    odo = DiffDriveOdometry(CFG)
    odo.update(WheelState(0.0, 0.0, 0.0, 0.0, 0.0))
    odo.pose = Pose2D(2.0, 1.0, 0.5)
    odo.turn(np.array([1.0, 1.0]), math.pi / 2)
    assert (odo.pose.x, odo.pose.y, odo.pose.theta) == pytest.approx((1.0, 2.0, 0.5 + math.pi / 2))
