"""`RobotConfig`: everything `follow-onboard run` reads from robot.toml, validated at load.

Tables: `[core]` (onboard.core.OnboardConfig: id, anchor, model, tracker, safety, ...), `[lidar]` and
`[motors]` (onboard.drivers.config), `[zenoh]` (msgs.zenoh_session.ZenohSettings), `[ros2]` (the optional
ROS 2 face, ros2face.settings); top-level keys are the fleet name and the process's own loop settings.
systemd/robot.example.toml shows every table.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

from msgs import keys
from msgs.config import from_mapping, param
from msgs.errors import ConfigError
from msgs.validate import Limits
from msgs.zenoh_session import ZenohSettings
from onboard.core import OnboardConfig
from onboard.drivers.config import LidarDriverConfig, MotorDriverConfig
from ros2face import graph
from ros2face.settings import RobotRos2Settings


@dataclass(frozen=True)
class RobotConfig:
    fleet: str = param("default", "fleet name: every key lives under sf/<fleet>/")
    cycle_timeout: float = param(
        0.15,
        "without a new scan for this long the loop runs a cycle anyway, so the governor sees the scan "
        "go stale, stops the wheels and the report still goes out",
        "s",
        lo=0.02,
        hi=2.0,
    )
    poll_period: float = param(
        0.01,
        "longest sleep of the loop between two looks at the motors, commands and the scan slot",
        "s",
        lo=0.001,
        hi=0.1,
    )
    lidar_read_timeout: float = param(
        0.1,
        "longest single read_scan call of the lidar thread (bounds how fast it notices a stop)",
        "s",
        lo=0.01,
        hi=1.0,
    )
    max_plan_age: float = param(
        1.0,
        "a formation plan older than this on arrival (clock skew, a replay) is dropped",
        "s",
        lo=0.01,
        hi=60.0,
    )
    max_command_age: float = param(
        2.0,
        "a RELEASE or DESIGNATE command older than this on arrival is dropped; an ESTOP always acts",
        "s",
        lo=0.01,
        hi=600.0,
    )
    max_clock_skew: float = param(
        0.5,
        "a plan or command stamped further in the future than this (by this robot's clock) is dropped: a "
        "coordinator whose clock jumped, or a forged stamp, must not outrank the plans that follow it",
        "s",
        lo=0.01,
        hi=10.0,
    )
    arm_at_start: bool = param(True, "enter closed loop once the devices are open; off: wait for a RELEASE")
    core: OnboardConfig = param(OnboardConfig(), "the onboard core")
    lidar: LidarDriverConfig = param(LidarDriverConfig(), "the lidar driver")
    motors: MotorDriverConfig = param(MotorDriverConfig(), "the motor controllers")
    zenoh: ZenohSettings = param(ZenohSettings(), "how this robot joins the fleet's zenoh network")
    limits: Limits = param(Limits(), "what a plan or command received may say (msgs.validate)")
    ros2: RobotRos2Settings = param(RobotRos2Settings(), "the optional ROS 2 face (docs/ros2.md)")

    def __post_init__(self) -> None:
        try:
            keys.check_token(self.fleet, "fleet")
        except ValueError as exc:
            raise ConfigError(f"fleet: {exc}") from exc
        try:
            keys.check_token(self.core.robot_id, "robot id")
        except ValueError as exc:
            raise ConfigError(f"core.robot_id: {exc}") from exc
        if self.ros2.enabled and not self.ros2.namespace:
            try:
                graph.check_name(self.core.robot_id, "robot id")
            except ValueError as exc:
                raise ConfigError(f"ros2.namespace: /<robot id> is the default, but {exc}; set "
                                  "ros2.namespace") from exc


# CLI flag -> (table or "", key): what `follow-onboard run` lets the command line override.
OVERRIDES: dict[str, tuple[str, str]] = {
    "fleet": ("", "fleet"),
    "robot_id": ("core", "robot_id"),
    "model": ("core", "model_path"),
    "lidar_port": ("lidar", "port"),
    "motors_channel": ("motors", "channel"),
    "listen": ("zenoh", "listen"),
    "connect": ("zenoh", "connect"),
    "zenoh_mode": ("zenoh", "mode"),
    "zenoh_config": ("zenoh", "config_file"),
}


def load_robot_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> RobotConfig:
    """robot.toml (or the defaults when `path` is None), then the CLI overrides (flag name -> value; None
    means not given), validated together. Raises ConfigError naming the key."""
    data: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError as exc:
            raise ConfigError(f"config file not found: {path}") from exc
        except ValueError as exc:  # TOMLDecodeError, non-UTF-8 bytes, integers past the 4300-digit limit
            raise ConfigError(f"{path}: invalid TOML: {exc}") from exc
    for flag, value in (overrides or {}).items():
        if value is None:
            continue
        if flag not in OVERRIDES:
            raise ConfigError(f"unknown override: {flag}")
        table, key = OVERRIDES[flag]
        target = data if not table else data.setdefault(table, {})
        if not isinstance(target, dict):
            raise ConfigError(f"{table}: expected a table, got {type(target).__name__}")
        target[key] = value
    return from_mapping(RobotConfig, data)


def robot_config_mapping(cfg: RobotConfig) -> dict[str, Any]:
    """The config as nested plain data (tuples as lists), e.g. for writing a TOML file."""

    def plain(value: Any) -> Any:
        if is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in fields(value)}
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    return plain(cfg)
