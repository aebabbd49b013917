"""msgs.parent_watch: a child told its parent's pid stops, through its own SIGTERM handler, once that parent
is gone; without the variable it lives on."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from msgs.parent_watch import PARENT_PID_ENV

ROOT = Path(__file__).resolve().parents[2]

# The child: a SIGTERM handler that leaves a mark, then the watch, then it waits to be stopped.
CHILD = textwrap.dedent("""
    import signal, sys, time
    from msgs.parent_watch import watch_parent
    def on_term(*_):
        open(sys.argv[1], "w").write("stopped by SIGTERM")
        sys.exit(0)
    signal.signal(signal.SIGTERM, on_term)
    watch_parent(period=0.05)
    open(sys.argv[1] + ".ready", "w").close()
    time.sleep(30)
""")

# The parent: starts the child in its own session (as the SIL does), prints its pid, and dies at once
# without stopping it.
PARENT = textwrap.dedent("""
    import os, subprocess, sys, time
    env = dict(os.environ)
    if sys.argv[2] == "watch":
        env[sys.argv[3]] = str(os.getpid())
    else:
        env.pop(sys.argv[3], None)
    argv = [sys.executable, "-c", sys.argv[4], sys.argv[1]]
    quiet = subprocess.DEVNULL  # the child must not hold the pipe the test reads the pid from
    child = subprocess.Popen(argv, env=env, start_new_session=True, stdout=quiet, stderr=quiet)
    while not os.path.exists(sys.argv[1] + ".ready"):
        time.sleep(0.01)
    print(child.pid, flush=True)
    os._exit(0)
""")


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except FileNotFoundError:
        return False
    return status != "Z"


def _orphan(tmp_path: Path, mode: str) -> tuple[int, Path]:
    mark = tmp_path / f"{mode}.mark"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", PARENT, str(mark), mode, PARENT_PID_ENV, CHILD],
                         capture_output=True, text=True, timeout=30, env=env, check=True)
    return int(out.stdout.strip()), mark


def test_a_child_whose_parent_died_stops_through_its_sigterm_handler(tmp_path):
    pid, mark = _orphan(tmp_path, "watch")
    deadline = time.monotonic() + 5.0
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not _alive(pid), "the orphan is still running"
    assert mark.read_text() == "stopped by SIGTERM"


def test_without_the_variable_nothing_is_watched(tmp_path):
    pid, mark = _orphan(tmp_path, "plain")
    try:
        time.sleep(0.5)
        assert _alive(pid) and not mark.exists()
    finally:
        os.kill(pid, signal.SIGKILL)
