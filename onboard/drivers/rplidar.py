"""Slamtec RPLIDAR A1/A2/A3 driver (standard SCAN mode) on the shared lidar shell."""

from __future__ import annotations

import errno
import logging
import math
import time

import serial

from msgs.messages import LaserScan
from onboard.drivers import rplidar_protocol as rp
from onboard.drivers.errors import ProtocolError
from onboard.drivers.lidar_base import PORT_ERRORS, LidarDriver

log = logging.getLogger(__name__)

# Protocol spec: wait at least 1 ms after STOP before the next request; 2 ms after RESET the core reboots.
STOP_SETTLE_S = 0.002
START_ATTEMPTS = 3


class RplidarDriver(LidarDriver):
    """A1 and A2 spin their motor while the adapter's DTR line is low; the A3 takes SET_MOTOR_PWM."""

    def _set_motor(self, port: serial.SerialBase, on: bool) -> None:
        if self.cfg.model == "rplidar_a3":
            port.write(rp.motor_pwm_request(self.cfg.motor_pwm if on else 0))
            return
        try:
            port.dtr = not on
        except OSError as exc:
            # A pseudo-terminal (the emulator) or a bare UART has no modem lines: nothing to switch.
            if exc.errno not in (errno.EINVAL, errno.ENOTTY):
                raise

    def _stop_and_flush(self, port: serial.SerialBase) -> None:
        port.write(rp.request(rp.CMD_STOP))
        port.flush()
        time.sleep(STOP_SETTLE_S)
        port.reset_input_buffer()

    def _command(self, port: serial.SerialBase, cmd: int, data_type: int, size: int) -> bytes:
        port.write(rp.request(cmd))
        desc = rp.decode_descriptor(self._read_exact(port, rp.DESCRIPTOR_SIZE, self.cfg.request_timeout))
        if desc.data_type != data_type or desc.length != size:
            raise ProtocolError(
                f"wrong descriptor for {cmd:#04x}: type {desc.data_type:#04x} length {desc.length}"
            )
        return self._read_exact(port, size, self.cfg.request_timeout)

    def _port_or_open(self) -> serial.SerialBase:
        if self._port is None:
            self._open_port()
        assert self._port is not None
        if self._streaming:
            self._stop_stream(self._port)
        return self._port

    def info(self) -> rp.DeviceInfo:
        """GET_INFO (stops a running scan first)."""
        port = self._port_or_open()
        try:
            self._stop_and_flush(port)
            return rp.decode_info(self._command(port, rp.CMD_GET_INFO, rp.TYPE_INFO, rp.INFO_SIZE))
        except PORT_ERRORS as exc:
            self._lost(f"info failed: {exc}")
            raise ProtocolError(f"GET_INFO failed: {exc}") from exc

    def health(self) -> rp.Health:
        """GET_HEALTH (stops a running scan first)."""
        port = self._port_or_open()
        try:
            self._stop_and_flush(port)
            return rp.decode_health(self._command(port, rp.CMD_GET_HEALTH, rp.TYPE_HEALTH, rp.HEALTH_SIZE))
        except PORT_ERRORS as exc:
            self._lost(f"health failed: {exc}")
            raise ProtocolError(f"GET_HEALTH failed: {exc}") from exc

    def reset(self) -> None:
        """RESET: the core reboots (the spec's answer to a health ERROR)."""
        port = self._port_or_open()
        port.write(rp.request(rp.CMD_RESET))
        time.sleep(STOP_SETTLE_S)

    def _start_stream(self, port: serial.SerialBase) -> None:
        # After an unclean stop the lidar may still be streaming nodes, so the SCAN descriptor arrives behind
        # stale bytes ("wrong descriptor"): stop, flush and ask again.
        last: Exception | None = None
        for attempt in range(START_ATTEMPTS):
            self._stop_and_flush(port)
            self._set_motor(port, True)
            port.write(rp.request(rp.CMD_SCAN))
            try:
                raw = self._read_exact(port, rp.DESCRIPTOR_SIZE, self.cfg.request_timeout)
                desc = rp.decode_descriptor(raw)
                if (desc.data_type, desc.length, desc.send_mode) != (
                    rp.TYPE_MEASUREMENT,
                    rp.NODE_SIZE,
                    rp.SEND_MULTIPLE,
                ):
                    raise ProtocolError(f"wrong SCAN descriptor {raw.hex()}")
            except ProtocolError as exc:
                log.warning(
                    "lidar=%s event=wrong_descriptor attempt=%d detail=%r", self.cfg.model, attempt, str(exc)
                )
                last = exc
                continue
            self._reset_parser()
            return
        raise ProtocolError(f"SCAN not acknowledged after {START_ATTEMPTS} attempts: {last}")

    def _stop_stream(self, port: serial.SerialBase) -> None:
        self._stop_and_flush(port)
        self._streaming = False

    def close(self) -> None:
        if self._port is not None:
            try:
                self._set_motor(self._port, False)
            except PORT_ERRORS:
                pass
        super().close()

    def _reset_parser(self) -> None:
        super()._reset_parser()
        self._parser = rp.NodeParser()

    def _handle(self, data: bytes, now: float) -> list[LaserScan]:
        scans = []
        for node in self._parser.feed(data):
            valid = node.quality > 0 and node.distance_mm > 0
            distance = node.distance_mm / 1000.0 if valid else math.inf
            angle = -math.radians(node.angle_deg) + self.cfg.angle_offset
            scan = self._assembler.push(angle, distance, node.start, now)
            if scan is not None:
                scans.append(scan)
        return scans
