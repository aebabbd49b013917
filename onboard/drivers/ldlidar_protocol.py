"""LDROBOT LD06 / LD19 serial protocol (LD06 and LD19 development manuals, "communication protocol").

One 47-byte packet, little-endian, 230400 baud, 8N1, streamed without any host command:

    0x54 | 0x2C (ver_len: type 1, 12 points) | speed u16 deg/s | start_angle u16 0.01 deg
    | 12 x (distance u16 mm, intensity u8) | end_angle u16 0.01 deg | timestamp u16 ms (wraps at 30000) |
    CRC-8

CRC-8 over the first 46 bytes: polynomial 0x4D, initial value 0, no reflection, no final xor. The angle of
point i is interpolated linearly from start to end angle (manual, "point cloud data analysis").
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from onboard.drivers.errors import ProtocolError

HEADER = 0x54
VER_LEN = 0x2C
POINTS = 12
PACKET_SIZE = 47
_BODY = struct.Struct("<BBHH" + "HB" * POINTS + "HH")


def _crc_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table(0x4D)


def crc8(data: bytes) -> int:
    crc = 0
    for b in data:
        crc = _CRC_TABLE[crc ^ b]
    return crc


@dataclass(frozen=True, slots=True)
class LdPacket:
    speed_dps: int  # rotation speed, degrees per second
    start_angle: float  # degrees, clockwise
    end_angle: float  # degrees, clockwise
    timestamp_ms: int  # device clock, wraps at 30000
    distances_mm: tuple[int, ...]  # 0 means no return
    intensities: tuple[int, ...]

    def angles(self) -> np.ndarray:
        """Clockwise degrees in [0, 360) of the 12 points, interpolated across a possible 360 -> 0 wrap."""
        span = (self.end_angle - self.start_angle) % 360.0
        return (self.start_angle + span / (POINTS - 1) * np.arange(POINTS)) % 360.0


def decode_packet(packet: bytes) -> LdPacket:
    if len(packet) != PACKET_SIZE:
        raise ProtocolError(f"ld packet: expected {PACKET_SIZE} bytes, got {len(packet)}")
    if packet[0] != HEADER or packet[1] != VER_LEN:
        raise ProtocolError(f"ld packet: bad header {packet[:2].hex()}")
    crc = crc8(packet[:-1])
    if crc != packet[-1]:
        raise ProtocolError(f"ld packet: CRC {packet[-1]:#04x} != computed {crc:#04x}")
    fields = _BODY.unpack_from(packet)
    speed, start = fields[2], fields[3]
    points = fields[4 : 4 + 2 * POINTS]
    end, stamp = fields[4 + 2 * POINTS], fields[5 + 2 * POINTS]
    if start >= 36000 or end >= 36000:
        raise ProtocolError(f"ld packet: angle out of range (start {start}, end {end})")
    return LdPacket(
        speed_dps=speed,
        start_angle=start / 100.0,
        end_angle=end / 100.0,
        timestamp_ms=stamp,
        distances_mm=tuple(points[0::2]),
        intensities=tuple(points[1::2]),
    )


class LdPacketParser:
    """Splits an arbitrary byte stream into valid packets. Garbage and corrupt packets are skipped, and
    counted."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.rejected = 0  # packets with a header but a bad CRC or angle
        self.skipped_bytes = 0

    def feed(self, data: bytes) -> list[LdPacket]:
        self._buf += data
        out: list[LdPacket] = []
        buf = self._buf
        while True:
            i = buf.find(bytes((HEADER, VER_LEN)))
            if i < 0:
                # Keep a trailing 0x54: it may be the first half of the next header.
                keep = 1 if buf and buf[-1] == HEADER else 0
                self.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i:
                self.skipped_bytes += i
                del buf[:i]
            if len(buf) < PACKET_SIZE:
                break
            try:
                out.append(decode_packet(bytes(buf[:PACKET_SIZE])))
            except ProtocolError:
                # A header inside garbage, or a corrupt packet: slide one byte and look for the next header.
                self.rejected += 1
                del buf[:1]
                continue
            del buf[:PACKET_SIZE]
        return out

    def reset(self) -> None:
        self._buf.clear()
