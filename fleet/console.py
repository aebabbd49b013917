"""`follow-fleet console`: the operator's persistent screen. One zenoh session, kept open, so a key is a
command on the wire at once (no start-up, no link to wait for):

    e   e-stop every robot, at once, no question asked
    r   release every robot, after a "y" (any other key cancels)
    q   quit (so do Ctrl-C and Ctrl-D)

The coordinator's status is read on a thread of its own every `interval` s and the screen redrawn in place
(cursor home, every line rewritten and cleared to its end, the rest of the screen cleared), so a slow
coordinator never delays a key. The terminal is put in cbreak mode (keys arrive one by one, not echoed) and
restored on the way out, whatever the way out (q, Ctrl-C, SIGTERM, an exception).

After a command the message line counts the alive robots whose mode shows it; for COMMAND_SETTLE s an
e-stop is published again while some robot does not show it, and a robot that links to this session then
gets the command too (fleet.operator.CommandSender).
"""

from __future__ import annotations

import os
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable
from typing import Any, TextIO

import zenoh

from fleet.operator import CommandSender, StatusReader, shows
from fleet.status_schema import StatusError
from fleet.status_screen import clip, render_status
from msgs.messages import CommandKind, FleetCommand
from msgs.zenoh_session import QueryError

HOME, CLEAR_LINE, CLEAR_BELOW = "\x1b[H", "\x1b[K", "\x1b[J"
HIDE_CURSOR, SHOW_CURSOR = "\x1b[?25l", "\x1b[?25h"
COMMAND_SETTLE = 3.0  # s after a command during which it is published again (see the module docstring)
QUIT_KEYS = {"q", "Q", "\x03", "\x04"}  # q, Ctrl-C, Ctrl-D (as bytes, should the terminal pass them)


def screen_in_place(text: str, columns: int, rows: int) -> str:
    """`text` as one refresh of a terminal of `columns` x `rows`: drawn from the top-left corner over the
    previous one, each line cut to the width and the screen to the height, so nothing wraps or scrolls."""
    lines = text.splitlines()
    if len(lines) > rows - 1:
        hidden = len(lines) - max(0, rows - 2)
        lines = lines[:max(0, rows - 2)] + [f"... {hidden} more lines (a taller terminal shows them)"]
    return HOME + "".join(f"{clip(line, columns)}{CLEAR_LINE}\n" for line in lines) + CLEAR_BELOW


class CbreakTerminal:
    """The terminal on `fd` in cbreak mode (no line buffering, no echo; Ctrl-C still interrupts) while
    inside the `with`; its settings as they were afterwards."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._saved: list[Any] | None = None

    def __enter__(self) -> CbreakTerminal:
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd, termios.TCSANOW)
        return self

    def __exit__(self, *_exc: object) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None


class Console:
    """The screen and the keys, on an open `session`. `key(ch)` handles one key (False: quit); `screen()`
    is what to draw now. `clock` is UNIX time (command stamps)."""

    def __init__(self, session: zenoh.Session, fleet: str, interval: float = 0.5, timeout: float = 2.0,
                 clock: Callable[[], float] = time.time) -> None:
        self.fleet = fleet
        self.interval = interval
        self.timeout = timeout
        self._clock = clock
        self._lock = threading.Lock()
        self._status: dict[str, Any] | None = None
        self._status_error: str | None = "asking the coordinator..."
        self._status_at = 0.0  # monotonic
        self.redraw = threading.Event()
        self._stop = threading.Event()
        self._asking_release = False
        self._last: tuple[FleetCommand, float, bool] | None = None  # (command, monotonic sent at, sent)
        self._message: str | None = None  # shown instead of the last command's progress until the next one
        self.sender = CommandSender(session, fleet)
        self._reader = StatusReader(session, fleet)
        self._thread = threading.Thread(target=self._poll, name="console-status", daemon=True)
        self._thread.start()

    # the status thread

    def _poll(self) -> None:
        while not self._stop.is_set():
            began = time.monotonic()
            try:
                status, error = self._reader.read(self.timeout), None
            except (QueryError, StatusError) as exc:
                status, error = None, str(exc)
            with self._lock:
                self._status = status if status is not None else self._status
                self._status_error, self._status_at = error, time.monotonic()
            self._follow_up(status)
            self.redraw.set()
            self._stop.wait(max(0.0, self.interval - (time.monotonic() - began)))

    def _follow_up(self, status: dict[str, Any] | None) -> None:
        """Within COMMAND_SETTLE s of an e-stop, publish it again while an alive robot does not show it."""
        with self._lock:
            last = self._last
        if last is None or not last[2]:
            return
        command, sent_at, _ = last
        if time.monotonic() - sent_at > COMMAND_SETTLE:
            self.sender.settle()
            return
        if command.kind is CommandKind.ESTOP and status is not None and any(
                r["alive"] and not shows(command.kind, r["mode"]) for r in status["robots"]):
            self.sender.republish(command)  # not if a release has replaced it meanwhile

    # keys

    def key(self, ch: str) -> bool:
        """Handle one key; False when it means quit."""
        if self._asking_release:
            self._asking_release = False
            if ch in ("y", "Y"):
                self._send(CommandKind.RELEASE)
            else:
                self._note("release cancelled")
        elif ch in ("e", "E"):
            self._send(CommandKind.ESTOP)
        elif ch in ("r", "R"):
            self._asking_release = True
        elif ch in QUIT_KEYS:
            return False
        self.redraw.set()
        return True

    def _send(self, kind: CommandKind) -> None:
        command = FleetCommand(self._clock(), kind)
        sent = self.sender.send(command, wait=0.0)  # never wait: no link now means nobody to tell
        with self._lock:
            self._last = (command, time.monotonic(), sent)
            self._message = None

    def _note(self, text: str) -> None:
        with self._lock:
            self._message = text

    # the screen

    def _command_line(self, status: dict[str, Any] | None) -> str:
        if self._asking_release:
            return "RELEASE every robot? y = yes, any other key = no"
        with self._lock:
            last, message = self._last, self._message
        if message is not None or last is None:
            return message or ""
        command, sent_at, sent = last
        at = time.strftime("%H:%M:%S", time.localtime(command.stamp))
        if not sent:
            return f"{command.kind.name} NOT SENT at {at}: no subscriber linked (no coordinator, no robot)"
        text = f"{command.kind.name} sent at {at}"
        if status is None:
            return text
        alive = [r for r in status["robots"] if r["alive"]]
        showing = [r["id"] for r in alive if shows(command.kind, r["mode"])]
        waiting = [r["id"] for r in alive if not shows(command.kind, r["mode"])]
        text += f": shown by {len(showing)} of {len(alive)} alive robots"
        return text + (f"; not yet: {', '.join(waiting)}" if waiting else "")

    def screen(self) -> str:
        with self._lock:
            status, error, at = self._status, self._status_error, self._status_at
        linked = "ready" if self.sender.matched else "NOT DELIVERABLE (no subscriber linked)"
        lines = [f"follow-fleet console, fleet {self.fleet}   e: E-STOP all   r: release all   q: quit",
                 f"commands: {linked}", self._command_line(status), ""]
        if error is not None:
            lines.append(f"no status: {error}")
        if status is not None:
            if error is not None:
                lines.append(f"last status {time.monotonic() - at:.1f} s ago:")
            lines.append(render_status(status))
        return "\n".join(lines)

    def run(self, fd: int, out: TextIO) -> None:
        """Read keys from `fd` and draw on `out` until a quit key (or end of input)."""
        while True:
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                data = os.read(fd, 64)
                if not data:
                    return
                for ch in data.decode("utf-8", errors="ignore"):
                    if not self.key(ch):
                        return
            if self.redraw.is_set():
                self.redraw.clear()
                size = os.get_terminal_size(out.fileno()) if out.isatty() else os.terminal_size((100, 50))
                out.write(screen_in_place(self.screen(), size.columns, size.lines))
                out.flush()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.timeout + 1.0)
        self._reader.close()
        self.sender.close()

    def __enter__(self) -> Console:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def main(session: zenoh.Session, fleet: str, interval: float = 0.5, timeout: float = 2.0,
         stdin: TextIO | None = None, stdout: TextIO | None = None) -> int:
    """The `follow-fleet console` command on an open session; the exit status."""
    stdin = sys.stdin if stdin is None else stdin
    out = sys.stdout if stdout is None else stdout
    fd = stdin.fileno()
    if not os.isatty(fd):
        print("follow-fleet console: needs a terminal (stdin is not one); use status --watch and estop",
              file=sys.stderr)
        return 2

    def on_term(_signum: int, _frame: object) -> None:
        raise SystemExit(0)  # unwinds through the `with`s below: the terminal is restored

    previous = signal.signal(signal.SIGTERM, on_term)
    out.write(HIDE_CURSOR)
    try:
        with Console(session, fleet, interval, timeout) as console, CbreakTerminal(fd):
            console.redraw.set()
            try:
                console.run(fd, out)
            except KeyboardInterrupt:  # Ctrl-C quits, like q
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        out.write(SHOW_CURSOR + "\n")
        out.flush()
    return 0
