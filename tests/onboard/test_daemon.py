"""The onboard daemon in-process against emulated devices (an LD06 and an ODrive pair on ptys, or the pair on
python-can's virtual bus) with a real zenoh session and a test NOTIFY_SOCKET: the notify protocol, arming,
e-stop, motor faults, watchdog recovery and release, a flooded bus."""

from __future__ import annotations

import math
import socket
import threading
import time
import uuid

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus

from msgs.config import from_mapping
from msgs.messages import CommandKind, FleetCommand, FormationPlan, RobotMode, TargetEstimate, TargetStatus
from onboard.daemon import OnboardDaemon
from onboard.robot_config import RobotConfig
from onboard.sd_notify import SystemdNotifier
from sim_hil.devices.ld06_emulator import Ld06Emulator
from sim_hil.devices.odrive_emulator import CLOSED_LOOP, VirtualBusOdrive
from sim_hil.devices.slcan_adapter import SlcanOdrive
from sim_hil.sil.rig import WorldDrivenPair
from sim_hil.sil.run import endpoint
from tests.loopback import wait_for


def room(angles: np.ndarray, _now: float) -> np.ndarray:
    return np.full(len(angles), 3.0)  # a round room, 3 m in every direction




class SaturableBus(can.BusABC):
    """A python-can virtual bus that, while `saturated`, is a bus full at line rate: every recv() returns a
    frame once one frame time has passed (another node's traffic when nothing of ours waits), never None.
    The robot's own frames still pass both ways."""

    FRAME_S = 250e-6  # one 8-byte standard frame at 500 kbit/s: ~4,000 frames a second, back to back

    def __init__(self, channel: str, **kwargs) -> None:
        self.inner = VirtualBus(channel=channel)
        self.saturated = False
        self.flooded = 0
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):
        if not self.saturated:
            return self.inner.recv(timeout), False
        time.sleep(self.FRAME_S)
        msg = self.inner.recv(0.0)
        if msg is None:
            self.flooded += 1
            msg = can.Message(arbitration_id=(3 << 5) | 0x09, data=bytes(8), is_extended_id=False)
        return msg, False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


@pytest.fixture
def rig(tmp_path, request, monkeypatch):
    """The daemon running; `request.param` (indirect) may set "can": "slcan" (default), "virtual" or
    "saturable" (a virtual bus the test can fill, `daemon.motors.bus`), and "lidar_stall": seconds the lidar
    sends nothing after power-up."""
    opts = getattr(request, "param", {})
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.settimeout(0.05)
    lidar = Ld06Emulator(room, link_dir=tmp_path).start()
    if opts.get("lidar_stall"):
        lidar.stall(opts["lidar_stall"])
    pair = WorldDrivenPair((0, 1))  # logs every Set_Input_Vel with its time
    if opts.get("can") in ("virtual", "saturable"):
        channel = f"odrive-{uuid.uuid4().hex[:8]}"
        bus = VirtualBusOdrive(pair, channel).start()
        motors = {"interface": "virtual", "channel": channel}
        if opts["can"] == "saturable":  # the driver's bus (made after the emulator's) is a SaturableBus
            monkeypatch.setattr(can, "Bus", lambda interface, channel, **kw: SaturableBus(channel))
    else:
        bus = SlcanOdrive(pair, link_dir=tmp_path).start()
        motors = {"interface": "slcan", "channel": bus.path}
    cfg = from_mapping(
        RobotConfig,
        {
            "fleet": "t",
            "core": {"robot_id": "r0", "model_path": ""},
            "lidar": {"model": "ld06", "port": lidar.path},
            "motors": motors,
            "zenoh": {"listen": [endpoint()]},
        },
    )
    daemon = OnboardDaemon(cfg, notifier=SystemdNotifier(str(tmp_path / "notify"), watchdog_usec=200_000))
    stop_loop, stop_listening = threading.Event(), threading.Event()
    daemon.open()
    thread = threading.Thread(target=daemon.run, args=(stop_loop,), daemon=True)
    thread.start()
    messages: list[str] = []

    def listen() -> None:
        # Read every datagram as systemd does: the kernel queues only net.unix.max_dgram_qlen (often 10) of
        # them, and an unread queue would block the daemon's sends, its control loop and its close().
        while not stop_listening.is_set():
            try:
                messages.append(notify.recv(4096).decode())
            except TimeoutError:
                continue

    listener = threading.Thread(target=listen, name="notify-listener", daemon=True)
    listener.start()

    def drain() -> list[str]:
        return messages

    try:
        yield daemon, lidar, pair, drain
    finally:
        stop_loop.set()
        daemon.wake.set()
        thread.join(timeout=5.0)
        daemon.close()
        stop_listening.set()
        listener.join(timeout=1.0)
        bus.stop()
        lidar.stop()
        notify.close()


def test_ready_once_then_watchdog_only_while_the_scan_is_fresh(rig):
    daemon, lidar, _pair, drain = rig
    assert wait_for(lambda: any("WATCHDOG=1" in m for m in drain()))
    assert sum("READY=1" in m for m in drain()) == 1
    assert any(m.startswith("STATUS=") for m in drain())
    lidar.unplug()  # the scan goes stale
    assert wait_for(lambda: not daemon._inputs_fresh(daemon.clock()))
    time.sleep(0.3)
    before = len(drain())
    time.sleep(0.8)  # four watchdog periods
    after = drain()[before:]
    assert not any("WATCHDOG=1" in m for m in after), after
    assert daemon.last_output.v == 0.0 and daemon.last_output.w == 0.0
    assert sum("READY=1" in m for m in drain()) == 1


def test_estop_zeroes_the_wheels_and_holds_until_release(rig):
    daemon, _lidar, pair, _drain = rig
    daemon.core.designate(np.array([2.0, 0.0]))  # a goal to drive to (no target seen: it stays IDLE anyway)
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP)
    daemon.inbox.on_command("", FleetCommand(time.time(), CommandKind.ESTOP))
    assert wait_for(
        lambda: daemon.last_output is not None and daemon.last_output.report.mode is RobotMode.ESTOP
    )
    n = len(pair.received)
    time.sleep(0.5)
    vel = [d for cid, d in pair.received[n:] if cid & 0x1F == 0x0D]
    assert vel and all(np.frombuffer(d[:4], "<f4")[0] == 0.0 for d in vel)
    daemon.inbox.on_command("", FleetCommand(time.time(), CommandKind.RELEASE))
    assert wait_for(lambda: daemon.last_output.report.mode is not RobotMode.ESTOP)


def test_an_axis_error_shows_as_fault_with_its_name_and_only_release_rearms(rig):
    daemon, _lidar, pair, _drain = rig
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP)
    pair.inject_axis_error(0, 0x1)  # INVALID_STATE (ODrive 0.5 AxisError bit 0)
    assert wait_for(lambda: daemon.last_output is not None and daemon.status().get("mode") == "FAULT")
    faults = daemon.status()["faults"]
    assert any("left" in f and "axis error" in f for f in faults), faults
    time.sleep(1.5)  # longer than the second of fresh inputs after which a watchdog trip is re-armed
    assert pair.axes[0].state != CLOSED_LOOP and daemon.status()["mode"] == "FAULT"  # no re-arm by itself
    daemon.inbox.on_command("", FleetCommand(time.time(), CommandKind.RELEASE))
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP and pair.axes[1].state == CLOSED_LOOP)
    assert wait_for(lambda: daemon.status()["mode"] != "FAULT")
    assert math.isfinite(daemon.status()["scan_age"])


@pytest.mark.parametrize("rig", [{"lidar_stall": 1.5}], indirect=True)
def test_motors_arm_only_once_the_loop_runs_with_fresh_scan_and_wheel_state(rig):
    daemon, _lidar, pair, _drain = rig
    assert wait_for(lambda: daemon.cycles > 0)  # the loop runs (on its cycle timeout), the lidar still silent
    time.sleep(0.5)
    assert daemon.core.scan_stamp is None
    assert pair.axes[0].state != CLOSED_LOOP and not daemon.motors.armed
    assert not pair.commands  # nothing fed the watchdog: it never started counting
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP and pair.axes[1].state == CLOSED_LOOP, 5.0)
    assert daemon.core.scan_stamp is not None


def test_a_watchdog_trip_is_rearmed_by_the_robot_after_a_second_of_fresh_inputs(rig):
    daemon, _lidar, pair, _drain = rig
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP)
    pair.inject_axis_error(0, 0x800)  # WATCHDOG_TIMER_EXPIRED, as if the host had gone quiet
    assert wait_for(lambda: daemon.status().get("mode") == "FAULT")
    faulted_at = time.monotonic()
    assert daemon.status()["faults"] == ["left: axis error WATCHDOG_TIMER_EXPIRED"]
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP, 5.0)
    assert time.monotonic() - faulted_at >= 0.9  # a second of fresh inputs first
    assert wait_for(lambda: daemon.status()["mode"] != "FAULT")
    assert daemon.status()["rearms"] == 1
    assert wait_for(lambda: daemon.last_report.rearms == 1)  # what the coordinator hears


def test_an_estopped_robot_never_rearms_after_a_watchdog_trip_until_release(rig):
    daemon, _lidar, pair, _drain = rig
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP)
    daemon.inbox.on_command("", FleetCommand(time.time(), CommandKind.ESTOP))
    assert wait_for(lambda: daemon.status().get("estopped") is True)
    pair.inject_axis_error(0, 0x800)
    assert wait_for(lambda: daemon.status().get("mode") == "ESTOP+FAULT")  # both latches show
    assert daemon.last_report.estopped and daemon.last_report.mode_text == "ESTOP+FAULT"
    time.sleep(2.0)
    assert pair.axes[0].state != CLOSED_LOOP and daemon.status()["rearms"] == 0
    daemon.inbox.on_command("", FleetCommand(time.time(), CommandKind.RELEASE))
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP and pair.axes[1].state == CLOSED_LOOP)
    assert daemon.status()["rearms"] == 0  # released by the fleet, not recovered by itself


@pytest.mark.parametrize("rig", [{"can": "saturable"}], indirect=True)
def test_the_loop_keeps_feeding_the_watchdog_while_the_bus_is_flooded(rig):
    """Frames back to back for 2 s (the bus never idle, about 4,000 frames a second): the control loop still
    sends Set_Input_Vel every cycle, well inside the controllers' 0.5 s watchdog."""
    daemon, _lidar, pair, _drain = rig
    bus = daemon.motors.bus
    assert isinstance(bus, SaturableBus)
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP and pair.axes[1].state == CLOSED_LOOP)
    time.sleep(0.3)
    pair.max_command_gap, cycles0 = 0.0, daemon.cycles
    bus.saturated = True
    time.sleep(2.0)
    bus.saturated = False
    cycles = daemon.cycles - cycles0
    assert bus.flooded >= 2000  # the bus was full: no recv() found it idle in those 2 s
    assert pair.max_command_gap <= 0.25, pair.max_command_gap
    assert cycles >= 15, cycles  # a scan every 0.1 s: 20 cycles in 2 s
    assert not daemon.motors.faults and daemon.motors.armed


def plan(stamp: float, seq: int) -> FormationPlan:
    target = TargetEstimate(stamp, 2.0, 0.0, 0.0, 0.0, np.eye(4), TargetStatus.TRACKING)
    return FormationPlan(stamp, seq, "potential", target, ("r0",), np.array([[1.0, 0.0]]))


def test_a_plan_stamped_in_the_future_never_outranks_the_coordinators_plans(rig):
    """A coordinator whose clock jumped an hour ahead, or a forged stamp: dropped and counted, and the plans
    that follow it are taken."""
    daemon, _lidar, _pair, _drain = rig
    assert wait_for(lambda: daemon.cycles > 0)
    daemon.inbox.on_plan("", plan(time.time() + 3600.0, 999))
    for seq in range(1, 6):
        daemon.inbox.on_plan("", plan(time.time(), seq))
        time.sleep(0.15)
    assert daemon.last_plan_seq == 5
    assert daemon.status()["rejected"]["by_reason"] == {"plan_future": 1}
    release = FleetCommand(time.time() + 3600.0, CommandKind.RELEASE)
    daemon.inbox.on_command("", release)
    assert wait_for(lambda: daemon.status()["rejected"]["by_reason"].get("command_future") == 1)
