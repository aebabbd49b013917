"""Listener ports for peers on one host (the SIL harness, the loopback tests).

A port from `bind(("127.0.0.1", 0))` lies in the kernel's ephemeral range, the range every outgoing TCP
connection draws its local port from: between the pick and the listener's own bind, a zenoh peer connecting
elsewhere can take it (CI at be3b673: a robot exited at startup with "Address already in use" on the port
the harness had picked for it). Ports picked outside that range (below it, or above it where it starts low)
are never handed to an outgoing connection, and a process never hands out the same one twice.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_SPAN = 10_000  # ports below the ephemeral range to pick from
_given: set[int] = set()


def _ephemeral_range() -> tuple[int, int]:
    try:
        low, high = (int(x) for x in _RANGE_FILE.read_text().split()[:2])
        return low, high
    except (OSError, ValueError):
        return 32768, 60999  # Linux's default


def _pick_range() -> tuple[int, int]:
    """[low, high) of the ports to pick from: up to _SPAN below the ephemeral range, or above it where the
    range starts too low to leave room."""
    low, high = _ephemeral_range()
    if low - 1024 >= 1000:
        return max(1024, low - _SPAN), low
    return high + 1, min(65536, high + 1 + _SPAN)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on `host`, free now, outside the ephemeral range, not handed out before by this process."""
    low, high = _pick_range()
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
