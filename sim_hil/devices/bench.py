"""Fault-timing figures of the drivers against the emulators: `python -m sim_hil.devices.bench` (JSON, last
line).

Measures, over `--trials` unplug/replug cycles per lidar: the longest read_scan(0.5) call, the time from
unplug
to the driver reporting it, the time from replug to the next full scan; the revolution rate; and the time from
the last heartbeat to the ODrive driver's heartbeat-loss fault.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from onboard.drivers import make_lidar, make_motors
from onboard.drivers.config import LidarDriverConfig, MotorDriverConfig
from sim_hil.devices.ld06_emulator import Ld06Emulator
from sim_hil.devices.odrive_emulator import OdrivePair
from sim_hil.devices.rplidar_emulator import RplidarEmulator
from sim_hil.devices.slcan_adapter import SlcanOdrive


def _room(angles, now):
    return 1.5 + 0.5 * np.sin(3 * angles)


def bench_lidar(model: str, trials: int) -> dict:
    emu = Ld06Emulator(_room, model=model) if model.startswith("ld") else RplidarEmulator(_room, model=model)
    longest, report, pickup, stamps = 0.0, [], [], []

    def timed_read(d):
        nonlocal longest
        t = time.monotonic()
        s = d.read_scan(0.5)
        longest = max(longest, time.monotonic() - t)
        return s

    with emu, make_lidar(LidarDriverConfig(model=model, port=emu.path)) as d:
        for _ in range(trials):
            for _ in range(5):
                s = timed_read(d)
                if s is not None:
                    stamps.append(s.stamp)
            emu.unplug()
            t0 = time.monotonic()
            while d.status == "ok":
                timed_read(d)
            report.append(d.lost_at - t0)
            time.sleep(1.0)
            emu.replug()
            t1 = time.monotonic()
            while timed_read(d) is None:
                pass
            pickup.append(time.monotonic() - t1)
            stamps.clear()
            for _ in range(5):
                s = timed_read(d)
                if s is not None:
                    stamps.append(s.stamp)
    return {
        "max_read_block_s": round(longest, 4),
        "unplug_reported_s_max": round(max(report), 4),
        "replug_scan_s_max": round(max(pickup), 3),
        "scan_hz": round(1.0 / np.diff(stamps).mean(), 2),
    }


def bench_heartbeat(trials: int) -> dict:
    pair = OdrivePair()
    detect = []
    with SlcanOdrive(pair) as emu:
        motors = make_motors(MotorDriverConfig(interface="slcan", channel=emu.path))
        with motors:
            for _ in range(trials):
                motors.poll(0.3)
                motors.rearm()
                end = time.monotonic() + 0.3
                while time.monotonic() < end:
                    motors.set_velocity(1.0, 1.0)
                    motors.poll(0.01)
                pair.drop_heartbeats(0, 1.0)
                last = motors.left.last_heartbeat
                while not motors.faulted:
                    motors.set_velocity(1.0, 1.0)
                    motors.poll(0.01)
                detect.append(time.monotonic() - last)
                time.sleep(1.0)
    return {
        "heartbeat_period_s": pair.heartbeat_period,
        "heartbeat_loss_detected_s_max": round(max(detect), 4),
        "heartbeat_loss_detected_s_mean": round(float(np.mean(detect)), 4),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    args = parser.parse_args(argv)
    result = {}
    for model in ("rplidar_a1", "rplidar_a3", "ld06"):
        print(f"lidar {model} ...", flush=True)
        result[model] = bench_lidar(model, args.trials)
    print("odrive heartbeat ...", flush=True)
    result["odrive_slcan"] = bench_heartbeat(args.trials)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
