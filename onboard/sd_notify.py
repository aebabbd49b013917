"""The systemd notify protocol (sd_notify(3)), written out instead of depending on python-systemd.

A service of Type=notify gets $NOTIFY_SOCKET: an AF_UNIX datagram socket, a filesystem path or, when it starts
with '@', a name in the abstract namespace. Each datagram holds newline-separated VAR=value assignments
(READY=1, WATCHDOG=1, STATUS=..., STOPPING=1). With WatchdogSec= set, systemd also passes $WATCHDOG_USEC (and
$WATCHDOG_PID, the process meant to ping) and restarts the service when no WATCHDOG=1 arrives in time.

python-systemd would add a C extension to every robot for four one-line messages; this file is the whole
protocol. Without $NOTIFY_SOCKET (run by hand, in tests, in the SIL) every call is a no-op.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)


def _address(notify_socket: str) -> str:
    # sd_notify(3): a leading '@' names a socket in the abstract namespace, which Python spells with a NUL.
    return "\0" + notify_socket[1:] if notify_socket.startswith("@") else notify_socket


class SystemdNotifier:
    """Sends notify messages to systemd. Never raises: a lost message is logged once and reported as False."""

    def __init__(self, notify_socket: str | None, watchdog_usec: int | None = None) -> None:
        self.notify_socket = notify_socket or None
        self.watchdog_usec = watchdog_usec
        self._sock: socket.socket | None = None
        self._failed = False
        self._ready_sent = False
        if self.notify_socket is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)

    @classmethod
    def from_env(cls, environ: Mapping[str, str] = os.environ, pid: int | None = None) -> SystemdNotifier:
        """From systemd's variables. The watchdog is ours only if $WATCHDOG_PID is unset or names us."""
        watchdog_usec = None
        raw = environ.get("WATCHDOG_USEC", "")
        owner = environ.get("WATCHDOG_PID", "")
        mine = not owner or owner == str(os.getpid() if pid is None else pid)
        if raw and mine:
            try:
                watchdog_usec = int(raw)
            except ValueError:
                log.warning("ignoring WATCHDOG_USEC=%r: not an integer", raw)
            if watchdog_usec is not None and watchdog_usec <= 0:
                watchdog_usec = None
        return cls(environ.get("NOTIFY_SOCKET"), watchdog_usec)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    @property
    def watchdog_interval(self) -> float | None:
        """WatchdogSec= in seconds, or None when systemd does not watch this process."""
        return None if self.watchdog_usec is None else self.watchdog_usec / 1e6

    def notify(self, *assignments: str) -> bool:
        """Send VAR=value assignments in one datagram. True if sent; False if disabled or the send failed."""
        if self._sock is None:
            return False
        try:
            # MSG_DONTWAIT: a full notify queue (a reader that stalled) must never stall the control loop
            self._sock.sendto("\n".join(assignments).encode("utf-8"), socket.MSG_DONTWAIT,
                              _address(self.notify_socket))
        except OSError as exc:
            if not self._failed:
                log.warning("systemd notify failed socket=%s error=%s (further failures not logged)",
                            self.notify_socket, exc)
            self._failed = True
            return False
        return True

    def ready(self, status: str | None = None) -> bool:
        """READY=1, once per process: startup is over only once (later calls send nothing, return False)."""
        if self._ready_sent:
            return False
        self._ready_sent = self.notify("READY=1", *(() if status is None else (_status(status),)))
        return self._ready_sent

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def status(self, text: str) -> bool:
        return self.notify(_status(text))

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SystemdNotifier:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _status(text: str) -> str:
    # A newline would end the assignment and start another one: STATUS is one line.
    return "STATUS=" + " ".join(str(text).split())


class WatchdogGate:
    """Decides, once per control cycle, whether this cycle may ping the watchdog.

    The ping proves the control loop runs with fresh inputs, not merely that the process lives: an unhealthy
    cycle (stale scan or wheel state, dead motor bus) never pings, so systemd restarts the service after
    WatchdogSec= of continuous ill health. Healthy cycles ping at most every `interval / 2` (sd_notify(3)
    recommends half the interval), so the daemon can call this at its full loop rate.
    """

    def __init__(self, interval: float | None) -> None:
        if interval is not None and not interval > 0:
            raise ValueError(f"watchdog interval must be positive, got {interval}")
        self.period = None if interval is None else interval / 2
        self._last: float | None = None

    def cycle(self, healthy: bool, now: float) -> bool:
        """True if WATCHDOG=1 should be sent now. `now`: any monotonic clock, in seconds."""
        if self.period is None or not healthy:
            return False
        if self._last is not None and now - self._last < self.period:
            return False
        self._last = now
        return True
