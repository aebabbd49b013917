"""Every decodable payload is a validated message or a DecodeError naming the field (msgs.validate).

The oracle below states each field's range independently of msgs.validate; hypothesis draws every value
from the whole finite float range (1e308, -1e-300, ...) with good values mixed in.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msgs import (
    CommandKind,
    DecodeError,
    FleetCommand,
    FormationPlan,
    LaserScan,
    Odometry,
    Pose2D,
    RobotMode,
    RobotReport,
    TargetEstimate,
    TargetStatus,
    WheelState,
    wire,
)
from msgs.validate import Limits, check_stamp

L = Limits()
EXT, V, W, TV, COV = L.extent, L.max_speed, L.max_yaw_rate, L.max_target_speed, L.max_covariance

extreme = st.floats(allow_nan=False, allow_infinity=False)
value = st.one_of(extreme, st.floats(-3.0, 3.0), st.floats(0.0, 2e9))
ident = st.from_regex(r"[A-Za-z0-9_\-]{1,8}", fullmatch=True)


def _stamp(s):
    return 0.0 <= s <= 1e10


def _target_oracle(p, t):
    cov = np.asarray(t.covariance)
    return {f"{p}stamp": _stamp(t.stamp), f"{p}x": abs(t.x) <= EXT, f"{p}y": abs(t.y) <= EXT,
            f"{p}vx": abs(t.vx) <= TV, f"{p}vy": abs(t.vy) <= TV,
            f"{p}covariance": bool(np.abs(cov).max() <= COV and (np.diagonal(cov) >= 0).all())}


def oracle(m) -> dict[str, bool]:
    """field -> whether its value is in range, for the fields a bad value may hide in."""
    if isinstance(m, RobotReport):
        out = {"stamp": _stamp(m.stamp), "pose.x": abs(m.pose.x) <= EXT, "pose.y": abs(m.pose.y) <= EXT,
               "pose.theta": abs(m.pose.theta) <= 4 * math.pi, "v": abs(m.v) <= V, "w": abs(m.w) <= W,
               "scan_points": bool(np.abs(m.scan_points).max(initial=0.0) <= EXT)}
        return out | (_target_oracle("target.", m.target) if m.target is not None else {})
    if isinstance(m, FormationPlan):
        return {"stamp": _stamp(m.stamp), **_target_oracle("target.", m.target),
                "goals": bool(np.abs(m.goals).max(initial=0.0) <= EXT),
                "robot_positions": bool(np.abs(m.robot_positions).max(initial=0.0) <= EXT)}
    if isinstance(m, FleetCommand):
        return {"stamp": _stamp(m.stamp), "x": abs(m.x) <= EXT, "y": abs(m.y) <= EXT}
    if isinstance(m, TargetEstimate):
        return _target_oracle("", m)
    if isinstance(m, Odometry):
        return {"stamp": _stamp(m.stamp), "pose.x": abs(m.pose.x) <= EXT, "pose.y": abs(m.pose.y) <= EXT,
                "pose.theta": abs(m.pose.theta) <= 4 * math.pi, "v": abs(m.v) <= V, "w": abs(m.w) <= W}
    if isinstance(m, WheelState):
        return {"stamp": _stamp(m.stamp), "left_position": abs(m.left_position) <= 1e9,
                "right_position": abs(m.right_position) <= 1e9, "left_velocity": abs(m.left_velocity) <= 1e4,
                "right_velocity": abs(m.right_velocity) <= 1e4}
    if isinstance(m, LaserScan):
        finite = m.ranges[np.isfinite(m.ranges)]
        return {"stamp": _stamp(m.stamp), "angle_min": abs(m.angle_min) <= 4 * math.pi,
                "angle_increment": abs(m.angle_increment) <= 4 * math.pi, "range_max": m.range_max <= EXT,
                "ranges": bool(np.abs(finite).max(initial=0.0) <= EXT)}
    raise AssertionError(type(m))


@st.composite
def targets(draw):
    cov = np.array(draw(st.lists(value, min_size=16, max_size=16))).reshape(4, 4)
    return TargetEstimate(draw(value), draw(value), draw(value), draw(value), draw(value), cov,
                          draw(st.sampled_from(list(TargetStatus))))


def points(draw, cols=2):
    n = draw(st.integers(0, 5))
    return np.array(draw(st.lists(value, min_size=n * cols, max_size=n * cols))).reshape(n, cols)


@st.composite
def reports(draw):
    pts = np.clip(points(draw), -1e38, 1e38).astype(np.float32)  # the wire carries points as float32
    return RobotReport(draw(ident), draw(value), Pose2D(draw(value), draw(value), draw(value)), draw(value),
                       draw(value), draw(st.sampled_from(list(RobotMode))),
                       draw(st.one_of(st.none(), targets())), pts)


@st.composite
def plans(draw):
    ids = tuple(draw(st.lists(ident, max_size=4, unique=True)))
    goals = np.array(draw(st.lists(value, min_size=2 * len(ids), max_size=2 * len(ids)))).reshape(-1, 2)
    return FormationPlan(draw(value), draw(st.integers(0, 2**32 - 1)), "potential", draw(targets()), ids,
                         goals, points(draw), draw(st.integers(0, 2**64 - 1)))


@st.composite
def scans(draw):
    n = draw(st.integers(0, 5))
    big = float(np.float32(1e37))  # bounds of a width-32 strategy must be float32 values
    ranges = np.array(draw(st.lists(st.floats(0.0, big, width=32), min_size=n, max_size=n)), np.float32)
    return LaserScan(draw(value), draw(value), draw(value), 0.05, abs(draw(value)) + 0.1, ranges)


messages = st.one_of(
    reports(), plans(), targets(), scans(),
    st.builds(FleetCommand, value, st.sampled_from(list(CommandKind)), st.one_of(st.just(""), ident), value,
              value),
    st.builds(Odometry, value, st.builds(Pose2D, value, value, value), value, value),
    st.builds(WheelState, value, value, value, value, value),
)


@settings(max_examples=3000, deadline=None)
@given(messages)
def test_a_decodable_payload_is_a_valid_message_or_an_error_naming_a_field_out_of_range(msg):
    payload = wire.encode(msg)
    in_range = oracle(msg)
    try:
        back = wire.decode(payload)
    except DecodeError as exc:
        assert exc.reason == "out_of_range", exc
        assert exc.field in in_range, f"{exc} names {exc.field!r}, not a field of {type(msg).__name__}"
        assert not in_range[exc.field], f"{exc}: but {exc.field} is in range"
        return
    bad = [f for f, ok in in_range.items() if not ok]
    assert not bad, f"decoded although {bad} out of range"
    assert wire.encode(back) == payload


def _report(**kw):
    base = dict(robot_id="r1", stamp=100.0, pose=Pose2D(1.0, 2.0, 0.0), v=0.0, w=0.0,
                mode=RobotMode.FOLLOW_PLAN, target=None, scan_points=np.zeros((0, 2), np.float32))
    return RobotReport(**(base | kw))


@pytest.mark.parametrize(("kw", "field"), [
    ({"pose": Pose2D(1e300, -1e300, 0.0)}, "pose.x"),
    ({"stamp": -1.79e308}, "stamp"),
    ({"v": 1e9}, "v"),
    ({"scan_points": np.array([[0.0, 2e6]], np.float32)}, "scan_points"),
])
def test_the_absurd_values_of_the_attack_are_rejected_by_name(kw, field):
    with pytest.raises(DecodeError) as err:
        wire.decode(wire.encode(_report(**kw)))
    assert err.value.field == field and err.value.reason == "out_of_range"


def test_configured_limits_narrow_the_range():
    payload = wire.encode(_report(pose=Pose2D(600.0, 0.0, 0.0)))
    assert wire.decode(payload).pose.x == 600.0
    with pytest.raises(DecodeError, match="pose.x"):
        wire.decode(payload, limits=Limits(extent=500.0))


def test_a_plan_naming_a_robot_twice_is_rejected():
    target = TargetEstimate(1.0, 0.0, 0.0, 0.0, 0.0, np.eye(4), TargetStatus.TRACKING)
    plan = FormationPlan(1.0, 1, "potential", target, ("r1", "r1"), np.zeros((2, 2)))
    with pytest.raises(DecodeError, match="twice"):
        wire.decode(wire.encode(plan))


def test_stamps_are_checked_against_the_receivers_clock():
    check_stamp("X", 100.4, 100.0, 0.5, 2.0)
    check_stamp("X", 98.0, 100.0, 0.5, 2.0)
    with pytest.raises(DecodeError) as err:
        check_stamp("X", 100.6, 100.0, 0.5, 2.0)
    assert err.value.reason == "stamp_future"
    with pytest.raises(DecodeError) as err:
        check_stamp("X", 97.9, 100.0, 0.5, 2.0)
    assert err.value.reason == "stamp_stale"


def test_structural_errors_name_their_field():
    data = bytearray(wire.encode(_report()))
    data[0] = ord("X")
    with pytest.raises(DecodeError) as err:
        wire.decode(bytes(data))
    assert err.value.field == "magic" and err.value.reason == "malformed"
    with pytest.raises(DecodeError) as err:
        wire.decode(wire.encode(_report()), expect=FormationPlan)
    assert err.value.reason == "wrong_type"
