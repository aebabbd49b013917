"""`follow-fleet console` driven through a pseudo-terminal, as an operator types: e e-stops at once, r
releases only after y, the live status shows, and the terminal is as it was after q or Ctrl-C.

The key-to-wire figure is printed, not asserted: run with -s to see it (the bench measures key to zero).
"""

import fcntl
import os
import re
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fleet.console import screen_in_place
from fleet.status_schema import status_snapshot
from msgs import keys
from msgs.geometry import Pose2D
from msgs.messages import CommandKind, FleetCommand, RobotMode, RobotReport
from msgs.zenoh_session import TypedSubscriber, ZenohSettings, open_session, serve_json
from tests.loopback import free_endpoint, wait_for

FLEET = "console"
ROOT = Path(__file__).resolve().parents[2]
QUIET = 0.7  # s: long enough for a command that was sent to have arrived
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
# The console as a user starts it in a terminal: the pty is its controlling terminal, so Ctrl-C is SIGINT.
IN_TERMINAL = ("import fcntl, os, sys, termios; fcntl.ioctl(0, termios.TIOCSCTTY, 0); "
               "os.execv(sys.executable, [sys.executable, '-m', 'fleet.cli', *sys.argv[1:]])")


class Inbox:
    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, _key, message):
        with self.lock:
            self.items.append((time.monotonic(), message))

    def kinds(self):
        with self.lock:
            return [m.kind for _, m in self.items]

    def first(self, kind):
        with self.lock:
            return next((t for t, m in self.items if m.kind is kind), None)


class Terminal:
    """The console in a child process on a pty 100 x 40; what it draws is read all along (a full pty would
    block its writes)."""

    def __init__(self, endpoint: str) -> None:
        self.master, self.slave = os.openpty()
        fcntl.ioctl(self.slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 100, 0, 0))
        self.initial = termios.tcgetattr(self.slave)
        self._out = bytearray()
        self._lock = threading.Lock()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", IN_TERMINAL, "console", "--connect", endpoint, "--fleet", FLEET,
             "--interval", "0.2"],
            stdin=self.slave, stdout=self.slave, stderr=self.slave, cwd=ROOT, start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            with self._lock:
                self._out += data

    def text(self) -> str:
        with self._lock:
            return ANSI.sub("", self._out.decode("utf-8", errors="replace"))

    def mark(self) -> int:
        return len(self.text())

    def shows(self, needle: str, since: int = 0) -> bool:
        return needle in self.text()[since:]

    def press(self, key: bytes) -> float:
        t = time.monotonic()
        os.write(self.master, key)
        return t

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        os.close(self.slave)
        os.close(self.master)


@pytest.fixture
def coordinator():
    """A listening session that records the fleet commands and answers the status with one robot."""
    endpoint = free_endpoint()
    session = open_session(ZenohSettings(listen=(endpoint,)))
    inbox = Inbox()
    sub = TypedSubscriber(session, keys.command(FLEET), FleetCommand, inbox)

    def status():
        now = time.time()
        report = RobotReport("r1", now - 0.05, Pose2D(1.0, 2.0, 0.0), 0.2, 0.0, RobotMode.FOLLOW_PLAN, None,
                             np.zeros((0, 2), np.float32))
        return status_snapshot(FLEET, now, "potential", {"r1"}, {"r1": report}, None, None)

    queryable = serve_json(session, keys.coordinator_status(FLEET), status)
    yield endpoint, inbox
    queryable.undeclare()
    sub.close()
    session.close()


@pytest.fixture
def terminal(coordinator):
    endpoint, _ = coordinator
    term = Terminal(endpoint)
    yield term
    term.close()


def test_e_stops_at_once_and_r_releases_only_after_y(coordinator, terminal):
    _endpoint, inbox = coordinator
    assert wait_for(lambda: terminal.shows("commands: ready") and terminal.shows("FOLLOW_PLAN")), \
        terminal.text()[-2000:]

    pressed = terminal.press(b"e")
    assert wait_for(lambda: inbox.first(CommandKind.ESTOP) is not None)
    print(f"\nconsole: key e -> ESTOP on the wire {(inbox.first(CommandKind.ESTOP) - pressed) * 1e3:.1f} ms")
    assert wait_for(lambda: terminal.shows("ESTOP sent at"))

    mark = terminal.mark()
    terminal.press(b"r")
    assert wait_for(lambda: terminal.shows("RELEASE every robot? y = yes", mark))
    terminal.press(b"n")
    assert wait_for(lambda: terminal.shows("release cancelled", mark))
    time.sleep(QUIET)
    assert CommandKind.RELEASE not in inbox.kinds()

    mark = terminal.mark()
    terminal.press(b"r")
    assert wait_for(lambda: terminal.shows("RELEASE every robot?", mark))
    time.sleep(QUIET)
    assert CommandKind.RELEASE not in inbox.kinds()  # asking is not releasing
    terminal.press(b"y")
    assert wait_for(lambda: inbox.first(CommandKind.RELEASE) is not None)
    assert wait_for(lambda: terminal.shows("RELEASE sent at", mark))

    terminal.press(b"q")
    assert terminal.proc.wait(timeout=10) == 0
    assert termios.tcgetattr(terminal.slave) == terminal.initial


def test_ctrl_c_quits_and_gives_the_terminal_back_as_it_was(terminal):
    assert wait_for(lambda: terminal.shows("commands: ready")), terminal.text()[-2000:]
    assert not termios.tcgetattr(terminal.slave)[3] & termios.ICANON  # cbreak while it runs
    terminal.press(b"\x03")
    assert terminal.proc.wait(timeout=10) == 0
    attrs = termios.tcgetattr(terminal.slave)
    assert attrs == terminal.initial and attrs[3] & termios.ECHO and attrs[3] & termios.ICANON


def test_the_console_refuses_to_run_without_a_terminal():
    out = subprocess.run([sys.executable, "-m", "fleet.cli", "console", "--connect", free_endpoint(),
                          "--fleet", FLEET], stdin=subprocess.DEVNULL, capture_output=True, text=True,
                         cwd=ROOT, timeout=30)
    assert out.returncode == 2 and "needs a terminal" in out.stderr


def test_a_refresh_overwrites_the_screen_in_place_within_its_size():
    text = "\n".join(f"line {i} " + "x" * 150 for i in range(30))
    frame = screen_in_place(text, columns=80, rows=10)
    assert frame.startswith("\x1b[H") and frame.endswith("\x1b[J") and "\x1b[2J" not in frame
    lines = frame.removeprefix("\x1b[H").removesuffix("\x1b[J").split("\n")[:-1]
    assert len(lines) == 9 and lines[-1].startswith("... 22 more lines")
    assert all(line.endswith("\x1b[K") and len(line.removesuffix("\x1b[K")) <= 80 for line in lines)
