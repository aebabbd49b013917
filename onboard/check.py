"""`follow-onboard check --config robot.toml`: what a technician runs first on a new robot.

Probes the lidar (info, health, one full scan) and the motor controllers (the CAN channel, both axes'
heartbeat,
state, errors and encoder estimates) from the [lidar] and [motors] tables, prints one PASS/FAIL line per probe
and exits non-zero if any probe failed. It never arms the axes.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from msgs.config import from_mapping
from msgs.errors import ConfigError
from onboard.drivers import make_lidar, make_motors
from onboard.drivers.config import LidarDriverConfig, MotorDriverConfig
from onboard.drivers.errors import DriverError
from onboard.drivers.odrive_protocol import axis_error_names

Report = Callable[[bool, str, str], None]


def load_tables(path: str | Path) -> tuple[LidarDriverConfig | None, MotorDriverConfig | None]:
    """The [lidar] and [motors] tables of a robot config (other tables are left to their owners)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"config file not found: {path}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from exc
    lidar = from_mapping(LidarDriverConfig, data["lidar"], prefix="lidar") if "lidar" in data else None
    motors = from_mapping(MotorDriverConfig, data["motors"], prefix="motors") if "motors" in data else None
    return lidar, motors


def probe_lidar(cfg: LidarDriverConfig, report: Report, scan_timeout: float = 2.0) -> None:
    driver = make_lidar(cfg)
    where = f"{cfg.model} on {cfg.port} @ {cfg.baud_rate} baud"
    try:
        driver.open()
    except DriverError as exc:
        report(False, "lidar port", str(exc))
        return
    try:
        report(True, "lidar port", where)
        if hasattr(driver, "info"):
            try:
                info = driver.info()
                report(
                    True,
                    "lidar info",
                    f"model {info.model:#04x} firmware {info.firmware[0]}.{info.firmware[1]:02d}"
                    f" hardware {info.hardware} serial {info.serial}",
                )
                health = driver.health()
                report(
                    health.status != "ERROR",
                    "lidar health",
                    f"{health.status} (error code {health.error_code})",
                )
            except DriverError as exc:
                report(False, "lidar info", str(exc))
        deadline = time.monotonic() + scan_timeout
        scan = None
        while scan is None and time.monotonic() < deadline:
            scan = driver.read_scan(timeout=min(0.5, max(0.01, deadline - time.monotonic())))
        if scan is None:
            report(
                False,
                "lidar scan",
                f"no full revolution in {scan_timeout:.1f} s ({driver.last_error or 'no data'})",
            )
            return
        valid = np.isfinite(scan.ranges)
        nearest = float(scan.ranges[valid].min()) if valid.any() else math.inf
        report(
            bool(valid.any()),
            "lidar scan",
            f"{int(valid.sum())}/{len(scan.ranges)} beams with a return, "
            f"{1.0 / scan.scan_time:.1f} Hz, nearest {nearest:.3f} m",
        )
    finally:
        driver.close()


def probe_motors(cfg: MotorDriverConfig, report: Report, listen: float = 0.5) -> None:
    motors = make_motors(cfg)
    try:
        motors.open()
    except DriverError as exc:
        report(False, "can channel", str(exc))
        return
    try:
        report(True, "can channel", f"{cfg.interface}:{cfg.channel} @ {cfg.bitrate} bit/s")
        motors.request_heartbeats()
        motors.request_estimates()
        deadline = time.monotonic() + listen
        while time.monotonic() < deadline:
            motors.poll(timeout=0.02)
        for axis in (motors.left, motors.right):
            name = f"axis {axis.name} (node {axis.node_id})"
            if axis.heartbeats == 0:
                report(False, name, f"no heartbeat in {listen:.1f} s")
                continue
            errors = axis_error_names(axis.error, cfg.firmware)
            report(
                not errors,
                name,
                f"state {axis.state_name()}, errors {'|'.join(errors) or 'none'}, "
                f"{axis.heartbeats} heartbeats, {axis.estimates} estimates, "
                f"position {axis.position:.3f} turns",
            )
        bus_faults = [f for f in motors.faults if f.startswith("bus")]
        report(
            not bus_faults, "can bus", "; ".join(bus_faults) or f"no errors ({motors.malformed} malformed)"
        )
    finally:
        motors.close()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="robot TOML with [lidar] and [motors] tables")
    parser.add_argument("--skip-lidar", action="store_true", help="do not probe the lidar")
    parser.add_argument("--skip-motors", action="store_true", help="do not probe the motor controllers")
    parser.add_argument(
        "--scan-timeout", type=float, default=2.0, help="wait this long for one full scan (s)"
    )


def run(args: argparse.Namespace, out=sys.stdout) -> int:
    failures = 0

    def report(ok: bool, what: str, detail: str) -> None:
        nonlocal failures
        failures += not ok
        print(f"{'PASS' if ok else 'FAIL'}  {what:<24} {detail}", file=out, flush=True)

    try:
        lidar, motors = load_tables(args.config)
    except ConfigError as exc:
        report(False, "config", str(exc))
        return 2
    if not args.skip_lidar:
        if lidar is None:
            report(False, "lidar", f"no [lidar] table in {args.config}")
        else:
            probe_lidar(lidar, report, args.scan_timeout)
    if not args.skip_motors:
        if motors is None:
            report(False, "motors", f"no [motors] table in {args.config}")
        else:
            probe_motors(motors, report)
    print(f"{'OK' if failures == 0 else 'FAILED'}: {failures} probe(s) failed", file=out)
    return 0 if failures == 0 else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="follow-onboard check", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
