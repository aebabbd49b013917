"""Arbitrary bytes never raise anything but DriverError, and the parsers resynchronise after garbage."""

import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.drivers import rplidar_protocol as rp
from onboard.drivers.config import LidarDriverConfig
from onboard.drivers.errors import DriverError
from onboard.drivers.ldlidar import LdLidarDriver
from onboard.drivers.ldlidar_protocol import LdPacketParser, crc8, decode_packet
from onboard.drivers.rplidar import RplidarDriver


def ld_packet(k: int) -> bytes:
    """A valid packet built here from the manual's layout, independent of the emulator."""
    start = (k * 960) % 36000
    body = struct.pack("<BBHH", 0x54, 0x2C, 3600, start)
    for i in range(12):
        body += struct.pack("<HB", 500 + 37 * ((k + i) % 50), 100 + i)
    body += struct.pack("<HH", (start + 880) % 36000, k)
    return body + bytes((crc8(body),))


def rp_nodes(revolutions: int, per_rev: int = 50) -> tuple[bytes, list[rp.Node]]:
    raw, nodes = bytearray(), []
    for k in range(revolutions * per_rev):
        i = k % per_rev
        q6 = i * 360 * 64 // per_rev
        q2 = 4000 + 13 * k
        raw += struct.pack("<BHH", (10 << 2) | (0b01 if i == 0 else 0b10), (q6 << 1) | 1, q2)
        nodes.append(rp.Node(start=i == 0, quality=10, angle_deg=q6 / 64, distance_mm=q2 / 4))
    return bytes(raw), nodes


@settings(max_examples=150, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=6))
def test_arbitrary_bytes_raise_nothing_but_driver_errors(chunks):
    for driver in (
        RplidarDriver(LidarDriverConfig(model="rplidar_a1")),
        LdLidarDriver(LidarDriverConfig(model="ld06")),
    ):
        for t, chunk in enumerate(chunks):
            try:
                scans = driver._handle(chunk, float(t))
            except DriverError:
                continue
            for scan in scans:
                assert len(scan.ranges) == driver.cfg.beams


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=400), st.integers(0, 50))
def test_ld_parser_is_back_in_sync_within_one_packet(garbage, first):
    packets = [ld_packet(first + k) for k in range(4)]
    parser = LdPacketParser()
    out = parser.feed(garbage + b"".join(packets))
    expected = [decode_packet(p) for p in packets]
    assert out[-3:] == expected[1:], "lost more than the first packet after garbage"


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=400), st.integers(1, 4))
def test_rplidar_parser_is_back_in_sync_within_one_revolution(garbage, split):
    raw, nodes = rp_nodes(2)
    parser = rp.NodeParser()
    stream = garbage + raw
    cut = len(stream) // split
    out = parser.feed(stream[:cut]) + parser.feed(stream[cut:])
    assert out[-50:] == nodes[-50:], "second revolution not decoded exactly after garbage"
