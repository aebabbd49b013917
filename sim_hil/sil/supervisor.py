"""Child processes of the SIL, each in its own process group, none left behind.

Every child starts in a new session (its own process group), so a stop reaches whatever it spawned too.
`stop()` sends SIGTERM to each group, waits, then SIGKILLs what is left; `close()` does that for every child
and is called from `finally`, `atexit` and the SIGTERM/SIGINT handlers of the `follow-sim run` process. A
harness that dies without any of these (SIGKILL, a killed pytest) leaves no process either: every child gets
this process's pid in the environment and stops once it is re-parented (`msgs.parent_watch`).
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from msgs.parent_watch import PARENT_PID_ENV

log = logging.getLogger(__name__)


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen
    started: float = field(default_factory=time.monotonic)
    stop_s: float | None = None  # how long it took to exit after SIGTERM
    returncode: int | None = None
    killed: bool = False  # needed SIGKILL

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None


class Supervisor:
    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.children: dict[str, Child] = {}
        atexit.register(self.close)

    def spawn(self, name: str, argv: list[str], env: dict[str, str] | None = None) -> Child:
        log_path = self.run_dir / f"{name}.log"
        out = log_path.open("ab")  # a restarted process (same name) continues its log
        # the child stops by itself if this process dies without stopping it (msgs.parent_watch)
        full_env = {**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1", PARENT_PID_ENV: str(os.getpid())}
        full_env.pop("NOTIFY_SOCKET", None)  # the children are not this process's service
        proc = subprocess.Popen(
            argv,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=full_env,
            cwd=self.run_dir,
        )
        out.close()
        child = Child(name, argv, log_path, proc)
        self.children[name] = child
        log.info("sil event=spawn name=%s pid=%d argv=%s", name, proc.pid, " ".join(argv))
        return child

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send `sig` to the child's process group (SIGKILL: a robot that loses power)."""
        child = self.children[name]
        if child.alive:
            os.killpg(child.proc.pid, sig)

    def stop(self, name: str, timeout: float = 5.0) -> Child:
        """SIGTERM, wait up to `timeout`, then SIGKILL. Records how long it took and the exit code."""
        child = self.children[name]
        if child.alive:
            t0 = time.monotonic()
            try:
                os.killpg(child.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                child.proc.wait(timeout=timeout)
                child.stop_s = time.monotonic() - t0
            except subprocess.TimeoutExpired:
                child.killed = True
                os.killpg(child.proc.pid, signal.SIGKILL)
                child.proc.wait(timeout=5.0)
        child.returncode = child.proc.returncode
        self._reap_group(child)
        return child

    @staticmethod
    def _reap_group(child: Child) -> None:
        """Anything the child left in its group (it should leave nothing) is killed."""
        try:
            os.killpg(child.proc.pid, signal.SIGKILL)
            log.warning("sil event=leftover_group name=%s pgid=%d", child.name, child.proc.pid)
        except (ProcessLookupError, PermissionError):
            pass

    def close(self) -> None:
        for name in list(self.children):
            self.stop(name)
        atexit.unregister(self.close)

    def tail(self, name: str, lines: int = 20) -> str:
        try:
            text = self.children[name].log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def state(self, name: str, lines: int = 10) -> dict[str, Any]:
        """Plain data for a report: whether the child runs, its exit code (None while it runs) and the last
        `lines` lines of its log. A name never spawned reads as not running, with no log."""
        child = self.children.get(name)
        if child is None:
            return {"running": False, "returncode": None, "log_tail": []}
        returncode = child.proc.poll()
        tail = self.tail(name, lines).splitlines()
        return {"running": returncode is None, "returncode": returncode, "log_tail": tail}
