"""Secure by default: a robot or a coordinator starts only with mutual TLS and an access-control list.

`require_secure(settings, process)` raises ConfigError unless the zenoh config (the `[zenoh]` table over its
`config_file`) has mutual TLS on (`transport/link/tls/enable_mtls`), TLS as its only link protocol (or only
`tls/` endpoints), and access control on with `default_permission: "deny"`, as the shipped
systemd/tls/zenoh-*-tls.json5 files do (docs/security.md). `insecure = true` in the table lifts the check,
for a bench or a simulation on loopback; the process then says so in its log.
"""

from __future__ import annotations

import json
import logging

from msgs.errors import ConfigError
from msgs.zenoh_session import ZenohSettings, zenoh_config

log = logging.getLogger(__name__)

HOW = ("point zenoh.config_file at the shipped systemd/tls/zenoh-{role}-tls.json5 with tls/ endpoints "
       "(docs/security.md), or set zenoh.insecure = true for a bench or a simulation")


def _get(cfg, path: str):
    try:
        return json.loads(cfg.get_json(path))
    except Exception:  # zenoh raises its own error type for a path the config does not have
        return None


def require_secure(settings: ZenohSettings, process: str, role: str) -> None:
    """ConfigError naming what is missing unless `settings` give TLS and access control (module docstring)."""
    if settings.insecure:
        log.warning("%s runs INSECURE (zenoh.insecure = true): links are not authenticated and any peer may "
                    "publish plans, commands and reports", process)
        return
    how = HOW.format(role=role)
    if not settings.config_file:
        raise ConfigError(f"zenoh.config_file: {process} refuses to start without mutual TLS and access "
                          f"control; {how}")
    try:
        cfg = zenoh_config(settings)
    except Exception as exc:  # zenoh's error for an unreadable or invalid file
        raise ConfigError(f"zenoh.config_file: {settings.config_file}: {exc}") from exc
    missing = []
    if _get(cfg, "transport/link/tls/enable_mtls") is not True:
        missing.append("transport/link/tls/enable_mtls is not true")
    endpoints = (_get(cfg, "listen/endpoints") or []) + (_get(cfg, "connect/endpoints") or [])
    tls_only = _get(cfg, "transport/link/protocols") == ["tls"]
    if not tls_only and not all(str(e).startswith("tls/") for e in endpoints):
        missing.append("links other than tls/ are allowed (set transport/link/protocols to [\"tls\"])")
    if _get(cfg, "access_control/enabled") is not True:
        missing.append("access_control/enabled is not true")
    elif _get(cfg, "access_control/default_permission") != "deny":
        missing.append("access_control/default_permission is not \"deny\"")
    if missing:
        raise ConfigError(f"zenoh.config_file: {settings.config_file}: {'; '.join(missing)}: {process} "
                          f"refuses to start; {how}")
