"""Helpers shared by the tests that run zenoh peers and processes on 127.0.0.1."""

from __future__ import annotations

import time

WAIT = 10.0  # s: deadline for what must happen; a test fails only if it never does


def wait_for(predicate, timeout: float = WAIT) -> bool:
    """Poll `predicate` every 10 ms until it holds or `timeout` passes; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())
