import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.safety import (
    SafetyAction,
    SafetyConfig,
    SafetyGovernor,
    path_distance,
    stoppable_speed,
    stopping_distance,
)

CFG = SafetyConfig()
FAR_WALL = np.array([[8.0, y] for y in np.linspace(-3, 3, 30)])  # nothing near: only limits act

finite = st.floats(-10.0, 10.0, allow_nan=False)
any_float = st.one_of(finite, st.just(math.nan), st.just(math.inf), st.just(-math.inf))


def fresh(now):
    return {"scan": now, "odom": now}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(finite, finite, st.floats(0.0, 0.3)), min_size=1, max_size=40))
def test_output_never_breaks_velocity_or_acceleration_limits(commands):
    gov = SafetyGovernor(CFG)
    now, last = 0.0, (0.0, 0.0)
    for k, (v, w, dt) in enumerate(commands):
        now += dt
        out = gov.step(v, w, now, FAR_WALL, fresh(now))
        assert CFG.v_min <= out.v <= CFG.v_max and abs(out.w) <= CFG.w_max
        # from rest at start-up the first cycle may ramp over max_dt (there is no earlier cycle to measure
        # from)
        step = CFG.max_dt if k == 0 else min(dt, CFG.max_dt)
        assert abs(out.v - last[0]) <= CFG.a_max * step + 1e-12
        assert abs(out.w - last[1]) <= CFG.alpha_max * step + 1e-12
        last = (out.v, out.w)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["scan", "odom", "target", "plan"]), st.floats(0.0, 0.7), st.floats(0.01, 0.09))
def test_stale_input_gives_zero_at_the_first_cycle_past_its_timeout(name, v, period):
    gov = SafetyGovernor(CFG)
    timeout = {
        "scan": CFG.scan_timeout,
        "odom": CFG.odom_timeout,
        "target": CFG.target_timeout,
        "plan": CFG.plan_timeout,
    }[name]
    stamp_of_input = 0.0
    now = 0.0
    while True:
        now += period
        stamps = {"scan": now, "odom": now, name: stamp_of_input}
        out = gov.step(v, 0.0, now, FAR_WALL, stamps)
        if now - stamp_of_input > timeout:
            assert (out.v, out.w) == (0.0, 0.0) and out.action is SafetyAction.STOP
            assert out.reason == f"stale:{name}"
            break
        assert out.action is not SafetyAction.STOP


@settings(max_examples=200, deadline=None)
@given(any_float, any_float, any_float, any_float, st.integers(0, 29))
def test_nan_anywhere_gives_zero(v, w, scan_stamp, point_value, index):
    if all(math.isfinite(x) for x in (v, w, scan_stamp, point_value)):
        return
    gov = SafetyGovernor(CFG)
    gov.step(0.3, 0.0, 0.0, FAR_WALL, fresh(0.0))
    pts = FAR_WALL.copy()
    pts[index, 0] = point_value
    out = gov.step(v, w, 0.1, pts, {"scan": scan_stamp, "odom": 0.1})
    assert (out.v, out.w) == (0.0, 0.0) and out.action is SafetyAction.STOP


@settings(max_examples=200, deadline=None)
@given(st.floats(0.05, 0.7), st.floats(0.0, 1.0), st.floats(-0.2, 0.2))
def test_obstacle_inside_the_stop_zone_gives_zero_forward_speed(v, fraction, lateral):
    gov = SafetyGovernor(CFG)
    gov.last_v = v  # already driving at v
    gov.last_time = 0.0
    d_stop = stopping_distance(v, CFG.reaction_time, CFG.a_max) + CFG.stop_margin
    obstacle = np.array([[CFG.robot_radius + fraction * d_stop * 0.5, lateral]])
    out = gov.step(v, 0.0, 0.1, obstacle, fresh(0.1))
    assert out.v == 0.0 and out.action is SafetyAction.STOP


def test_obstacle_in_the_slowdown_zone_slows_and_a_clear_path_passes():
    gov = SafetyGovernor(CFG)
    gov.last_v, gov.last_time = 0.5, 0.0
    d_stop = stopping_distance(0.5, CFG.reaction_time, CFG.a_max) + CFG.stop_margin
    ahead = np.array([[CFG.robot_radius + d_stop + 0.5 * CFG.slowdown_distance, 0.0]])
    slowed = gov.step(0.5, 0.0, 0.1, ahead, fresh(0.1))
    assert slowed.action is SafetyAction.SLOWDOWN and 0.0 < slowed.v < 0.5
    gov2 = SafetyGovernor(CFG)
    gov2.last_v, gov2.last_time = 0.5, 0.0
    clear = gov2.step(0.5, 0.0, 0.1, FAR_WALL, fresh(0.1))
    assert clear.action is SafetyAction.PASS and clear.v == 0.5


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=20))
def test_estop_latch_holds_until_released(commands):
    gov = SafetyGovernor(CFG)
    gov.estop()
    now = 0.0
    for v, w in commands:
        now += 0.1
        out = gov.step(v, w, now, FAR_WALL, fresh(now))
        assert (out.v, out.w) == (0.0, 0.0) and out.action is SafetyAction.ESTOP
    gov.release()
    now += 0.1
    out = gov.step(0.5, 0.0, now, FAR_WALL, fresh(now))
    assert out.action is not SafetyAction.ESTOP and out.v > 0.0


def test_path_distance_follows_the_arc_not_the_heading():
    # turning left at R = 1 m: a point at (1, 1) lies on the path a quarter circle ahead, (1, -1) does not
    assert math.isclose(path_distance(np.array([[1.0, 1.0]]), 0.5, 0.5, 0.25), math.pi / 2, rel_tol=1e-9)
    assert path_distance(np.array([[1.0, -1.0]]), 0.5, 0.5, 0.25) == math.inf
    # straight: the point behind is not on the path, the one ahead is
    assert path_distance(np.array([[-1.0, 0.0], [2.0, 0.1]]), 0.5, 0.0, 0.25) == 2.0


@settings(max_examples=200, deadline=None)
@given(st.floats(0.01, 5.0), st.floats(0.0, 1.0), st.floats(0.1, 5.0), st.floats(0.0, 2.0))
def test_stoppable_speed_stops_short_of_something_closing_in(distance, reaction, decel, closing):
    v = stoppable_speed(distance, reaction, decel, closing)
    used = stopping_distance(v, reaction, decel) + closing * (reaction + v / decel)
    if closing * reaction >= distance:
        assert v == 0.0
    else:
        assert v > 0.0 and math.isclose(used, distance, rel_tol=1e-9, abs_tol=1e-12)


def test_a_person_beside_the_path_ahead_caps_speed_and_one_behind_does_not():
    # 0.3 m to the side of a straight path (off the swept band) and 0.3 m ahead: not on the arc, but close
    # enough that a person there can step into it faster than the robot brakes from 0.7 m/s.
    beside = np.array([[0.3, CFG.robot_radius + 0.3]])
    gov = SafetyGovernor(CFG)
    gov.last_v, gov.last_time = 0.7, 0.0
    out = gov.step(0.7, 0.0, 0.1, beside, fresh(0.1))
    gap = math.hypot(*beside[0]) - CFG.robot_radius
    cap = stoppable_speed(gap - CFG.near_margin, CFG.reaction_time, CFG.a_max, CFG.closing_speed)
    assert out.action is SafetyAction.SLOWDOWN and out.reason.startswith("near:")
    assert math.isclose(out.v, max(cap, 0.7 - CFG.a_max * 0.1))
    behind = -beside
    gov2 = SafetyGovernor(CFG)
    gov2.last_v, gov2.last_time = 0.7, 0.0
    measured = gov2.step(0.7, 0.0, 0.1, beside, fresh(0.1), point_speeds=np.zeros(1))
    assert measured.v == 0.7  # a wall there, measured standing still, is left to the path rules
    gov2 = SafetyGovernor(CFG)
    gov2.last_v, gov2.last_time = 0.7, 0.0
    assert gov2.step(0.7, 0.0, 0.1, behind, fresh(0.1)).v == 0.7


def test_something_touching_the_front_stops_at_once_but_lets_the_robot_turn_away():
    touching = np.array([[0.1, CFG.robot_radius]])  # beside the front, inside the near margin
    gov = SafetyGovernor(CFG)
    gov.last_v, gov.last_w, gov.last_time = 0.5, 0.0, 0.0
    out = gov.step(0.5, 1.0, 0.1, touching, fresh(0.1))
    assert out.action is SafetyAction.STOP and out.reason.startswith("near:")
    assert out.v == 0.0 and out.w == CFG.alpha_max * 0.1


def test_scan_motion_of_the_wrong_shape_or_negative_stops():
    for speeds in (np.zeros(2), np.array([-1.0]), np.array([math.nan])):
        gov = SafetyGovernor(CFG)
        out = gov.step(0.3, 0.0, 0.0, np.array([[2.0, 0.0]]), fresh(0.0), point_speeds=speeds)
        assert (out.v, out.w, out.reason) == (0.0, 0.0, "malformed:scan_motion")


def test_a_person_standing_against_the_side_stops_a_tight_turn_into_them():
    """The fast fleet's one collision (crowd, seed 13): a return at (0.01, 0.19) m, measured standing still,
    and the accelerated command (0.1 m/s, 0.71 rad/s), a turn about a centre 0.14 m to the left, inside the
    body. The arc formula put the return most of a circle along that turn; every path starts overlapping
    it."""
    against = np.array([[0.01, 0.19]])
    assert path_distance(against, 0.1, 0.71, CFG.robot_radius + CFG.lateral_margin) == 0.01
    gov = SafetyGovernor(CFG)
    gov.last_v, gov.last_w, gov.last_time = 0.0, 1.0, 0.0
    out = gov.step(0.21, 0.38, 0.1, against, fresh(0.1), point_speeds=np.zeros(1))
    assert out.action is SafetyAction.STOP and out.reason.startswith("obstacle:")
    assert out.v == 0.0
    # behind the centre it is not on the way: turning and driving on is left alone
    behind = np.array([[-0.05, 0.19]])
    gov2 = SafetyGovernor(CFG)
    gov2.last_v, gov2.last_w, gov2.last_time = 0.2, 0.7, 0.0
    assert gov2.step(0.2, -0.7, 0.1, behind, fresh(0.1), point_speeds=np.zeros(1)).v > 0.0


def test_a_robot_inside_its_margin_beside_a_wall_drives_on_where_it_comes_no_nearer():
    """The wall runs along y = 0.24 m, nearer the centre than robot_radius + lateral_margin (0.25 m): every
    path overlaps it at full margin. Straight on (parallel) and away from it may drive; into it may not."""
    wall = np.array([[x, 0.24] for x in np.linspace(-1.0, 2.0, 151)])
    still = np.zeros(len(wall))

    def drive(w):
        gov = SafetyGovernor(CFG)
        gov.last_v, gov.last_w, gov.last_time = 0.3, w, 0.0
        return gov.step(0.3, w, 0.1, wall, fresh(0.1), point_speeds=still)

    assert drive(0.0).v == 0.3 and drive(0.0).action is SafetyAction.PASS
    assert drive(-0.5).v == 0.3  # turning right, away from the wall on the left
    into = drive(0.5)
    assert into.v == 0.0 and into.action is SafetyAction.STOP
    # nearer still than robot_radius + inside_slack: the wall touches the body, and nothing forward passes
    wall[:, 1] = 0.205
    assert drive(-0.5).v == 0.0
