"""An RPLIDAR A1/A2/A3 on a pseudo-terminal, byte for byte (Slamtec interface protocol LR001, standard SCAN).

Ranges come from `ranges_fn(angles, now) -> ranges`: angles in the laser frame (REP-103, counter-clockwise
radians), ranges in metres (inf: no return). It is called once per revolution with all of that revolution's
beam angles. Written from the protocol document, independently of onboard.drivers.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

import numpy as np

from sim_hil.devices.pty_device import PtyDevice

RangesFn = Callable[[np.ndarray, float], np.ndarray]

# (model id byte, nodes per second in standard SCAN, max range m). A1 and A2M8 sample 2 kHz in standard mode.
MODELS = {
    "rplidar_a1": (0x18, 2000, 12.0),
    "rplidar_a2": (0x28, 2000, 12.0),
    "rplidar_a3": (0x31, 4000, 25.0),
}

BOOT_BANNER = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rc9, HW Ver 7\r\nModel: 18\r\n"


def _node_bytes(start: bool, quality: int, angle_deg: float, distance_mm: float) -> bytes:
    angle_q6 = int(round(angle_deg * 64.0)) % (360 * 64)
    distance_q2 = min(int(round(distance_mm * 4.0)), 0xFFFF)
    first = (quality << 2) | (0b01 if start else 0b10)
    return struct.pack("<BHH", first, (angle_q6 << 1) | 1, distance_q2)


class RplidarEmulator(PtyDevice):
    def __init__(
        self,
        ranges_fn: RangesFn,
        model: str = "rplidar_a1",
        rev_hz: float = 10.0,
        streaming_at_start: bool = False,
        **kw,
    ):
        super().__init__(name=model, **kw)
        self.ranges_fn = ranges_fn
        self.model = model
        self.model_id, self.node_rate, self.max_range = MODELS[model]
        self.rev_hz = rev_hz
        self.nodes_per_rev = int(round(self.node_rate / rev_hz))
        self.health = (0, 0)  # (status 0 GOOD / 1 WARNING / 2 ERROR, error code)
        self.motor_pwm = 0 if model == "rplidar_a3" else 1  # A1/A2: motor on DTR, which a pty cannot carry
        self.commands: list[int] = []
        self.revolutions = 0
        self._rx = bytearray()
        self._streaming_at_start = streaming_at_start
        self._scanning = False
        self._stale_before_descriptor = b""
        self._t0: float | None = None
        self._emitted = 0
        self._rev_ranges = np.zeros(0)
        self._rev_index = -1
        self._banner_at: float | None = None

    # -- fault injection ----------------------------------------------------------------------------------
    def stale_bytes_before_next_descriptor(self, data: bytes) -> None:
        """Emulate the unclean-stop race: old nodes still in flight ahead of the next SCAN descriptor."""
        self._stale_before_descriptor = data

    def set_health(self, status: int, error_code: int = 0) -> None:
        self.health = (status, error_code)

    # -- protocol ------------------------------------------------------------------------------------------
    def on_plug(self) -> None:
        # Power-up. `streaming_at_start` models a host that died without STOP: the first plug finds it
        # streaming.
        self._rx.clear()
        self._scanning, self._streaming_at_start = self._streaming_at_start, False
        self._t0 = None
        self._emitted = 0

    def _descriptor(self, length: int, mode: int, dtype: int) -> bytes:
        return bytes((0xA5, 0x5A)) + struct.pack("<I", (mode << 30) | length) + bytes((dtype,))

    def on_bytes(self, data: bytes, now: float) -> None:
        self._rx += data
        while self._rx:
            if self._rx[0] != 0xA5:
                del self._rx[0]
                continue
            if len(self._rx) < 2:
                return
            cmd = self._rx[1]
            payload = b""
            if cmd & 0x80:  # commands >= 0x80 carry a payload with size and checksum
                if len(self._rx) < 3 or len(self._rx) < 4 + self._rx[2]:
                    return
                size = self._rx[2]
                frame = bytes(self._rx[: 4 + size])
                del self._rx[: 4 + size]
                check = 0
                for b in frame[:-1]:
                    check ^= b
                if check != frame[-1]:
                    continue  # the device silently ignores a request with a bad checksum
                payload = frame[3:-1]
            else:
                del self._rx[:2]
            self.commands.append(cmd)
            self._command(cmd, payload, now)

    def _command(self, cmd: int, payload: bytes, now: float) -> None:
        if cmd == 0x25:  # STOP
            self._scanning = False
        elif cmd == 0x40:  # RESET: reboot, print the banner a little later
            self._scanning = False
            self._banner_at = now + 0.005
        elif cmd in (0x20, 0x21):  # SCAN, FORCE_SCAN
            if self._stale_before_descriptor:
                self._write(self._stale_before_descriptor)
                self._stale_before_descriptor = b""
            self._write(self._descriptor(5, 1, 0x81))
            self._begin_scan(now)
        elif cmd == 0x50:  # GET_INFO
            serial = bytes(range(0x10, 0x20))
            self._write(self._descriptor(20, 0, 0x04) + bytes((self.model_id, 29, 1, 7)) + serial)
        elif cmd == 0x52:  # GET_HEALTH
            self._write(self._descriptor(3, 0, 0x06) + struct.pack("<BH", *self.health))
        elif cmd == 0xF0 and len(payload) == 2:  # SET_MOTOR_PWM (A3)
            self.motor_pwm = struct.unpack("<H", payload)[0]

    def _begin_scan(self, now: float) -> None:
        self._scanning = True
        self._t0 = now
        self._emitted = 0

    def on_tick(self, now: float) -> None:
        if self._banner_at is not None and now >= self._banner_at:
            self._banner_at = None
            self._write(BOOT_BANNER)
        if not self._scanning:
            return
        if self._t0 is None:
            self._t0 = now
        if self.motor_pwm == 0 or self.stalled(now):
            self._t0 = now - self._emitted / self.node_rate  # a stopped motor delays, it does not skip
            return
        due = int((now - self._t0) * self.node_rate) - self._emitted
        out = bytearray()
        for _ in range(max(0, due)):
            out += self._next_node(now)
        if out:
            self._write(bytes(out))

    def _next_node(self, now: float) -> bytes:
        k = self._emitted
        self._emitted += 1
        rev, i = divmod(k, self.nodes_per_rev)
        if rev != self._rev_index:
            self._rev_index = rev
            self.revolutions += 1
            cw_deg = np.arange(self.nodes_per_rev) * (360.0 / self.nodes_per_rev)
            # The device turns clockwise; the world speaks REP-103 counter-clockwise radians.
            ccw = np.radians(-cw_deg)
            self._rev_ranges = np.asarray(self.ranges_fn(ccw, now), dtype=np.float64)
        r = float(self._rev_ranges[i])
        valid = math.isfinite(r) and 0.0 < r <= self.max_range
        return _node_bytes(
            i == 0, 15 if valid else 0, i * 360.0 / self.nodes_per_rev, r * 1000.0 if valid else 0.0
        )
