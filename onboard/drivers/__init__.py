"""Hardware drivers: serial lidars and CAN motor controllers, picked by name from BACKENDS (python-can style).

A backend's module is imported only when chosen, so a missing vendor library matters only to the robot
using it.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable

from onboard.drivers.config import LidarDriverConfig, MotorDriverConfig
from onboard.drivers.errors import DeviceFault, DeviceUnavailable, DriverError, DriverTimeout, ProtocolError

# name -> (module, class)
BACKENDS: dict[str, tuple[str, str]] = {
    "rplidar_a1": ("onboard.drivers.rplidar", "RplidarDriver"),
    "rplidar_a2": ("onboard.drivers.rplidar", "RplidarDriver"),
    "rplidar_a3": ("onboard.drivers.rplidar", "RplidarDriver"),
    "ld06": ("onboard.drivers.ldlidar", "LdLidarDriver"),
    "ld19": ("onboard.drivers.ldlidar", "LdLidarDriver"),
    "odrive_can": ("onboard.drivers.odrive_can", "OdriveCanMotors"),
}


def backend(name: str) -> type:
    try:
        module, cls = BACKENDS[name]
    except KeyError as exc:
        raise DriverError(f"unknown driver {name!r} (known: {', '.join(sorted(BACKENDS))})") from exc
    return getattr(importlib.import_module(module), cls)


def make_lidar(cfg: LidarDriverConfig, clock: Callable[[], float] = time.time):
    """The configured lidar driver, not yet opened."""
    return backend(cfg.model)(cfg, clock=clock)


def make_motors(cfg: MotorDriverConfig, clock: Callable[[], float] = time.time):
    """The configured motor driver, not yet opened."""
    return backend(cfg.driver)(cfg, clock=clock)


__all__ = [
    "BACKENDS",
    "DeviceFault",
    "DeviceUnavailable",
    "DriverError",
    "DriverTimeout",
    "LidarDriverConfig",
    "MotorDriverConfig",
    "ProtocolError",
    "backend",
    "make_lidar",
    "make_motors",
]
