"""ODrive CANSimple frames under random data: decoders raise only ProtocolError, the driver only counts.

Layouts from docs.odriverobotics.com "CAN Protocol": Heartbeat (0x001) is axis_error u32, axis_state u8 then
three flag bytes on firmware 0.5 (five bytes on 0.5.1 and older) and procedure_result, trajectory_done on
0.6; Get_Encoder_Estimates (0x009) is pos f32, vel f32 in turns and turns/s.
"""

import math
import struct

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.drivers import odrive_protocol as op
from onboard.drivers.config import MotorDriverConfig
from onboard.drivers.errors import ProtocolError
from onboard.drivers.odrive_can import OdriveCanMotors

firmwares = st.sampled_from(("0.5", "0.6"))
can_data = st.binary(max_size=8)


@settings(max_examples=1000, deadline=None)
@given(can_data, firmwares)
def test_heartbeat_decoder_reads_both_layouts_and_rejects_only_short_frames(data, firmware):
    need = 5 if firmware == "0.5" else 7
    try:
        hb = op.decode_heartbeat(data, firmware)
    except ProtocolError:
        assert len(data) < need
        return
    assert len(data) >= need
    assert (hb.axis_error, hb.axis_state) == struct.unpack_from("<IB", data)
    if firmware == "0.6":
        assert hb.flags == data[5]
    else:
        assert hb.flags == (int.from_bytes(data[5:8], "little") if len(data) >= 8 else 0)


@settings(max_examples=1000, deadline=None)
@given(can_data)
def test_encoder_estimates_are_finite_or_rejected(data):
    try:
        pos, vel = op.decode_encoder_estimates(data)
    except ProtocolError:
        assert len(data) != 8 or not all(math.isfinite(v) for v in struct.unpack("<ff", data))
        return
    assert math.isfinite(pos) and math.isfinite(vel)
    assert (pos, vel) == struct.unpack("<ff", data)


@settings(max_examples=1000, deadline=None)
@given(st.integers(0, 2**32 - 1), firmwares)
def test_every_axis_error_bit_is_named_and_unknown_bits_are_kept(code, firmware):
    names = op.axis_error_names(code, firmware)
    table = op.AXIS_ERRORS[firmware]
    known = [name for bit, name in table.items() if code & bit]
    unknown = code & ~sum(table)
    assert list(names[: len(known)]) == known
    assert (f"UNKNOWN_{unknown:#x}" in names) == bool(unknown)
    assert (names == ()) == (code == 0)


frames = st.builds(
    lambda node, cmd, data, extended, remote, error: can.Message(
        arbitration_id=(node << 5 | cmd) if not extended else (node << 5 | cmd) | (1 << 20),
        data=data, is_extended_id=extended, is_remote_frame=remote, is_error_frame=error),
    st.integers(0, 0x3F), st.integers(0, 0x1F), can_data, st.booleans(), st.booleans(),
    st.integers(0, 9).map(lambda k: k == 0),  # one frame in ten an error frame
)


@settings(max_examples=600, deadline=None)
@given(st.lists(frames, max_size=20), firmwares)
def test_frame_handler_never_raises_keeps_wheel_state_finite_and_faults_on_error_frames(msgs, firmware):
    motors = OdriveCanMotors(MotorDriverConfig(interface="virtual", firmware=firmware), clock=lambda: 1.0)
    for msg in msgs:
        assert motors._handle(msg) in (True, False)
    state = motors.wheel_state()
    assert all(math.isfinite(v) for v in (state.left_position, state.right_position, state.left_velocity,
                                           state.right_velocity))
    decodable = sum(1 for m in msgs if not (m.is_extended_id or m.is_remote_frame)
                    and op.split_id(m.arbitration_id)[0] in (0, 1)
                    and op.split_id(m.arbitration_id)[1] in (op.HEARTBEAT, op.GET_ENCODER_ESTIMATES))
    assert motors.malformed <= decodable
    if any(m.is_error_frame for m in msgs):
        assert any(f.startswith("bus: ") for f in motors.faults)
    assert not motors.armed  # nothing here armed the axes, and no frame may
