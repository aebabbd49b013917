import numpy as np

from onboard.scan_motion import ScanMotion


def wall(x0: float) -> np.ndarray:
    return np.stack([np.full(60, x0), np.linspace(-0.6, 0.6, 60)], axis=-1)


def test_first_scan_has_no_motion_then_a_static_wall_stands_still_while_the_robot_drives():
    sm = ScanMotion()
    odom = wall(1.0)
    assert sm.update(odom - [0.0, 0.0], odom, np.zeros(2), 0.0) is None
    # the robot drove 0.07 m towards the wall: in base_link the wall came closer, in odom it did not move
    robot = np.array([0.07, 0.0])
    speeds = sm.update(odom - robot, odom, robot, 0.1)
    assert speeds.shape == (60,) and np.all(speeds == 0.0)


def test_a_person_stepping_towards_the_robot_closes_at_its_speed_one_walking_away_does_not():
    sm = ScanMotion(reach=1.5)
    person = np.array([[0.8, 0.3]])
    far = np.array([[3.0, 0.0]])
    sm.update(np.vstack([person, far]), np.vstack([person, far]), np.zeros(2), 0.0)
    moved = person - [0.1, 0.0]  # 0.1 m in 0.1 s: 1 m/s towards the robot
    speeds = sm.update(np.vstack([moved, far]), np.vstack([moved, far]), np.zeros(2), 0.1)
    closing = np.hypot(*person[0]) - np.hypot(*moved[0])  # the radial part of the step
    assert np.isclose(speeds[0], (closing - sm.noise) / 0.1)
    assert speeds[1] == 0.0
    away = moved + [0.3, 0.0]  # now walking away: it no longer closes in
    assert sm.update(away, away, np.zeros(2), 0.2)[0] == 0.0


def test_a_return_with_nothing_near_it_in_the_last_scan_counts_as_fast():
    sm = ScanMotion()
    sm.update(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(2), 0.0)
    speeds = sm.update(np.array([[0.5, 0.0]]), np.array([[0.5, 0.0]]), np.zeros(2), 0.1)
    assert speeds[0] == sm.max_speed
