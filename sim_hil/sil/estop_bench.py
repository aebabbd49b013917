"""`follow-sim bench-estop --tries 20`: how fast an operator stops the fleet, measured on the
emulated motor controllers of a process-level SIL fleet (sim_hil.sil.run), as the operator would do it.

    cli      t0, then `follow-fleet estop --connect <coordinator> --fleet sil` started as a user types it
             (sys.executable -m fleet.cli ...): Python start-up, imports, session, link, publish, the robots
    console  one `follow-fleet console` running on a pseudo-terminal; t0, then the key `e` written into it

The figure of a try is the time from t0 until every emulated motor controller's Set_Input_Vel commands are
zero from then on (held for HOLD s; the `zero_after` rule of tests/sil/test_fleet_processes.py). Before each
try every robot drives (a nonzero command within the last DRIVING s; the bench waits for it up to
DRIVE_WAIT s and counts the tries where some robot stood still, as it stops at once). After it the fleet is
released (cli: from the harness's own session; console: `r` then `y`) and driven again.

Progress goes to stderr; the last stdout line is JSON:
    {"cli_estop_s": {"n", "p50", "p95", "max", "failed"}, "console_estop_s": {...}, "robots": 3,
     "cli_sent_after_s": {...} (the command's own start -> publish, from its output),
     "cli_relayed_after_s": {...} (t0 -> the harness hears the coordinator's relayed copy), "load_avg": [...],
     "standing_at_estop": {"cli": int, "console": int}, ...}
Statistics are over the tries that reached zero; `failed` counts the others (no zero within TRY_TIMEOUT s).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from msgs import keys
from msgs.messages import CommandKind, FleetCommand
from msgs.zenoh_session import TypedPublisher, TypedSubscriber
from sim_hil.sil.run import FLEET, SilConfig, SilRun

HOLD = 0.5  # s: the commands must stay zero this long after the zero point for a try to count
TRY_TIMEOUT = 10.0  # s: a try that has not reached zero by then failed
DRIVING = 0.3  # s: a robot drives when it got a nonzero command this recently
DRIVE_WAIT = 10.0  # s: the longest wait for every robot to drive before a try
ROOT = Path(__file__).resolve().parents[2]
SENT_AFTER = re.compile(r"sent after ([0-9.]+) s")


def zero_after(commands: Sequence[Any], t0: float) -> float | None:
    """Seconds from t0 until every node's commands are zero from then on; None if some node's are not."""
    latest = 0.0
    for node in {c.node_id for c in commands}:
        mine = [c for c in commands if c.node_id == node and c.t >= t0]
        nonzero = [k for k, c in enumerate(mine) if c.turns_per_s != 0.0]
        first_zero = (nonzero[-1] + 1) if nonzero else 0
        if first_zero >= len(mine):
            return None
        latest = max(latest, mine[first_zero].t - t0)
    return latest


def stats(values: Sequence[float], failed: int = 0) -> dict[str, Any]:
    if not values:
        return {"n": 0, "p50": None, "p95": None, "max": None, "failed": failed}
    v = np.asarray(values, dtype=float)
    return {"n": len(values), "p50": round(float(np.percentile(v, 50)), 4),
            "p95": round(float(np.percentile(v, 95)), 4), "max": round(float(v.max()), 4), "failed": failed}


class Bench:
    """The measurements on a started SilRun."""

    def __init__(self, sil: SilRun, progress: Callable[[str], None]) -> None:
        self.sil = sil
        self.progress = progress
        self._release = TypedPublisher(sil.session, keys.command(FLEET), urgent=True)
        # The harness is linked to the coordinator, not to the CLI: it hears the coordinator's relayed copy.
        self._lock = threading.Lock()
        self._estops: list[float] = []  # monotonic arrivals
        self._tap = TypedSubscriber(sil.session, keys.command(FLEET), FleetCommand, self._on_command)

    def _on_command(self, _key: str, command: FleetCommand) -> None:
        if command.kind is CommandKind.ESTOP:
            with self._lock:
                self._estops.append(time.monotonic())

    def relayed_after(self, t0: float) -> float | None:
        """s from t0 until the harness heard an e-stop relayed by the coordinator; None if it did not."""
        with self._lock:
            return next((t - t0 for t in self._estops if t >= t0), None)

    def driving(self) -> list[bool]:
        since = time.monotonic() - DRIVING
        return [any(c.turns_per_s != 0.0 for c in rig.pair.commands_since(since)) for rig in self.sil.rigs]

    def wait_driving(self) -> bool:
        deadline = time.monotonic() + DRIVE_WAIT
        while time.monotonic() < deadline:
            if all(self.driving()):
                return True
            time.sleep(0.05)
        return all(self.driving())

    def zero_time(self, t0: float) -> float | None:
        """Wait until every robot's commands have been zero for HOLD s since some point after t0; that
        point - t0. None after TRY_TIMEOUT s (with what each robot's bus saw last, in the progress)."""
        while time.monotonic() < t0 + TRY_TIMEOUT:
            time.sleep(0.05)
            lat = [zero_after(rig.pair.commands_since(t0), t0) for rig in self.sil.rigs]
            if all(x is not None for x in lat) and time.monotonic() - (t0 + max(lat)) >= HOLD:
                return max(lat)
        for rid, rig, x in zip(self.sil.ids, self.sil.rigs, lat, strict=True):
            if x is None:
                last = [(round(c.t - t0, 3), c.node_id, round(c.turns_per_s, 3))
                        for c in rig.pair.commands_since(t0)[-4:]]
                self.progress(f"  {rid} never held zero; last commands (s after t0, node, turns/s) {last}")
        return None

    def release(self) -> None:
        self._release.publish(FleetCommand(time.time(), CommandKind.RELEASE))

    def cli_try(self) -> tuple[float | None, float | None, float | None, bool, str]:
        """(zero after, the command's own sent-after, relayed after, every robot drove at t0, what it
        printed)."""
        drove = self.wait_driving()
        argv = [sys.executable, "-m", "fleet.cli", "estop", "--connect", self.sil.coordinator_endpoint,
                "--fleet", FLEET]
        t0 = time.monotonic()
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        latency = self.zero_time(t0)
        out, _ = proc.communicate(timeout=30)
        said = out.strip().splitlines()[-1] if out.strip() else ""
        sent = SENT_AFTER.search(out)
        if proc.returncode != 0:
            said = f"rc={proc.returncode} {said}"
        self.release()
        return latency, float(sent.group(1)) if sent else None, self.relayed_after(t0), drove, said

    def close(self) -> None:
        self._tap.close()
        self._release.close()


class ConsoleOnPty:
    """`follow-fleet console` on a pseudo-terminal of 100 x 40, its screen drained all along."""

    def __init__(self, endpoint: str) -> None:
        import fcntl
        import struct
        import termios

        self.master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 100, 0, 0))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fleet.cli", "console", "--connect", endpoint, "--fleet", FLEET],
            stdin=slave, stdout=slave, stderr=slave, cwd=ROOT, start_new_session=True)
        os.close(slave)
        self._tail = ""
        self._lock = threading.Lock()
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            with self._lock:
                self._tail = (self._tail + data.decode("utf-8", errors="replace"))[-20000:]

    def ready(self, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if "commands: ready" in self._tail:
                    return True
            time.sleep(0.05)
        return False

    def press(self, key: bytes) -> float:
        t = time.monotonic()
        os.write(self.master, key)
        return t

    def close(self) -> None:
        if self.proc.poll() is None:
            self.press(b"q")
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        os.close(self.master)


def measure(tries: int, cfg: SilConfig, progress: Callable[[str], None]) -> dict[str, Any]:
    load_start = os.getloadavg()[0]
    with SilRun(cfg) as sil:
        sil.begin()
        bench = Bench(sil, progress)
        progress(f"fleet up: {len(sil.ids)} robots, run folder {sil.run_dir}")
        cli, sent, relayed, cli_failed, cli_standing = [], [], [], 0, 0
        for i in range(tries):
            time.sleep(random.uniform(0.0, 0.5))  # no phase lock with the robots' control cycles
            latency, sent_after, relayed_after, drove, said = bench.cli_try()
            if relayed_after is not None:
                relayed.append(relayed_after)
            cli_standing += not drove
            if latency is None:
                cli_failed += 1
            else:
                cli.append(latency)
            if sent_after is not None:
                sent.append(sent_after)
            progress(f"cli try {i + 1}/{tries}: zero after "
                     f"{'-' if latency is None else f'{latency:.3f} s'}, relayed copy heard after "
                     f"{'-' if relayed_after is None else f'{relayed_after:.3f} s'}; said: {said}")
        console, console_failed, console_standing = [], 0, 0
        term = ConsoleOnPty(sil.coordinator_endpoint)
        try:
            if not term.ready():
                raise RuntimeError("the console never showed 'commands: ready'")
            for i in range(tries):
                time.sleep(random.uniform(0.0, 0.5))
                drove = bench.wait_driving()
                console_standing += not drove
                t0 = term.press(b"e")
                latency = bench.zero_time(t0)
                if latency is None:
                    console_failed += 1
                else:
                    console.append(latency)
                term.press(b"r")
                time.sleep(0.1)
                term.press(b"y")
                progress(f"console try {i + 1}/{tries}: zero after "
                         f"{'-' if latency is None else f'{latency:.3f} s'}")
        finally:
            term.close()
            bench.close()
        stalls = sil.harness_stalls()
        robots = len(sil.ids)
        planner = "policy" if sil.model else "dwa"
    return {
        "cli_estop_s": stats(cli, cli_failed),
        "console_estop_s": stats(console, console_failed),
        "robots": robots,
        "cli_sent_after_s": stats(sent),
        "cli_relayed_after_s": stats(relayed),
        "standing_at_estop": {"cli": cli_standing, "console": console_standing},
        "tries": tries,
        "planner": planner,
        "load_avg": [round(load_start, 2), round(os.getloadavg()[0], 2)],
        "cpus": os.cpu_count(),
        "harness_gc_longest_pause_s": stalls["gc_longest_pause_s"],
    }


def run(args: argparse.Namespace) -> int:
    cfg = SilConfig(scenario=args.scenario, robots=args.robots, seed=args.seed, out=Path(args.out),
                    model=args.model, record_mcap=False)

    def progress(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    result = measure(args.tries, cfg, progress)
    for name in ("cli_estop_s", "console_estop_s"):
        s = result[name]
        progress(f"{name}: n={s['n']} p50={s['p50']} p95={s['p95']} max={s['max']} failed={s['failed']}")
    print(json.dumps(result, allow_nan=False))
    ok = all(result[n]["failed"] == 0 and result[n]["n"] > 0 for n in ("cli_estop_s", "console_estop_s"))
    return 0 if ok else 1
