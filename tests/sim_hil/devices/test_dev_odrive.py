"""The ODrive driver against the emulated pair: over an slcan adapter on a pty and on python-can's virtual
bus."""

import errno
import math
import struct
import time
import uuid

import can
import pytest

from onboard.drivers.config import MotorDriverConfig
from onboard.drivers.odrive_can import OdriveCanMotors
from sim_hil.devices.odrive_emulator import IDLE, WATCHDOG_BIT, OdrivePair, VirtualBusOdrive
from sim_hil.devices.slcan_adapter import SlcanOdrive


class Rig:
    """Driver + emulator over one transport, closed together."""

    def __init__(self, transport: str, firmware: str = "0.5", **pair_kw):
        self.pair = OdrivePair(firmware=firmware, **pair_kw)
        if transport == "slcan":
            self.emu = SlcanOdrive(self.pair)
            self.emu.start()
            self.cfg = MotorDriverConfig(interface="slcan", channel=self.emu.path, firmware=firmware)
        else:
            channel = f"odrive-{uuid.uuid4().hex[:8]}"
            self.emu = VirtualBusOdrive(self.pair, channel).start()
            self.cfg = MotorDriverConfig(interface="virtual", channel=channel, firmware=firmware)
        self.motors = OdriveCanMotors(self.cfg)
        self.motors.open()

    def drive(self, left, right, seconds):
        ws = None
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.motors.set_velocity(left, right)
            ws = self.motors.poll(timeout=0.01) or ws
        return ws

    def close(self):
        self.motors.close()
        self.emu.stop()


@pytest.fixture(params=["slcan", "virtual"])
def rig(request):
    r = Rig(request.param)
    yield r
    r.close()


def test_wheel_states_follow_the_commanded_motion(rig):
    rig.motors.poll(0.2)
    rig.motors.rearm()
    ws = rig.drive(2 * math.pi, -math.pi, 1.0)  # left 1 turn/s forward, right 0.5 turn/s backward
    assert not rig.motors.faults
    assert ws.left_velocity == pytest.approx(2 * math.pi, abs=1e-3)
    assert ws.right_velocity == pytest.approx(-math.pi, abs=1e-3)
    # The right wheel is mounted mirrored (sign -1): its motor turns the other way.
    assert rig.pair.wheel(1)[1] == pytest.approx(0.5, abs=1e-4)
    # Positions integrate the motion: accel limit 10 turn/s^2 => 0.05 turn lost reaching 1 turn/s.
    left_turns = rig.pair.wheel(0)[0]
    assert ws.left_position == pytest.approx(2 * math.pi * left_turns, abs=2 * math.pi * 0.02)
    assert 0.8 < left_turns < 1.2


def test_lost_heartbeat_is_a_fault_within_three_periods_and_idles_the_axes(rig):
    rig.motors.poll(0.2)
    rig.motors.rearm()
    rig.drive(1.0, 1.0, 0.3)
    rig.pair.drop_heartbeats(0, 2.0)
    last_hb = rig.motors.left.last_heartbeat
    while not rig.motors.faulted:
        rig.motors.set_velocity(1.0, 1.0)
        rig.motors.poll(0.01)
    detected = time.monotonic() - last_hb
    assert rig.motors.faults == ("left: heartbeat lost",)
    assert detected < 0.3 + 0.1  # 3 heartbeat periods, plus one poll and thread-scheduling slack
    time.sleep(0.05)
    assert rig.pair.axes[1].state == 1  # the healthy axis was sent to IDLE too
    assert rig.motors.set_velocity(1.0, 1.0) is False


def test_a_starved_reader_is_not_a_lost_heartbeat(rig):
    """The reader kept off the bus for 0.6 s (the host busy elsewhere) while the controllers kept sending:
    their heartbeats wait unread, so the driver must not call them lost once it runs again."""
    rig.motors.poll(0.2)
    rig.motors.rearm()
    rig.drive(1.0, 1.0, 0.3)
    bus, recv, stalled = rig.motors.bus, rig.motors.bus.recv, []

    def starved_recv(timeout=None):
        if not stalled:
            stalled.append(time.monotonic())
            time.sleep(0.6)
        return recv(timeout=timeout)

    bus.recv = starved_recv
    rig.drive(1.0, 1.0, 1.0)  # the control loop runs on through the reader's stall
    assert stalled
    assert not rig.motors.faults
    rig.pair.drop_heartbeats(0, 2.0)  # and a real silence after the stall is still found
    rig.drive(1.0, 1.0, 0.5)
    assert rig.motors.faults == ("left: heartbeat lost",)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_reader_that_died_is_a_bus_fault(rig, monkeypatch):
    rig.motors.poll(0.2)
    rig.motors.rearm()
    rig.drive(1.0, 1.0, 0.2)
    monkeypatch.setattr(rig.motors, "_handle", lambda msg: 1 / 0)  # a bug in frame handling ends the thread
    rig.drive(1.0, 1.0, 0.3)
    assert rig.motors.faults == ("bus: reader stopped",)
    time.sleep(0.05)
    assert [rig.pair.axes[i].state for i in (0, 1)] == [IDLE, IDLE]


def test_axis_error_latches_until_rearm_and_is_decoded_by_name(rig):
    rig.motors.poll(0.2)
    rig.motors.rearm()
    rig.drive(1.0, 1.0, 0.2)
    rig.pair.inject_axis_error(1, 0x40)
    rig.drive(1.0, 1.0, 0.3)
    assert "right: axis error MOTOR_FAILED" in rig.motors.faults
    n_cmds = sum(1 for i, _ in rig.pair.received if i & 0x1F == 0x0D)
    rig.drive(1.0, 1.0, 0.2)
    assert sum(1 for i, _ in rig.pair.received if i & 0x1F == 0x0D) == n_cmds  # nothing sent while faulted
    rig.motors.rearm()
    ws = rig.drive(math.pi, math.pi, 0.6)
    assert not rig.motors.faults and ws.right_velocity == pytest.approx(math.pi, abs=1e-3)


def test_telemetry_polling_does_not_feed_the_watchdog(rig):
    rig.motors.poll(0.2)
    rig.motors.rearm()
    rig.drive(1.0, 1.0, 0.2)
    end = time.monotonic() + 1.0  # the control loop dies; only telemetry requests go on
    while time.monotonic() < end and not rig.motors.faulted:
        rig.motors.request_estimates()
        rig.motors.poll(0.02)
    assert any("WATCHDOG_TIMER_EXPIRED" in f for f in rig.motors.faults)
    assert rig.pair.axes[0].state == 1


def test_firmware_06_heartbeat_layout_and_estop():
    r = Rig("virtual", firmware="0.6")
    try:
        r.motors.poll(0.2)
        r.motors.rearm()
        r.drive(1.0, 1.0, 0.3)
        assert not r.motors.faults and r.motors.left.state_name() == "CLOSED_LOOP_CONTROL"
        r.motors.estop()
        r.drive(1.0, 1.0, 0.3)
        assert any("ESTOP_REQUESTED" in f for f in r.motors.faults)
    finally:
        r.close()


def test_send_failures_and_bus_off_are_faults_not_crashes():
    r = Rig("virtual")
    try:
        r.motors.poll(0.2)
        r.motors.rearm()

        def enobufs(msg, timeout=None):
            raise can.CanOperationError(
                "Failed to transmit: No buffer space available", error_code=errno.ENOBUFS
            )

        real_send = r.motors.bus.send
        failures = iter([True])

        def one_lost_frame(msg, timeout=None):
            if next(failures, False):
                enobufs(msg, timeout)
            real_send(msg, timeout)

        r.motors.bus.send = one_lost_frame
        assert r.motors.set_velocity(1.0, 1.0) is False  # one frame lost: the next cycle covers it
        assert not r.motors.faulted and r.motors.armed
        r.motors.bus.send = enobufs  # a dead bus fails every send
        assert r.motors.set_velocity(1.0, 1.0) is False
        assert r.motors.set_velocity(1.0, 1.0) is False
        assert r.motors.faulted and not r.motors.armed
        r.motors.bus.send = real_send
        r.motors.rearm()
        r.drive(0.5, 0.5, 0.2)
        assert not r.motors.faults
        with can.Bus(interface="virtual", channel=r.cfg.channel) as other:
            other.send(can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8)))
        r.drive(0.5, 0.5, 0.1)
        assert "bus: bus-off" in r.motors.faults
    finally:
        r.close()


def test_slcan_adapter_unplugged_and_back():
    r = Rig("slcan")
    try:
        r.motors.poll(0.2)
        r.emu.unplug()
        t0 = time.monotonic()
        while not any(f.startswith("bus: lost") for f in r.motors.faults) and time.monotonic() - t0 < 2:
            r.motors.poll(0.02)
        assert any(f.startswith("bus: lost") for f in r.motors.faults)
        r.emu.replug()
        t1 = time.monotonic()
        while r.motors.bus is None and time.monotonic() - t1 < 3:
            r.motors.poll(0.05)
        assert r.motors.bus is not None
        r.motors.rearm()
        ws = r.drive(math.pi, math.pi, 0.6)
        assert not r.motors.faults and ws.left_velocity == pytest.approx(math.pi, abs=1e-3)
    finally:
        r.close()


# -- the pair alone, with explicit times ------------------------------------------------------------------


def frame(node, cmd, data=b""):
    return (node << 5) | cmd, bytes(data)


def arm(pair, node, now, vel):
    """Velocity control, closed loop, and a Set_Input_Vel (turns/s), all at `now`, with the DBC's lengths."""
    pair.handle(*frame(node, 0x0B, struct.pack("<II", 2, 1)), False, now)
    pair.handle(*frame(node, 0x07, struct.pack("<I4x", 8)), False, now)
    pair.handle(*frame(node, 0x0D, struct.pack("<ff", vel, 0.0)), False, now)


def ramp(v0, target, accel, dt):
    """Exact accel-limited motion over dt from v0 toward a constant target: (distance, end velocity)."""
    t = min(dt, abs(target - v0) / accel)
    a = math.copysign(accel, target - v0)
    return v0 * t + 0.5 * a * t * t + target * (dt - t), (target if t < dt else v0 + a * t)


def test_velocity_integration_is_exact_for_irregular_steps_and_commands_between_them():
    pair = OdrivePair(accel_limit=10.0, watchdog_timeout=0.0)
    pair.tick(0.0)
    arm(pair, 0, 0.0, 1.0)
    commands = {0.337: -0.5}  # a new speed between two ticks: the motion before it keeps the old one
    pos, vel, last, target = 0.0, 0.0, 0.0, 1.0
    for t in (0.013, 0.064, 0.0645, 0.2, 0.337, 0.35, 0.41, 0.6, 0.61):
        if t in commands:
            pair.handle(*frame(0, 0x0D, struct.pack("<ff", commands[t], 0.0)), False, t)
        else:
            pair.tick(t)
        d, vel = ramp(vel, target, 10.0, t - last)
        pos, last, target = pos + d, t, commands.get(t, target)
        assert pair.wheel(0) == pytest.approx((pos, vel), abs=1e-9)
    assert pair.wheel(0) == pytest.approx((0.268 - 0.005, -0.5), abs=1e-9)  # 0.05 + 0.237 + 0.0375 - 0.0615


def test_the_watchdog_idles_the_axis_at_its_expiry_even_between_two_ticks():
    pair = OdrivePair(accel_limit=10.0, watchdog_timeout=0.5)
    pair.tick(0.0)
    arm(pair, 0, 0.0, 1.0)
    pair.tick(0.05)
    pair.tick(1.0)  # no tick near 0.5
    a = pair.axes[0]
    assert (a.state, a.error) == (IDLE, WATCHDOG_BIT["0.5"])
    # ramp up 0.05 turn, 1 turn/s from 0.1 to 0.5 s (0.4), coast down from 0.5 s to 0.6 s (0.05)
    assert pair.wheel(0) == pytest.approx((0.5, 0.0), abs=1e-9)


def test_a_command_after_the_watchdog_expired_does_not_revive_the_axis():
    pair = OdrivePair(watchdog_timeout=0.5)
    pair.tick(0.0)
    arm(pair, 1, 0.0, 1.0)
    pair.handle(*frame(1, 0x0D, struct.pack("<ff", 1.0, 0.0)), False, 0.7)  # no tick since 0
    assert (pair.axes[1].state, pair.axes[1].error) == (IDLE, WATCHDOG_BIT["0.5"])


def test_next_due_is_the_next_cyclic_frame_or_a_watchdog_expiry():
    pair = OdrivePair(watchdog_timeout=0.5)
    assert pair.next_due() <= 0.0  # never ticked: everything is due
    pair.tick(10.0)
    assert pair.next_due() == pytest.approx(10.01)  # encoder estimates every 10 ms
    slow = OdrivePair(watchdog_timeout=0.5, heartbeat_period=1.0, encoder_period=1.0)
    slow.tick(0.0)
    assert slow.next_due() == pytest.approx(1.0)
    arm(slow, 0, 0.2, 1.0)
    assert slow.next_due() == pytest.approx(0.7)  # the watchdog, before the next frame
    frames = slow.tick(0.7)
    assert frames == [] and slow.axes[0].state == IDLE  # tripped on time; the next heartbeat tells it
    assert slow.next_due() == pytest.approx(1.0)


@pytest.mark.parametrize(
    "set_state, clear",
    [(struct.pack("<I4x", 8), b""), (struct.pack("<I", 8), b"\x00")],
    ids=["dbc-lengths", "legacy-lengths"],
)
def test_the_pair_takes_commands_at_the_dbc_lengths_and_the_legacy_ones(set_state, clear):
    pair = OdrivePair()
    pair.tick(0.0)
    pair.inject_axis_error(0, 0x40)
    pair.handle(*frame(0, 0x18, clear), False, 0.01)  # Clear_Errors
    assert pair.axes[0].error == 0
    pair.handle(*frame(0, 0x07, set_state), False, 0.02)  # Set_Axis_State CLOSED_LOOP
    assert pair.axes[0].state == 8
    pair.handle(*frame(0, 0x02), False, 0.03)  # Estop, no data
    assert (pair.axes[0].state, pair.axes[0].error) == (IDLE, 0x4000)
