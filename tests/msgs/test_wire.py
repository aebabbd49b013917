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

# Values inside msgs.validate's default ranges (tests/msgs/test_validate.py takes them to the extremes).
fin = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
stamps = st.floats(0.0, 2e9, allow_nan=False)
speeds = st.floats(-5.0, 5.0, allow_nan=False)
angles = st.floats(-3.2, 3.2, allow_nan=False)
ident = st.from_regex(r"[A-Za-z0-9_\-]{1,16}", fullmatch=True)
arrays = lambda n, cols=1: st.lists(fin, min_size=n * cols, max_size=n * cols)  # noqa: E731


@st.composite
def targets(draw):
    cov = np.array(draw(arrays(16))).reshape(4, 4)
    np.fill_diagonal(cov, np.abs(np.diagonal(cov)))
    return TargetEstimate(draw(stamps), draw(fin), draw(fin), draw(speeds), draw(speeds), cov,
                          draw(st.sampled_from(list(TargetStatus))), draw(st.sampled_from(["fleet", "odom"])))


@st.composite
def scans(draw):
    n = draw(st.integers(0, 50))
    ranges = draw(st.lists(st.one_of(st.floats(0, 40, width=32), st.just(math.inf)), min_size=n, max_size=n))
    intens = draw(st.one_of(st.just([]), st.lists(st.floats(0, 255, width=32), min_size=n, max_size=n)))
    return LaserScan(draw(stamps), draw(angles), draw(angles), 0.05, 12.0, np.array(ranges, np.float32),
                     np.array(intens, np.float32), 1e-4, 0.1, "laser")


@st.composite
def reports(draw):
    n = draw(st.integers(0, 30))
    pts = np.array(draw(arrays(n, 2)), np.float32).reshape(n, 2)
    return RobotReport(draw(ident), draw(stamps), Pose2D(draw(fin), draw(fin), draw(angles)), draw(speeds),
                       draw(speeds), draw(st.sampled_from(list(RobotMode))),
                       draw(st.one_of(st.none(), targets())), pts, draw(st.text(max_size=20)),
                       tuple(draw(st.lists(ident, max_size=3))),
                       draw(st.integers(0, 2**32 - 1)), draw(st.booleans()))


@st.composite
def plans(draw):
    ids = tuple(draw(st.lists(ident, max_size=10, unique=True)))
    goals = np.array(draw(arrays(len(ids), 2))).reshape(len(ids), 2)
    mode = draw(st.sampled_from(["potential", "fixed"]))
    k = draw(st.integers(0, 10))
    positions = np.array(draw(arrays(k, 2))).reshape(k, 2)
    return FormationPlan(draw(stamps), draw(st.integers(0, 2**32 - 1)), mode, draw(targets()), ids, goals,
                         positions, draw(st.integers(0, 2**64 - 1)))


messages = st.one_of(
    scans(),
    st.builds(WheelState, stamps, fin, fin, fin, fin),
    st.builds(Odometry, stamps, st.builds(Pose2D, fin, fin, angles), speeds, speeds),
    targets(),
    reports(),
    plans(),
    st.builds(FleetCommand, stamps, st.sampled_from(list(CommandKind)), st.one_of(st.just(""), ident), fin,
              fin),
)


@settings(max_examples=300)
@given(messages)
def test_round_trip_is_exact(msg):
    data = wire.encode(msg)
    back = wire.decode(data)
    assert type(back) is type(msg)
    assert wire.encode(back) == data


@settings(max_examples=2000)
@given(st.binary(max_size=400))
def test_random_bytes_raise_only_decode_error(data):
    try:
        wire.decode(data)
    except DecodeError:
        pass


@settings(max_examples=500)
@given(messages, st.data())
def test_corrupted_messages_raise_only_decode_error(msg, data):
    raw = bytearray(wire.encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw)))
    try:
        wire.decode(bytes(raw[:cut]))
    except DecodeError:
        pass


def _scan(ranges):
    return LaserScan(0.0, -math.pi, 0.1, 0.05, 12.0, np.array(ranges, np.float32))


def test_nan_range_is_rejected_with_the_field_name():
    data = bytearray(wire.encode(_scan([1.0, 2.0])))
    nan = np.array([np.nan], np.float32).tobytes()
    data[-4 - 8:-4 - 4] = nan  # last range value sits before the empty intensities' u32 count
    with pytest.raises(DecodeError, match="ranges"):
        wire.decode(bytes(data))


def test_inf_range_means_no_return_and_is_kept():
    back = wire.decode(wire.encode(_scan([1.0, math.inf])))
    assert back.ranges[0] == pytest.approx(1.0) and math.isinf(back.ranges[1])


def test_wrong_version_is_rejected():
    data = bytearray(wire.encode(WheelState(0, 0, 0, 0, 0)))
    data[2] = 99
    with pytest.raises(DecodeError, match="version 99"):
        wire.decode(bytes(data))


def test_trailing_bytes_are_rejected():
    data = wire.encode(WheelState(0, 0, 0, 0, 0))
    with pytest.raises(DecodeError):
        wire.decode(data + b"\x00")


def test_expected_type_is_enforced():
    with pytest.raises(DecodeError, match="expected FormationPlan"):
        wire.decode(wire.encode(WheelState(0, 0, 0, 0, 0)), expect=FormationPlan)


def test_oversized_payload_is_rejected_before_parsing():
    with pytest.raises(DecodeError, match="cap"):
        wire.decode(b"SF" + bytes(wire.MAX_MESSAGE_BYTES))


def test_infinite_pose_is_rejected():
    data = bytearray(wire.encode(Odometry(0.0, Pose2D(1, 2, 3), 0.0, 0.0)))
    data[8 + 8:8 + 16] = np.array([np.inf]).tobytes()
    with pytest.raises(DecodeError, match="pose.x"):
        wire.decode(bytes(data))
