"""An LDROBOT LD06 / LD19 on a pseudo-terminal at its real packet rate (LD06/LD19 manuals: 4500 samples/s,
12 points per 47-byte packet, 10 Hz default rotation, 230400 baud). Written from the manuals, independently of
onboard.drivers: its CRC is the bitwise form of polynomial 0x4D, the driver's is table-driven.

`ranges_fn(angles, now) -> ranges` as for the RPLIDAR emulator: REP-103 angles (rad), metres, inf for no
return; called once per packet (12 samples, 2.7 ms), so that each sample shows the world as it is when the
sample is sent, as a turning lidar's do. Called once per revolution, as before, a whole revolution showed the
world of its first sample, and the driver's per-beam times (each beam when it was measured) were wrong by up
to a revolution.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from sim_hil.devices.pty_device import PtyDevice
from sim_hil.devices.rplidar_emulator import RangesFn

SAMPLE_RATE = 4500
POINTS = 12


def crc8_bitwise(data: bytes) -> int:
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x4D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def packet_bytes(
    speed_dps: int,
    angles_cw_deg: list[float],
    distances_mm: list[int],
    intensities: list[int],
    timestamp_ms: int,
) -> bytes:
    body = struct.pack("<BBHH", 0x54, 0x2C, speed_dps, int(round(angles_cw_deg[0] * 100)) % 36000)
    for d, q in zip(distances_mm, intensities, strict=True):
        body += struct.pack("<HB", d, q)
    body += struct.pack("<HH", int(round(angles_cw_deg[-1] * 100)) % 36000, timestamp_ms % 30000)
    return body + bytes((crc8_bitwise(body),))


class Ld06Emulator(PtyDevice):
    def __init__(
        self, ranges_fn: RangesFn, model: str = "ld06", rev_hz: float = 10.0, max_range: float = 12.0, **kw
    ):
        super().__init__(name=model, **kw)
        self.ranges_fn = ranges_fn
        self.rev_hz = rev_hz
        self.max_range = max_range
        self.samples_per_rev = int(round(SAMPLE_RATE / rev_hz))
        # one revolution's sample angles, twice over so that a packet across the zero mark is one slice
        cw = np.arange(2 * self.samples_per_rev) % self.samples_per_rev * (360.0 / self.samples_per_rev)
        self._cw_deg, self._ccw_rad = cw.tolist(), np.radians(-cw)
        self.packets = 0
        self._t0: float | None = None
        self._sample = 0

    def on_plug(self) -> None:
        self._t0 = None
        self._sample = 0

    def _packet(self, first: int, now: float) -> tuple[list[float], list[float]]:
        """Samples first .. first + POINTS - 1: clockwise angles (deg), and ranges (m) as the world is now."""
        k = first % self.samples_per_rev
        ranges = self.ranges_fn(self._ccw_rad[k : k + POINTS], now)
        return self._cw_deg[k : k + POINTS], np.asarray(ranges, dtype=np.float64).tolist()

    def on_tick(self, now: float) -> None:
        if self._t0 is None:
            self._t0 = now
        if self.stalled(now):
            self._t0 = now - self._sample / SAMPLE_RATE
            return
        out = bytearray()
        while (self._sample + POINTS) / SAMPLE_RATE <= now - self._t0:
            angles, ranges = self._packet(self._sample, now)
            dists = [round(r * 1000) if math.isfinite(r) and 0 < r <= self.max_range else 0 for r in ranges]
            out += packet_bytes(
                int(round(360 * self.rev_hz)),
                angles,
                dists,
                [200 if d else 0 for d in dists],
                int(now * 1000),
            )
            self._sample += POINTS
            self.packets += 1
        if out:
            self._write(bytes(out))
