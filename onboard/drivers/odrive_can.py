"""Two ODrive axes (left and right wheel) over CANSimple through python-can.

Safety rules: any fault (axis error, heartbeat loss, bus error, failed send, bus lost) latches, drops both
axes to IDLE and stops all velocity commands until `rearm()`. Only `set_velocity` sends Set_Input_Vel, the
message that feeds the ODrive's watchdog: when the control loop stops calling it, the axes time out and idle
by themselves; telemetry (`poll`, `request_estimates`) never feeds it.

Receiving never blocks the caller: a reader thread takes every frame off the bus as it arrives, stamps
heartbeats when they arrive, and leaves the newest encoder estimates for `poll()`, which only looks (or waits
at most its `timeout`). A busy bus therefore costs the control loop nothing but the lock around a frame's
handling. Every send happens on the caller's thread; a fault found by the reader is acted on (both axes to
IDLE) by the next `poll()`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from msgs.messages import WheelState
from onboard.drivers import odrive_protocol as op
from onboard.drivers.config import MotorDriverConfig
from onboard.drivers.errors import DeviceUnavailable, ProtocolError
from onboard.drivers.slcan_bus import open_slcan_bus

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi
CAN_ERR_BUSOFF = 0x40  # linux/can/error.h: error-frame class bit for bus-off
RX_WAIT_S = 0.05  # the reader's longest wait in one recv: how soon it notices close()
# Two recv returns further apart than this mean the reader was not running (host starved, lock held): the
# frames sent meanwhile wait unread, so silence before it resumed is no evidence against the controllers.
RX_STALL_S = 2 * RX_WAIT_S
WATCHDOG_ERROR = "WATCHDOG_TIMER_EXPIRED"  # the watchdog's axis error name in both firmware families


@dataclass
class AxisStatus:
    """What the driver knows about one axis. Raw ODrive units (turns, turns/s), before the wheel sign."""

    name: str
    node_id: int
    sign: int
    state: int = 0
    error: int = 0
    position: float = 0.0
    velocity: float = 0.0
    heartbeats: int = 0
    estimates: int = 0
    last_heartbeat: float = -math.inf  # time.monotonic()
    cleared: bool = True  # an error-free heartbeat arrived since the last rearm()

    def state_name(self) -> str:
        return op.AXIS_STATE.get(self.state, f"STATE_{self.state}")


class OdriveCanMotors:
    def __init__(self, cfg: MotorDriverConfig, clock: Callable[[], float] = time.time):
        self.cfg = cfg
        self.clock = clock
        self.left = AxisStatus("left", cfg.left_node_id, cfg.left_sign)
        self.right = AxisStatus("right", cfg.right_node_id, cfg.right_sign)
        self._by_node = {a.node_id: a for a in (self.left, self.right)}
        self.bus: can.BusABC | None = None
        self.faults: tuple[str, ...] = ()
        self.armed = False
        self.bus_errors = 0
        self._send_failures = 0  # consecutive; a bus fault after cfg.send_failures_to_fault
        self.malformed = 0
        self._armed_at = 0.0
        self._opened_at = 0.0
        self._listening_since = 0.0  # time.monotonic() the reader last resumed from a stall (RX_STALL_S)
        self._rx_at = 0.0  # time.monotonic() the reader last returned from recv
        self._polled_at = 0.0  # time.monotonic() of the previous liveness check, for the heartbeat_lost log
        self._next_retry = 0.0
        self._last_stamp = 0.0
        # guards everything the reader thread writes (axes, faults, armed, counters) and every send
        self._lock = threading.RLock()
        self._estimate = threading.Condition(self._lock)  # notified when encoder estimates arrive
        self._fresh = False  # estimates arrived since the last poll() that returned them
        self._idle_due = False  # a fault latched while armed: poll() sends both axes to IDLE
        self._rx_error: Exception | None = None  # the bus failed under the reader; poll() faults on it
        self._rx_stop = threading.Event()
        self._rx_thread: threading.Thread | None = None

    # -- bus -----------------------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the CAN channel. Raises DeviceUnavailable if python-can cannot."""
        cfg = self.cfg
        try:
            if cfg.interface == "slcan":  # python-can 4.6.1's slcan reads byte by byte: see slcan_bus
                bus = open_slcan_bus(cfg.channel, cfg.bitrate, cfg.slcan_sleep_after_open)
            else:
                bus = can.Bus(interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise DeviceUnavailable(
                f"CAN {self.cfg.interface}:{self.cfg.channel}: cannot open: {exc}"
            ) from exc
        with self._lock:
            self.bus = bus
            self._rx_error = None
            self._opened_at = self._polled_at = self._listening_since = self._rx_at = time.monotonic()
            for axis in (self.left, self.right):
                axis.last_heartbeat = -math.inf
        self._rx_stop = threading.Event()
        self._rx_thread = threading.Thread(
            target=self._receive, args=(bus, self._rx_stop), name="can-rx", daemon=True
        )
        self._rx_thread.start()
        log.info(
            "can=%s channel=%s bitrate=%d event=open", self.cfg.interface, self.cfg.channel, self.cfg.bitrate
        )

    def close(self) -> None:
        """Idle both axes and release the bus. Safe to call twice."""
        with self._lock:
            if self.bus is not None:
                self._idle_axes()
            self.armed = False
        self._shutdown_bus()

    def _shutdown_bus(self) -> None:
        """Stop the reader, then release the bus (the reader must not be inside recv on a closed bus)."""
        self._rx_stop.set()
        thread, self._rx_thread = self._rx_thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0 * RX_WAIT_S + 0.5)
        with self._lock:
            bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except (can.CanError, OSError):
                pass

    def _receive(self, bus: can.BusABC, stop: threading.Event) -> None:
        """The reader thread: every frame handled as it arrives, until `stop` or the bus fails."""
        while not stop.is_set():
            try:
                msg = bus.recv(timeout=RX_WAIT_S)
            except (can.CanError, OSError) as exc:
                with self._lock:
                    self._rx_error = exc
                return
            except (ValueError, IndexError) as exc:
                # python-can's slcan parser lets garbage on the serial line escape as ValueError.
                with self._lock:
                    self.malformed += 1
                log.debug("motors event=malformed detail=%r", str(exc))
                continue
            with self._lock:
                now = time.monotonic()
                if now - self._rx_at > RX_STALL_S:
                    self._listening_since = now
                self._rx_at = now
                if msg is not None and self._handle(msg):
                    self._fresh = True
                    self._estimate.notify_all()

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, msg: can.Message) -> bool:
        if self.bus is None:
            return False
        try:
            self.bus.send(msg, timeout=self.cfg.send_timeout)
            self._send_failures = 0
            return True
        except (can.CanError, OSError) as exc:
            # socketcan: ENOBUFS when the tx queue is full (no ack: cable off, bus-off); slcan: port gone.
            self.bus_errors += 1
            self._send_failures += 1
            log.warning("motors event=send_failed consecutive=%d error=%r", self._send_failures, str(exc))
            if self._send_failures >= self.cfg.send_failures_to_fault:
                self._fault(f"bus: send failed: {exc}", idle=False)
            return False

    # -- faults ----------------------------------------------------------------------------------------------
    @property
    def faulted(self) -> bool:
        return bool(self.faults)

    @property
    def watchdog_only(self) -> bool:
        """Every latched fault is an axis that tripped its watchdog and nothing else: the host went quiet,
        the controllers and the bus are fine."""
        tripped = {f"{axis.name}: axis error {WATCHDOG_ERROR}" for axis in (self.left, self.right)}
        with self._lock:
            return bool(self.faults) and all(f in tripped for f in self.faults)

    def _fault(self, reason: str, idle: bool = True) -> None:
        """Latch `reason`; with `idle`, both axes go to IDLE (sent by the next poll(), on the caller's
        thread, since the reader thread may find the fault)."""
        with self._lock:
            if reason not in self.faults:
                log.error("motors event=fault reason=%r", reason)
                self.faults = (*self.faults, reason)
            was_armed, self.armed = self.armed, False
            self._idle_due |= idle and was_armed

    def _idle_axes(self) -> None:
        for axis in (self.left, self.right):
            if self.bus is None:
                return
            try:
                self.bus.send(op.set_axis_state(axis.node_id, op.STATE_IDLE), timeout=self.cfg.send_timeout)
            except (can.CanError, OSError):
                self.bus_errors += 1

    # -- control path ----------------------------------------------------------------------------------------
    def rearm(self) -> None:
        """Clear latched faults and the axes' errors, select velocity control, enter closed loop."""
        with self._lock:
            self.faults = ()
            self._idle_due = False
            for axis in (self.left, self.right):
                axis.cleared = False
            input_mode = op.INPUT_VEL_RAMP if self.cfg.vel_ramp else op.INPUT_PASSTHROUGH
            for axis in (self.left, self.right):
                self._send(op.clear_errors(axis.node_id, self.cfg.firmware))
                self._send(op.set_controller_mode(axis.node_id, op.CONTROL_VELOCITY, input_mode))
                self._send(op.set_input_vel(axis.node_id, 0.0))
                self._send(op.set_axis_state(axis.node_id, op.STATE_CLOSED_LOOP))
            self.armed = not self.faults
            self._armed_at = time.monotonic()
        log.info("motors event=arm armed=%s", self.armed)

    arm = rearm

    def set_velocity(self, left: float, right: float) -> bool:
        """Wheel speeds in rad/s, positive = robot forward. Sent (and the watchdog fed) only while armed."""
        lim = self.cfg.max_wheel_speed
        with self._lock:
            if not self.armed:
                return False
            ok = True
            for axis, w in ((self.left, left), (self.right, right)):
                w = min(max(w, -lim), lim) if math.isfinite(w) else 0.0
                ok &= self._send(op.set_input_vel(axis.node_id, axis.sign * w / TWO_PI))
            return ok

    def idle(self) -> None:
        """Both axes to IDLE (no torque), disarmed."""
        with self._lock:
            self.armed = False
            self._idle_axes()

    def estop(self) -> None:
        """ODrive Estop on both axes: they latch ESTOP_REQUESTED; a fault here until rearm()."""
        with self._lock:
            for axis in (self.left, self.right):
                self._send(op.estop(axis.node_id))
            self._fault("estop requested", idle=False)

    # -- telemetry -------------------------------------------------------------------------------------------
    def request_estimates(self) -> None:
        """Ask both axes for encoder estimates now (RTR); does not feed the watchdog."""
        with self._lock:
            for axis in (self.left, self.right):
                self._send(op.request(axis.node_id, op.GET_ENCODER_ESTIMATES))

    def request_heartbeats(self) -> None:
        with self._lock:
            for axis in (self.left, self.right):
                self._send(op.request(axis.node_id, op.HEARTBEAT))

    def poll(self, timeout: float = 0.0) -> WheelState | None:
        """Check liveness and act on faults the reader found; the newest WheelState if encoder estimates
        arrived since the last poll (waiting at most `timeout` for them), else None. Never raises for bus
        trouble, never blocks longer than `timeout`."""
        if self.bus is None:
            self._try_reopen(timeout)
            return None
        with self._lock:
            if not self._fresh and timeout > 0.0 and self._rx_error is None:
                self._estimate.wait(timeout)
            error = self._rx_error
            fresh, self._fresh = self._fresh, False
            if error is None:
                self._check_liveness()
                if self._idle_due:
                    self._idle_due = False
                    self._idle_axes()
        if error is not None:
            self._fault(f"bus: lost: {error}", idle=False)
            self._shutdown_bus()
            self._next_retry = time.monotonic() + self.cfg.reconnect_interval
            return None
        return self.wheel_state() if fresh else None

    def wheel_state(self) -> WheelState:
        """Both wheels in SI after the sign: rad, rad/s."""
        with self._lock:
            lp, rp = self.left, self.right
            return WheelState(
                stamp=self._last_stamp,
                left_position=lp.sign * lp.position * TWO_PI,
                right_position=rp.sign * rp.position * TWO_PI,
                left_velocity=lp.sign * lp.velocity * TWO_PI,
                right_velocity=rp.sign * rp.velocity * TWO_PI,
            )

    def _try_reopen(self, timeout: float) -> None:
        now = time.monotonic()
        if now < self._next_retry:
            time.sleep(max(0.0, min(timeout, self._next_retry - now)))
            return
        try:
            self.open()
        except DeviceUnavailable as exc:
            log.debug("motors event=reopen_failed detail=%r", str(exc))
            self._next_retry = time.monotonic() + self.cfg.reconnect_interval

    def _handle(self, msg: can.Message) -> bool:
        if msg.is_error_frame:
            self.bus_errors += 1
            busoff = bool(msg.arbitration_id & CAN_ERR_BUSOFF)
            self._fault("bus: bus-off" if busoff else f"bus: error frame {msg.arbitration_id:#x}")
            return False
        if msg.is_extended_id or msg.is_remote_frame:
            return False
        node, cmd = op.split_id(msg.arbitration_id)
        axis = self._by_node.get(node)
        if axis is None:
            return False
        try:
            if cmd == op.HEARTBEAT:
                hb = op.decode_heartbeat(bytes(msg.data), self.cfg.firmware)
                axis.state, axis.error = hb.axis_state, hb.axis_error
                axis.heartbeats += 1
                axis.last_heartbeat = time.monotonic()
                if not hb.axis_error:
                    axis.cleared = True
                elif axis.cleared or time.monotonic() - self._armed_at > self.cfg.arm_timeout:
                    # Right after rearm() a heartbeat sent before Clear_Errors took effect may still carry
                    # the old error: only an error after a clean heartbeat, or one that outlives the arm
                    # timeout, is a new fault.
                    names = "|".join(op.axis_error_names(hb.axis_error, self.cfg.firmware))
                    self._fault(f"{axis.name}: axis error {names}")
            elif cmd == op.GET_ENCODER_ESTIMATES:
                axis.position, axis.velocity = op.decode_encoder_estimates(bytes(msg.data))
                axis.estimates += 1
                self._last_stamp = self.clock()
                return True
        except ProtocolError as exc:
            self.malformed += 1
            log.debug("motors event=malformed axis=%s detail=%r", axis.name, str(exc))
        return False

    def _check_liveness(self) -> None:
        """Heartbeat silence is counted up to the reader's last recv, from when it last resumed listening:
        a starved reader is not a silent bus. A reader that died is a bus fault of its own."""
        now = time.monotonic()
        # a long gap since the previous check means this process, not the bus, fell behind
        poll_gap, self._polled_at = now - self._polled_at, now
        if self._rx_thread is not None and not self._rx_thread.is_alive() and self._rx_error is None:
            self._fault("bus: reader stopped")
        for axis in (self.left, self.right):
            since = self._rx_at - max(axis.last_heartbeat, self._opened_at, self._listening_since)
            lost = f"{axis.name}: heartbeat lost"
            if since > self.cfg.heartbeat_timeout and lost not in self.faults:
                log.warning(
                    "motors event=heartbeat_lost axis=%s since_s=%.3f poll_gap_s=%.3f",
                    axis.name, since, poll_gap,
                )
                self._fault(lost)
            if (
                self.armed
                and axis.state != op.STATE_CLOSED_LOOP
                and now - self._armed_at > self.cfg.arm_timeout
            ):
                if axis.error:  # it left closed loop because of an error: name the error, not the symptom
                    names = "|".join(op.axis_error_names(axis.error, self.cfg.firmware))
                    self._fault(f"{axis.name}: axis error {names}")
                else:
                    self._fault(f"{axis.name}: not in closed loop ({axis.state_name()})")
