"""Helpers shared by the tests that run zenoh peers and processes on 127.0.0.1."""

from __future__ import annotations

import time

from msgs.ports import free_port

WAIT = 10.0  # s: deadline for what must happen; a test fails only if it never does


def wait_for(predicate, timeout: float = WAIT) -> bool:
    """Poll `predicate` every 10 ms until it holds or `timeout` passes; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def free_endpoint() -> str:
    """A zenoh TCP endpoint on 127.0.0.1 on a port free now (msgs.ports: outside the ephemeral range)."""
    return f"tcp/127.0.0.1:{free_port()}"
