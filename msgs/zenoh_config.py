"""How a process joins the fleet's zenoh network: the `[zenoh]` config table and the zenoh.Config it makes.

No numpy here (the operator's command line opens its session before numpy has loaded); msgs.zenoh_session
opens sessions with it and re-exports both names.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import zenoh

from msgs.config import param
from msgs.errors import ConfigError

_PROTOCOLS = ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws", "serial")


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """How a process joins the fleet's zenoh network (the `[zenoh]` table of robot.toml and fleet.toml)."""

    mode: str = param("peer", "peer: talk to other peers directly; client: go through a zenohd router",
                      choices=("peer", "client"))
    listen: tuple[str, ...] = param((), "endpoints to accept connections on, e.g. tcp/192.168.1.10:7447; "
                                        "empty: accept none (this process only connects out)")
    connect: tuple[str, ...] = param((), "endpoints to connect to (the coordinator, other peers or a "
                                         "router); retried in the background until they answer")
    multicast_scouting: bool = param(False, "discover peers by UDP multicast on the LAN "
                                            "(off: explicit endpoints only)")
    config_file: str = param("", "optional zenoh JSON5 config (TLS, access control, ...); the keys of this "
                                 "table are applied over it")
    lease: float = param(1.0, "a peer silent for this long is declared dead and its tokens withdrawn", "s",
                         lo=0.1, hi=60.0)
    keep_alive: int = param(4, "keep-alive messages sent per lease period", lo=1, hi=20)
    insecure: bool = param(False, "allow `follow-onboard run` / `follow-fleet run` without mutual TLS and an "
                                  "access-control list (docs/security.md); only for a bench or a simulation")
    connect_retry_max: float = param(1.0, "longest wait between two tries of an unanswered connect endpoint",
                                     "s", lo=0.05, hi=60.0)

    def __post_init__(self) -> None:
        for name in ("listen", "connect"):
            for endpoint in getattr(self, name):
                proto, sep, address = endpoint.partition("/")
                if not sep or not address or proto not in _PROTOCOLS:
                    raise ConfigError(f"zenoh.{name}: {endpoint!r} is not an endpoint like "
                                      f"tcp/127.0.0.1:7447 (protocols: {', '.join(_PROTOCOLS)})")
        if self.mode == "client" and not self.connect:
            raise ConfigError("zenoh.connect: client mode needs at least one router endpoint")
        if self.mode == "client" and self.listen:
            raise ConfigError("zenoh.listen: a client does not listen; use mode = \"peer\"")


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """The zenoh.Config for `settings`: the config file (if any) with this table's keys applied over it.

    mode, multicast scouting, lease and keep-alive always come from the settings (they are this project's
    contract). listen/connect replace the file's lists when given; without a file an empty listen list
    means no listener at all, instead of zenoh's default of every interface on a random port.
    """
    cfg = zenoh.Config.from_file(settings.config_file) if settings.config_file else zenoh.Config()
    cfg.insert_json5("mode", json.dumps(settings.mode))
    cfg.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    cfg.insert_json5("transport/link/tx/lease", json.dumps(round(settings.lease * 1000)))
    cfg.insert_json5("transport/link/tx/keep_alive", json.dumps(settings.keep_alive))
    if settings.listen or not settings.config_file:
        cfg.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
    if settings.connect or not settings.config_file:
        cfg.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    # Keep retrying unanswered endpoints in the background instead of failing the open: a robot may boot
    # before the coordinator, and either may restart at any time.
    cfg.insert_json5("connect/exit_on_failure", "false")
    retry_max_ms = round(settings.connect_retry_max * 1000)
    cfg.insert_json5("connect/retry", json.dumps({"period_init_ms": min(100, retry_max_ms),
                                                  "period_max_ms": retry_max_ms,
                                                  "period_increase_factor": 2}))
    return cfg
