"""Malformed payloads on every key the processes subscribe to (reports, plan, command), over two loopback
peers: each one is dropped, counted against its source key and its reason, and logged once per reason; the
well-formed message sent after them still arrives."""

import dataclasses
import logging
import threading

import numpy as np
import pytest

from msgs import keys, wire
from msgs.geometry import Pose2D
from msgs.messages import (
    CommandKind,
    FleetCommand,
    FormationPlan,
    RobotMode,
    RobotReport,
    TargetEstimate,
    TargetStatus,
)
from msgs.ports import free_port
from msgs.zenoh_session import TypedSubscriber, ZenohSettings, open_session
from tests.loopback import wait_for

FLEET = "fuzz"
N_RANDOM = 150  # random payloads per source, besides the structured ones below






def report(robot_id: str) -> RobotReport:
    return RobotReport(robot_id, 5.0, Pose2D(1.0, 2.0, 0.1), 0.2, 0.0, RobotMode.FOLLOW_PLAN, None,
                       np.zeros((3, 2), np.float32))


def plan() -> FormationPlan:
    target = TargetEstimate(5.0, 3.0, 0.0, 0.1, 0.0, np.eye(4), TargetStatus.TRACKING)
    return FormationPlan(5.0, 3, "potential", target, ("r1", "r2"), np.array([[1.0, 1.0], [1.0, -1.0]]))


def command() -> FleetCommand:
    return FleetCommand(5.0, CommandKind.DESIGNATE_TARGET, "", 3.0, 0.0)


def malformed(valid: bytes, other_type: bytes, rng: np.random.Generator) -> list[bytes]:
    """Random bytes, every truncation step of a valid message, byte flips, a valid header with a random
    body, and a well-formed message of the wrong type."""
    out = [rng.bytes(int(rng.integers(0, 300))) for _ in range(N_RANDOM)]
    out += [valid[:cut] for cut in range(0, len(valid), max(1, len(valid) // 20))]
    for _ in range(30):
        flipped = bytearray(valid)
        flipped[int(rng.integers(0, wire.HEADER.size))] ^= 0xFF  # a header byte: always detectable
        out.append(bytes(flipped))
    body = rng.bytes(40)
    out.append(valid[:2] + valid[2:4] + len(body).to_bytes(4, "little") + body)
    out += [other_type, valid + b"\x00", b""]
    return out


class Inbox:
    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, key, message):
        with self.lock:
            self.items.append((key, message))

    def snapshot(self):
        with self.lock:
            return list(self.items)


def after_probes(inbox: Inbox) -> list:
    return [(k, m) for k, m in inbox.snapshot() if m.stamp != 1.0]


@pytest.fixture(scope="module")
def pair():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    a = open_session(ZenohSettings(listen=(endpoint,)))
    b = open_session(ZenohSettings(connect=(endpoint,)))
    try:
        assert wait_for(lambda: list(a.info.peers_zid()) and list(b.info.peers_zid())), "peers never linked"
        yield a, b
    finally:
        b.close()
        a.close()


CASES = {
    # subscription key, type, [(source key, its well-formed message, a message of another type)]
    "reports (coordinator)": (keys.all_reports(FLEET), RobotReport,
                              [(keys.report(FLEET, "r1"), report("r1"), command()),
                               (keys.report(FLEET, "r2"), report("r2"), plan())]),
    "plan (robots)": (keys.plan(FLEET), FormationPlan, [(keys.plan(FLEET), plan(), report("r1"))]),
    "command (robots, coordinator)": (keys.command(FLEET), FleetCommand,
                                      [(keys.command(FLEET), command(), plan())]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_malformed_payloads_are_dropped_counted_per_source_and_logged_once_per_reason(pair, caplog, case):
    a, b = pair
    key_expr, kind, sources = CASES[case]
    rng = np.random.default_rng(sorted(CASES).index(case))
    inbox = Inbox()
    sent = {}
    with caplog.at_level(logging.WARNING, logger="msgs.rejections"), \
            TypedSubscriber(a, key_expr, kind, inbox) as sub:
        # Subscriptions propagate asynchronously: wait until a well-formed probe (stamp 1) gets through.
        first_key, first_msg, _ = sources[0]
        probe = wire.encode(dataclasses.replace(first_msg, stamp=1.0))
        assert wait_for(lambda: (b.put(first_key, probe), len(inbox.snapshot()) > 0)[1])
        for source, message, other in sources:
            payloads = malformed(wire.encode(message), wire.encode(other), rng)
            sent[source] = len(payloads)
            for payload in payloads:
                b.put(source, payload)
            b.put(source, wire.encode(message))
        # Same link, same priority: once every source's good message is in, every bad one was processed.
        assert wait_for(lambda: len(after_probes(inbox)) >= len(sources) and sub.malformed == sent)
        delivered = after_probes(inbox)
    assert sorted(k for k, _ in delivered) == sorted(sent)
    assert all(type(m) is kind for _, m in delivered)
    # One line per reason whatever the sources (the test takes far less than the 10 s log period).
    reasons = [r.getMessage().split()[2].removeprefix("reason=") for r in caplog.records
               if "message rejected" in r.getMessage()]
    assert reasons and len(reasons) == len(set(reasons)), reasons
    assert set(sub.rejections.snapshot()["by_reason"]) == set(reasons)
    assert sum(sent.values()) >= N_RANDOM * len(sources)
