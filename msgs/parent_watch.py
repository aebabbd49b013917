"""Stop with the harness that started this process.

The SIL starts every robot and the coordinator in a session of its own, so that a stop reaches what each one
spawned. When the harness itself dies without stopping them (SIGKILL, or pytest killed by a timeout: atexit
does not run), they used to live on and publish on the fleet's keys, and every later SIL run then failed
with "not ready within 60 s". A harness that sets PARENT_PID_ENV to its own pid makes the child watch for
it: once the child's parent is no longer that process (it was re-parented), the child sends itself SIGTERM
and stops exactly as when told to. Without the variable (a robot under systemd) nothing is watched.

Polling getppid() rather than prctl(PR_SET_PDEATHSIG): the death signal fires when the *thread* that spawned
the child exits, and the SIL spawns from helper threads too (faults that restart a process).
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time

log = logging.getLogger(__name__)

PARENT_PID_ENV = "SOCIALFOLLOW_PARENT_PID"


def watch_parent(period: float = 0.5) -> None:
    """If PARENT_PID_ENV names a pid, start a daemon thread that sends this process SIGTERM once its parent
    is another process."""
    value = os.environ.get(PARENT_PID_ENV, "")
    if not value:
        return
    try:
        parent = int(value)
    except ValueError:
        log.warning("event=parent_watch_off reason=bad_pid value=%r", value)
        return

    def loop() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        log.warning("event=parent_gone parent_pid=%d: stopping", parent)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=loop, name="parent-watch", daemon=True).start()
