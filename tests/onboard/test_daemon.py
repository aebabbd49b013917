"""The onboard daemon in-process against emulated devices (an LD06 and an ODrive pair on ptys) with a real
zenoh session and a test NOTIFY_SOCKET: the notify protocol, e-stop, motor faults and release."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest

from msgs.config import from_mapping
from msgs.messages import CommandKind, FleetCommand, RobotMode
from onboard.daemon import OnboardDaemon
from onboard.robot_config import RobotConfig
from onboard.sd_notify import SystemdNotifier
from sim_hil.devices.ld06_emulator import Ld06Emulator
from sim_hil.devices.odrive_emulator import CLOSED_LOOP, OdrivePair
from sim_hil.devices.slcan_adapter import SlcanOdrive
from sim_hil.sil.run import endpoint
from tests.loopback import wait_for


def room(angles: np.ndarray, _now: float) -> np.ndarray:
    return np.full(len(angles), 3.0)  # a round room, 3 m in every direction




@pytest.fixture
def rig(tmp_path):
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.settimeout(0.05)
    lidar = Ld06Emulator(room, link_dir=tmp_path).start()
    pair = OdrivePair((0, 1))
    can = SlcanOdrive(pair, link_dir=tmp_path).start()
    cfg = from_mapping(
        RobotConfig,
        {
            "fleet": "t",
            "core": {"robot_id": "r0", "model_path": ""},
            "lidar": {"model": "ld06", "port": lidar.path},
            "motors": {"interface": "slcan", "channel": can.path},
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
        can.stop()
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
    time.sleep(0.5)
    assert pair.axes[0].state != CLOSED_LOOP and daemon.status()["mode"] == "FAULT"  # no re-arm by itself
    daemon.inbox.on_command("", FleetCommand(time.time(), CommandKind.RELEASE))
    assert wait_for(lambda: pair.axes[0].state == CLOSED_LOOP and pair.axes[1].state == CLOSED_LOOP)
    assert wait_for(lambda: daemon.status()["mode"] != "FAULT")
    assert math.isfinite(daemon.status()["scan_age"])
