"""Two zenoh peers on 127.0.0.1 (explicit endpoints, multicast off): typed messages, tokens and queries."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from msgs import keys, wire
from msgs.errors import ConfigError
from msgs.geometry import Pose2D
from msgs.messages import CommandKind, FleetCommand, RobotMode, RobotReport
from msgs.ports import free_port
from msgs.zenoh_session import (
    QueryError,
    RobotPresence,
    TypedPublisher,
    TypedSubscriber,
    ZenohSettings,
    declare_alive,
    open_session,
    query_json,
    serve_json,
    zenoh_config,
)
from tests.loopback import WAIT, wait_for

FLEET = "test"






@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def pair(endpoint):
    """(listener, connector): two peer sessions joined over loopback TCP."""
    a = open_session(ZenohSettings(listen=(endpoint,)))
    b = open_session(ZenohSettings(connect=(endpoint,)))
    try:
        connected = wait_for(lambda: list(a.info.peers_zid()) and list(b.info.peers_zid()))
        assert connected, "peers never connected"
        yield a, b
    finally:
        b.close()
        a.close()


def report(robot_id: str = "r1", stamp: float = 12.5) -> RobotReport:
    points = np.array([[1.0, 2.0], [3.0, -4.5]], dtype=np.float32)
    return RobotReport(robot_id, stamp, Pose2D(1.0, -2.0, 0.3), 0.4, -0.1, RobotMode.FOLLOW_PLAN, None,
                       points, faults=("lidar_slow",))


class Inbox:
    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, key, message):
        with self.lock:
            self.items.append((key, message))

    def __len__(self):
        with self.lock:
            return len(self.items)


def test_settings_default_to_peer_without_multicast_and_a_lease_of_at_most_two_seconds():
    s = ZenohSettings()
    cfg = zenoh_config(s)
    assert s.mode == "peer" and not s.multicast_scouting
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert int(cfg.get_json("transport/link/tx/lease")) <= 2000
    # No listener unless asked: zenoh's own default would bind every interface.
    assert cfg.get_json("listen/endpoints") == "[]"


def test_settings_reject_bad_endpoints_and_a_client_without_a_router():
    with pytest.raises(ConfigError, match="zenoh.connect"):
        ZenohSettings(connect=("127.0.0.1:7447",))
    with pytest.raises(ConfigError, match="zenoh.connect"):
        ZenohSettings(mode="client")
    with pytest.raises(ConfigError, match="zenoh.listen"):
        ZenohSettings(mode="client", connect=("tcp/127.0.0.1:7447",), listen=("tcp/127.0.0.1:7448",))


def test_config_file_is_the_base_and_the_settings_win(tmp_path, endpoint):
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:1"] }, '
                    'scouting: { multicast: { enabled: true } }, metadata: { name: "robot-r1" } }')
    cfg = zenoh_config(ZenohSettings(config_file=str(path), listen=(endpoint,)))
    assert cfg.get_json("mode") == '"peer"'
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert "tcp/127.0.0.1:1" in cfg.get_json("connect/endpoints")  # kept: no connect list in the settings
    assert endpoint in cfg.get_json("listen/endpoints")
    assert "robot-r1" in cfg.get_json("metadata")


def test_a_report_round_trips_between_two_peers(pair):
    a, b = pair
    inbox = Inbox()
    with TypedSubscriber(a, keys.all_reports(FLEET), RobotReport, inbox) as sub, \
            TypedPublisher(b, keys.report(FLEET, "r1")) as pub:
        sent = report()
        assert wait_for(lambda: (pub.publish(sent), len(inbox) > 0)[1])
        key, got = inbox.items[0]
        assert key == keys.report(FLEET, "r1")
        assert wire.encode(got) == wire.encode(sent)
        assert got.faults == ("lidar_slow",) and got.mode is RobotMode.FOLLOW_PLAN
        assert sub.malformed == {}


def test_malformed_payloads_are_counted_per_source_and_dropped(pair, caplog):
    a, b = pair
    inbox = Inbox()
    bad_key, good_key = keys.report(FLEET, "bad"), keys.report(FLEET, "good")
    with TypedSubscriber(a, keys.all_reports(FLEET), RobotReport, inbox) as sub:
        assert wait_for(lambda: (b.put(good_key, wire.encode(report("good"))), len(inbox) > 0)[1])
        for payload in (b"garbage", wire.encode(report())[:-3],
                        wire.encode(FleetCommand(1.0, CommandKind.ESTOP))):  # junk, truncated, wrong type
            b.put(bad_key, payload)
        b.put(good_key, wire.encode(report("good", stamp=99.0)))
        assert wait_for(lambda: sub.malformed.get(bad_key) == 3
                        and any(m.stamp == 99.0 for _, m in inbox.items))
    assert all(k == good_key for k, _ in inbox.items)
    assert good_key not in sub.malformed
    logged = [r for r in caplog.records if "malformed" in r.getMessage() and bad_key in r.getMessage()]
    assert len(logged) == 1  # once per source, not once per payload


def test_a_failing_handler_does_not_stop_delivery(pair):
    a, b = pair
    calls = []

    def handler(key, message):
        calls.append(message.stamp)
        raise RuntimeError("handler bug")

    with TypedSubscriber(a, keys.all_reports(FLEET), RobotReport, handler) as sub:
        assert wait_for(lambda: (b.put(keys.report(FLEET, "r1"), wire.encode(report(stamp=1.0))), calls)[1])
        b.put(keys.report(FLEET, "r1"), wire.encode(report(stamp=2.0)))
        assert wait_for(lambda: 2.0 in calls)
        assert sub.received >= 2


def test_a_token_appears_for_late_subscribers_and_goes_when_its_session_closes(endpoint):
    coordinator = open_session(ZenohSettings(listen=(endpoint,)))
    robot = open_session(ZenohSettings(connect=(endpoint,)))
    try:
        token = declare_alive(robot, keys.robot_alive(FLEET, "r7"))
        assert wait_for(lambda: list(coordinator.info.peers_zid()))
        joins, leaves = [], []
        # Declared after the token: history=True must still report it.
        with RobotPresence(coordinator, FLEET, on_join=joins.append, on_leave=leaves.append) as presence:
            assert wait_for(lambda: joins == ["r7"])
            assert presence.alive() == {"r7"}
            robot.close()
            assert wait_for(lambda: leaves == ["r7"])
            assert presence.alive() == frozenset()
            token.undeclare()  # after the close: a no-op, and the token was held until then
    finally:
        robot.close()
        coordinator.close()


ROBOT_PROCESS = textwrap.dedent("""
    import sys, time
    from msgs import keys
    from msgs.zenoh_session import ZenohSettings, declare_alive, open_session
    session = open_session(ZenohSettings(connect=(sys.argv[1],)))
    token = declare_alive(session, keys.robot_alive(sys.argv[2], "frozen"))
    print("up", flush=True)
    time.sleep(60)
""")


def test_a_frozen_peer_is_declared_dead_within_two_seconds(endpoint):
    """SIGSTOP keeps the TCP link open but silences keep-alives: only the lease can notice. zenoh's default
    lease (10 s) would fail this; the 1 s lease of ZenohSettings passes with margin."""
    coordinator = open_session(ZenohSettings(listen=(endpoint,)))
    child = subprocess.Popen([sys.executable, "-c", ROBOT_PROCESS, endpoint, FLEET], stdout=subprocess.PIPE,
                             text=True, cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
    left = threading.Event()
    try:
        with RobotPresence(coordinator, FLEET, on_leave=lambda _id: left.set()) as presence:
            assert child.stdout.readline().strip() == "up"
            assert wait_for(lambda: presence.alive() == {"frozen"})
            child.send_signal(signal.SIGSTOP)
            stopped_at = time.monotonic()
            assert left.wait(WAIT), "the frozen peer was never declared dead"
            assert time.monotonic() - stopped_at <= 2.0
    finally:
        child.kill()
        child.wait()
        coordinator.close()


def test_a_query_gets_the_json_snapshot(pair):
    a, b = pair
    state = {"robots": ["r1", "r2"], "seq": 3}
    key = keys.coordinator_status(FLEET)
    queryable = serve_json(a, key, lambda: dict(state))
    try:
        got = None

        def ask():
            nonlocal got
            try:
                got = query_json(b, key, timeout=0.5)
            except QueryError:
                return False
            return True

        assert wait_for(ask)
        assert got == state
    finally:
        queryable.undeclare()


def test_a_failing_snapshot_answers_an_error_and_silence_times_out(pair):
    a, b = pair
    key = keys.coordinator_status(FLEET)
    with pytest.raises(QueryError, match="no answer"):
        query_json(b, key, timeout=0.2)

    def broken():
        raise KeyError("robots")

    queryable = serve_json(a, key, broken)
    try:
        def error_reply():
            try:
                query_json(b, key, timeout=0.5)
            except QueryError as exc:
                return "KeyError" in str(exc)
            return False

        assert wait_for(error_reply)
    finally:
        queryable.undeclare()
