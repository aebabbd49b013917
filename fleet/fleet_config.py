"""The coordinator's configuration (fleet.toml): the fleet core as [core], the zenoh session as [zenoh].

    fleet = "hall"
    plan_rate = 5.0
    [core]
    mode = "potential"
    [zenoh]
    listen = ["tcp/0.0.0.0:7447"]

Every key, with its unit and default, is in docs/configuration.md (generated from the fields below).
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fleet.core import FleetConfig
from msgs import keys
from msgs.config import from_mapping, param
from msgs.errors import ConfigError
from msgs.validate import Limits
from msgs.zenoh_session import ZenohSettings
from ros2face.settings import CoordinatorRos2Settings


@dataclass(frozen=True, slots=True)
class CoordinatorConfig:
    fleet: str = param("default", "fleet name, the first level under sf/ of every key; robots, coordinator "
                                  "and operator CLI must agree on it")
    plan_rate: float = param(5.0, "formation plans per second", "Hz", lo=5.0, hi=10.0)
    robot_lease: float = param(2.0, "a robot that goes away leaves the plan within this time: at once when "
                                    "its liveliness token is withdrawn, and once its last report is this "
                                    "old even while its token stays", "s", lo=0.2, hi=10.0)
    forget_after: float = param(60.0, "a robot without a token stays listed in status (as gone) until its "
                                      "last report is this old", "s", lo=0.0, hi=86400.0)
    max_clock_skew: float = param(0.5, "a report stamped further in the future than this (by the "
                                       "coordinator's clock) is dropped: it would outrank the robot's real "
                                       "reports", "s", lo=0.01, hi=10.0)
    max_command_age: float = param(2.0, "a RELEASE or DESIGNATE command older than this (or stamped beyond "
                                        "max_clock_skew ahead) is not relayed to the robots; an ESTOP always "
                                        "is", "s", lo=0.01, hi=600.0)
    core: FleetConfig = param(FleetConfig(), "the formation planner (fleet.core)")
    limits: Limits = param(Limits(), "what a report or command received may say (msgs.validate)")
    zenoh: ZenohSettings = param(ZenohSettings(), "the coordinator's zenoh session; robots connect to its "
                                                  "listen endpoints")
    ros2: CoordinatorRos2Settings = param(CoordinatorRos2Settings(), "the optional ROS 2 face and the "
                                                                     "recording's schemas (docs/ros2.md)")

    def __post_init__(self) -> None:
        try:
            keys.check_token(self.fleet, "fleet")
        except ValueError as exc:
            raise ConfigError(f"fleet: {exc}") from exc
        z = self.zenoh
        if z.mode == "peer" and not (z.listen or z.connect or z.config_file):
            raise ConfigError("zenoh.listen: the coordinator needs an endpoint robots can reach, e.g. "
                              "listen = [\"tcp/0.0.0.0:7447\"] (or connect to a router in client mode)")
        # The lease is a promise; each way a robot can vanish must be caught within it.
        if self.zenoh.lease > self.robot_lease:
            raise ConfigError(f"robot_lease: {self.robot_lease} s is shorter than zenoh.lease "
                              f"{self.zenoh.lease} s, after which a silent robot's token is withdrawn")
        if self.core.max_report_age > self.robot_lease:
            raise ConfigError(f"robot_lease: {self.robot_lease} s is shorter than core.max_report_age "
                              f"{self.core.max_report_age} s")

    @property
    def plan_period(self) -> float:
        return 1.0 / self.plan_rate


def load(path: str | Path | None = None, *, mode: str | None = None, fleet: str | None = None,
         plan_rate: float | None = None, listen: Sequence[str] | None = None,
         connect: Sequence[str] | None = None) -> CoordinatorConfig:
    """The config from `path` (or the defaults), then the CLI's overrides (None: keep the file's value).

    The overrides are merged into the TOML table before validation, so a bad flag is reported by the same
    dotted key and allowed range as the same value in the file."""
    data = _read(path) if path is not None else {}
    for table, key, value in ((None, "fleet", fleet), (None, "plan_rate", plan_rate), ("core", "mode", mode),
                              ("zenoh", "listen", listen), ("zenoh", "connect", connect)):
        if value is None:
            continue
        target = data if table is None else data.setdefault(table, {})
        if not isinstance(target, dict):
            raise ConfigError(f"{table}: expected a table, got {type(target).__name__}")
        target[key] = list(value) if isinstance(value, list | tuple) else value
    return from_mapping(CoordinatorConfig, data)


def _read(path: str | Path) -> dict:
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file not found: {path}") from exc
    except ValueError as exc:  # TOMLDecodeError, non-UTF-8 bytes, integers past the 4300-digit limit
        raise ConfigError(f"{path}: invalid TOML: {exc}") from exc


def operator_settings(cfg: CoordinatorConfig) -> ZenohSettings:
    """How the operator CLI on the coordinator's machine reaches it (fleet.operator.operator_settings)."""
    from fleet.operator import operator_settings as from_zenoh

    return from_zenoh(cfg.zenoh)
