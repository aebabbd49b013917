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
    "saturable" (a virtual bus the test can fill, `daemon.motors.bus`), "lidar_stall": seconds the lidar
    sends nothing after power-up, and "ros2": the [ros2] table."""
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
            "ros2": opts.get("ros2", {}),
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


@pytest.mark.parametrize("rig", [{"ros2": {"enabled": True, "target_topic": "/target_pose"}}], indirect=True)
def test_with_ros2_on_the_robot_publishes_its_scan_odometry_tf_and_command_as_rmw_zenoh_does(rig):
    from msgs.zenoh_session import ZenohSettings, open_session
    from ros2face import messages

    daemon, _lidar, _pair, _drain = rig
    peer = open_session(ZenohSettings(connect=daemon.cfg.zenoh.listen))
    got: dict[str, list[bytes]] = {}
    lock = threading.Lock()

    def keep(sample) -> None:
        with lock:
            got.setdefault(str(sample.key_expr).split("/")[2], []).append(sample.payload.to_bytes())

    sub = peer.declare_subscriber("0/r0/**", keep)
    tokens = [str(r.ok.key_expr) for r in peer.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok]
    try:
        assert sum("/MP/" in t for t in tokens) == 4 and sum("/MS/" in t for t in tokens) == 1, tokens
        assert any("/MS/%/%r0/follow_onboard/%target_pose/geometry_msgs::msg::dds_::PoseStamped_/" in t
                   for t in tokens)
        assert wait_for(lambda: all(len(got.get(t, [])) >= 3 for t in ("scan", "odom", "tf", "cmd_vel")))
        with lock:
            scan = messages.decode(got["scan"][-1], "sensor_msgs/msg/LaserScan")
            cmd = messages.decode(got["cmd_vel"][-1], "geometry_msgs/msg/TwistStamped")
            odom = messages.decode(got["odom"][-1], "nav_msgs/msg/Odometry")
        ranges = np.asarray(scan.ranges)
        assert np.median(ranges[np.isfinite(ranges)]) == pytest.approx(3.0, abs=0.05)  # the round room
        assert abs(messages.stamp_seconds(scan.header.stamp) - time.time()) < 1.0
        assert (cmd.twist.linear.x, cmd.twist.angular.z) == (0.0, 0.0)  # IDLE: no target
        assert odom.header.frame_id == "odom" and odom.child_frame_id == "base_link"
        assert wait_for(lambda: daemon.status()["ros2"]["published"] >= 3)  # the status is a snapshot
    finally:
        sub.undeclare()
        peer.close()


@pytest.mark.parametrize("rig", [{"ros2": {"enabled": True, "target_topic": "/target_pose"}}], indirect=True)
def test_hostile_ros2_target_poses_are_counted_and_never_move_a_wheel(rig):
    from msgs.geometry import Pose2D
    from msgs.zenoh_session import ZenohSettings, open_session
    from ros2face import graph, messages

    daemon, _lidar, pair, _drain = rig
    t = messages.ros_type("geometry_msgs/msg/PoseStamped")
    key = graph.topic_key(0, "/target_pose", t.name, t.hash)
    peer = open_session(ZenohSettings(connect=daemon.cfg.zenoh.listen))

    def pose(x: float, y: float, stamp: float, frame: str = "fleet") -> bytes:
        msg = messages.pose_stamped(stamp, frame, Pose2D(0.0, 0.0, 0.0))
        msg.pose.position.x, msg.pose.position.y = x, y
        return messages.cdr(msg)

    try:
        assert wait_for(lambda: daemon.cycles > 0)
        now = time.time()
        hostile = [pose(math.nan, 1.0, now), pose(1.0, math.inf, now), pose(1e9, 0.0, now),
                   pose(1.0, 0.0, now + 3600.0), pose(1.0, 0.0, now - 3600.0), pose(1.0, 0.0, now, "map"),
                   b"\x00\x01\x00\x00garbage"]
        for payload in hostile:
            peer.put(key, payload)
        reasons = ("not_finite", "out_of_range", "stamp_future", "stamp_stale", "frame_unknown", "malformed")

        def counted() -> dict[str, int]:
            return daemon.status()["rejected"]["by_reason"]

        assert wait_for(lambda: sum(counted().get(f"ros2_target_{r}", 0) for r in reasons) == 7), counted()
        assert counted()["ros2_target_not_finite"] == 2
        time.sleep(0.3)
        assert daemon.ros2_target.accepted == 0
        assert all(c.turns_per_s == 0.0 for c in pair.commands), "a hostile pose moved a wheel"
        peer.put(key, pose(2.0, 0.0, time.time()))
        assert wait_for(lambda: daemon.ros2_target.accepted == 1)
    finally:
        peer.close()


@pytest.mark.parametrize("rig", [{"ros2": {"enabled": True}}], indirect=True)
def test_a_stalled_ros2_face_never_slows_the_control_loop(rig):
    """The face's thread stuck for seconds (a sender blocked, a slow serializer): the loop still runs a
    cycle per scan and the face keeps only the newest state."""
    daemon, _lidar, _pair, _drain = rig
    release = threading.Event()
    daemon.ros2_face._courier._work = lambda _state: release.wait(5.0)
    try:
        assert wait_for(lambda: daemon.cycles > 0)
        cycles0 = daemon.cycles
        time.sleep(1.5)
        assert daemon.cycles - cycles0 >= 12  # a scan every 0.1 s
        counts = daemon.status()["ros2"]
        assert counts["dropped"] >= 10 and counts["published"] <= 1
    finally:
        release.set()
