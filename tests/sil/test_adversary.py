"""A hostile peer on the fleet's plain-TCP network during a 3-robot crowd run.

For 10 s an extra zenoh peer, linked to the coordinator and to every robot, sends junk payloads on every key
and on wildcards, absurd but finite values, plans stamped an hour ahead and an hour behind, plans of a
foreign epoch and of the coordinator's own epoch with a forged sequence, and declares a ghost robot's token.
Then: no traceback in any log, no gap over 0.5 s between the coordinator's plans, every robot follows the
coordinator's epoch with a sequence the coordinator sent, the ghost never gets a goal, every rejection is
counted by reason in the status answers, and no process logs a reason more than once per 10 s.
"""

from __future__ import annotations

import dataclasses
import math
import re
import threading
import time
from collections import Counter

import numpy as np
import pytest

from msgs import keys, wire
from msgs.geometry import Pose2D
from msgs.messages import CommandKind, FleetCommand, FormationPlan, RobotMode, RobotReport
from msgs.zenoh_session import ZenohSettings, declare_alive, open_session, query_json
from sim_hil.sil.run import FLEET, SilConfig, SilRun

ATTACK_S = 10.0
GHOST = "ghost"
MAX_PLAN_GAP = 0.5  # s


def coordinator_status(sil: SilRun) -> dict:
    return query_json(sil.session, keys.coordinator_status(FLEET), timeout=1.0)


def payloads(rng: np.random.Generator, real: FormationPlan, report: RobotReport, now: float) -> list:
    """(key, bytes) of one round of the attack."""
    root = f"sf/{FLEET}"
    junk = [rng.bytes(int(rng.integers(0, 200))) for _ in range(3)]
    keys_ = [keys.plan(FLEET), keys.command(FLEET), keys.report(FLEET, "r0"), keys.report(FLEET, GHOST),
             f"{root}/robot/*/report", f"{root}/**", f"{root}/junk/{int(rng.integers(1e9))}"]
    out = [(k, j) for k in keys_ for j in junk]
    foreign = int(rng.integers(0, 2**63))
    plans = [
        dataclasses.replace(real, stamp=now + 3600.0, seq=real.seq + 1),  # the clock an hour ahead
        dataclasses.replace(real, stamp=now - 3600.0, seq=real.seq + 1),  # an hour behind
        dataclasses.replace(real, stamp=now, seq=1, epoch=foreign),  # another coordinator, fresh
        dataclasses.replace(real, stamp=now, seq=2**32 - 1),  # the real epoch, a forged sequence
        dataclasses.replace(real, stamp=now, goals=np.full_like(real.goals, 1e300)),  # absurd goals
    ]
    out += [(keys.plan(FLEET), wire.encode(p)) for p in plans]
    out.append((keys.report(FLEET, "r0"), wire.encode(plans[0])))  # a plan where a report belongs
    absurd = [dataclasses.replace(report, pose=Pose2D(1e300, -1e300, 0.0)),
              dataclasses.replace(report, stamp=-1.79e308),
              dataclasses.replace(report, stamp=now + 3600.0),
              dataclasses.replace(report, robot_id=GHOST, v=1e9)]
    out += [(keys.report(FLEET, r.robot_id), wire.encode(r)) for r in absurd]
    commands = [FleetCommand(now, CommandKind.DESIGNATE_TARGET, "", 1e300, 0.0),
                FleetCommand(now + 3600.0, CommandKind.RELEASE)]
    out += [(keys.command(FLEET), wire.encode(c)) for c in commands]
    return out


class Adversary:
    def __init__(self, sil: SilRun, epoch: str) -> None:
        endpoints = (sil.coordinator_endpoint, *sil.robot_endpoints.values())
        self.session = open_session(ZenohSettings(connect=endpoints))
        self.sil = sil
        self.epoch = epoch
        self.sent = Counter()
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self.ghost = declare_alive(self.session, keys.robot_alive(FLEET, GHOST))
        self._thread.start()

    def _run(self) -> None:
        rng = np.random.default_rng(21)
        while not self._stop.wait(0.1):
            recent = self.sil.tap.plans_since(time.monotonic() - 2.0)
            real = [p for _, p in recent if f"{p.epoch:016x}" == self.epoch]
            report = self.sil.tap.report("r0")
            if not real or report is None:
                continue
            plan = real[-1]
            for key, payload in payloads(rng, plan, report, time.time()):
                try:
                    self.session.put(key, payload)
                    self.sent[key.rsplit("/", 1)[-1]] += 1
                except Exception as exc:  # a put zenoh refuses (a wildcard it will not publish on)
                    self.errors.append(f"{key}: {exc}")

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self.ghost.undeclare()
        self.session.close()


def rejection_lines(log: str) -> Counter:
    return Counter(re.findall(r"message rejected reason=(\S+)", log))


@pytest.mark.long
def test_a_hostile_peer_neither_steers_nor_stalls_the_fleet(tmp_path):
    cfg = SilConfig(scenario="crowd", robots=3, out=tmp_path, record_mcap=False, model="")
    with SilRun(cfg) as sil:
        sil.begin()
        sil.run_for(2.0)
        epoch = coordinator_status(sil)["epoch"]
        adversary = Adversary(sil, epoch)
        t0 = time.monotonic()
        adversary.start()
        robot_views: list[tuple[str, dict]] = []
        try:
            while time.monotonic() - t0 < ATTACK_S:
                for rid in sil.ids:
                    st = sil.status(rid, timeout=0.5)
                    if st is not None:
                        robot_views.append((rid, st))
                time.sleep(0.3)
        finally:
            adversary.stop()
        t1 = time.monotonic()
        coordinator = coordinator_status(sil)
        robots = {rid: sil.status(rid) for rid in sil.ids}
        plans = [(t, p) for t, p in sil.tap.plans_since(t0 - 1.0) if f"{p.epoch:016x}" == epoch]
        processes = sil.stop_processes()
        logs = {name: sil.supervisor.tail(name, lines=100_000) for name in processes}

    assert sum(adversary.sent.values()) > 1000, adversary.sent
    # the coordinator planned all along, for the real robots only
    arrivals = [t for t, _ in plans if t0 <= t <= t1]
    gaps = np.diff([t0, *arrivals, t1])
    print(f"\nsent {sum(adversary.sent.values())} messages; largest plan gap {gaps.max():.3f} s; "
          f"coordinator rejected {coordinator['rejected']['by_reason']}; r0 rejected "
          f"{robots['r0']['rejected']['by_reason']}; put errors {len(adversary.errors)}")
    assert gaps.max() <= MAX_PLAN_GAP, f"plan gap {gaps.max():.2f} s"
    assert all(GHOST not in p.robot_ids for _, p in plans)
    seqs = {p.seq for _, p in plans}
    # the robots followed the coordinator's plans: its epoch and a sequence it sent
    assert robot_views and all(st.get("plan_epoch") == epoch for _, st in robot_views), robot_views[-3:]
    bad_seq = [(rid, st["plan_seq"]) for rid, st in robot_views if st["plan_seq"] not in seqs]
    assert not bad_seq, bad_seq[:5]
    for rid, st in robots.items():
        assert st is not None and st["mode"] not in (RobotMode.ESTOP.name, RobotMode.FAULT.name), st
        reasons = st["rejected"]["by_reason"]
        for reason in ("plan_future", "plan_stale", "plan_foreign_epoch", "plan_seq_jump", "malformed",
                       "out_of_range:goals", "command_future", "out_of_range:x"):
            assert reasons.get(reason, 0) > 0, (rid, reason, reasons)
    reasons = coordinator["rejected"]["by_reason"]
    for reason in ("malformed", "out_of_range:pose.x", "out_of_range:stamp", "stamp_future", "out_of_range:v",
                   "out_of_range:x", "wrong_type"):
        assert reasons.get(reason, 0) > 0, (reason, reasons)
    ghost_rows = [r for r in coordinator["robots"] if r["id"] == GHOST]
    assert all(r["goal"] is None for r in ghost_rows)
    # no traceback anywhere; each reason logged at most once per 10 s by each process
    allowed = math.ceil((t1 - t0) / 10.0) + 1
    for name, log in logs.items():
        assert "Traceback" not in log, f"{name}:\n{log[log.index('Traceback') - 500:][:3000]}"
        over = {r: n for r, n in rejection_lines(log).items() if n > allowed}
        assert not over, (name, over)
