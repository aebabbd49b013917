"""Listener ports for peers on one host (the SIL harness, the loopback tests).

A port from `bind(("127.0.0.1", 0))` lies in the kernel's ephemeral range, the range every outgoing TCP
connection draws its local port from: between the pick and the listener's own bind, a zenoh peer connecting
elsewhere can take it (CI at be3b673: a robot exited at startup with "Address already in use" on the port
the harness had picked for it). Ports picked below that range are never handed to an outgoing connection,
and a process never hands out the same one twice.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_SPAN = 10_000  # ports below the ephemeral range to pick from
_given: set[int] = set()


def _ephemeral_low() -> int:
    try:
        return int(_RANGE_FILE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default range is 32768-60999


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on `host`, free now, below the ephemeral range, not handed out before by this process."""
    high = _ephemeral_low()
    low = max(1024, high - _SPAN)
    for _ in range(1000):
        port = random.randrange(low, high)
        if port in _given:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
        _given.add(port)
        return port
    raise OSError(f"no free TCP port on {host} in [{low}, {high})")
