"""LDROBOT LD06 / LD19 driver on the shared lidar shell. The device streams on power-up; there are no
commands."""

from __future__ import annotations

import math

import serial

from msgs.messages import LaserScan
from onboard.drivers.ldlidar_protocol import LdPacketParser
from onboard.drivers.lidar_base import LidarDriver


class LdLidarDriver(LidarDriver):
    last_speed_dps = 0

    def _start_stream(self, port: serial.SerialBase) -> None:
        port.reset_input_buffer()

    def _stop_stream(self, port: serial.SerialBase) -> None:
        self._streaming = False

    def _reset_parser(self) -> None:
        super()._reset_parser()
        self._parser = LdPacketParser()
        self._prev_angle = -1.0

    @property
    def rejected_packets(self) -> int:
        return self._parser.rejected

    def _handle(self, data: bytes, now: float) -> list[LaserScan]:
        scans = []
        for packet in self._parser.feed(data):
            self.last_speed_dps = packet.speed_dps
            for angle_deg, mm in zip(packet.angles(), packet.distances_mm, strict=True):
                # A revolution starts where the clockwise angle wraps from ~360 back to ~0.
                start = self._prev_angle >= 0.0 and angle_deg < self._prev_angle - 180.0
                self._prev_angle = float(angle_deg)
                distance = mm / 1000.0 if mm > 0 else math.inf
                angle = -math.radians(angle_deg) + self.cfg.angle_offset
                scan = self._assembler.push(angle, distance, start, now)
                if scan is not None:
                    scans.append(scan)
        return scans
