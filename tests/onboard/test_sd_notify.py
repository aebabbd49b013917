"""The notify protocol against a real AF_UNIX datagram socket standing in for systemd."""

import socket

import pytest

from onboard.sd_notify import SystemdNotifier, WatchdogGate


class FakeSystemd:
    """Receives notify datagrams the way PID 1 does."""

    def __init__(self, address: str):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(address)
        self.sock.setblocking(False)

    def messages(self) -> list[list[str]]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(4096).decode().split("\n"))
            except BlockingIOError:
                return out

    def close(self):
        self.sock.close()


@pytest.fixture
def systemd(tmp_path):
    path = str(tmp_path / "notify")
    fake = FakeSystemd(path)
    yield path, fake
    fake.close()


def test_ready_is_sent_once_with_its_status(systemd):
    path, fake = systemd
    with SystemdNotifier.from_env({"NOTIFY_SOCKET": path}) as n:
        assert n.ready(status="devices up, session open")
        assert not n.ready()
        assert n.status("FOLLOW_PLAN\nINJECTED=1")
        assert n.stopping()
    msgs = fake.messages()
    assert msgs == [
        ["READY=1", "STATUS=devices up, session open"],
        ["STATUS=FOLLOW_PLAN INJECTED=1"],
        ["STOPPING=1"],
    ]


def test_abstract_namespace_socket_is_reached(tmp_path):
    name = f"socialfollow-test-{tmp_path.name}"
    fake = FakeSystemd("\0" + name)
    try:
        with SystemdNotifier.from_env({"NOTIFY_SOCKET": "@" + name}) as n:
            assert n.watchdog()
        assert fake.messages() == [["WATCHDOG=1"]]
    finally:
        fake.close()


def test_without_notify_socket_every_call_is_a_no_op():
    n = SystemdNotifier.from_env({})
    assert not n.enabled
    assert not n.ready() and not n.watchdog() and not n.status("x") and not n.stopping()
    assert n.watchdog_interval is None


def test_a_vanished_systemd_socket_is_reported_not_raised(tmp_path):
    with SystemdNotifier.from_env({"NOTIFY_SOCKET": str(tmp_path / "gone")}) as n:
        assert not n.watchdog()
        assert not n.status("still running")


def test_watchdog_interval_comes_from_watchdog_usec_for_this_pid_only():
    env = {"NOTIFY_SOCKET": "@x", "WATCHDOG_USEC": "2000000"}
    assert SystemdNotifier.from_env(env).watchdog_interval == 2.0
    assert SystemdNotifier.from_env({**env, "WATCHDOG_PID": "4242"}, pid=4242).watchdog_interval == 2.0
    assert SystemdNotifier.from_env({**env, "WATCHDOG_PID": "4242"}, pid=17).watchdog_interval is None
    assert SystemdNotifier.from_env({**env, "WATCHDOG_USEC": "soon"}).watchdog_interval is None


def test_watchdog_pings_only_while_the_scan_is_fresh_and_stop_once_it_goes_stale(systemd):
    """A 10 Hz loop with WatchdogSec=1: the lidar delivers until t=3 s, then goes silent."""
    path, fake = systemd
    interval, max_scan_age, scan_until = 1.0, 0.3, 3.0
    n = SystemdNotifier.from_env({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": str(int(interval * 1e6))})
    gate = WatchdogGate(n.watchdog_interval)
    pings = []
    last_scan = None
    for tick in range(61):  # 0.0 .. 6.0 s
        now = tick / 10
        if now <= scan_until:
            last_scan = now
        healthy = now - last_scan <= max_scan_age
        if gate.cycle(healthy, now):
            assert n.watchdog()
            pings.append(now)
    n.close()
    assert fake.messages() == [["WATCHDOG=1"]] * len(pings)
    gaps = [b - a for a, b in zip(pings, pings[1:], strict=False)]
    # While healthy systemd is never left waiting a whole interval, and the loop is not chatty either.
    assert pings[0] == 0.0 and all(interval / 2 - 1e-9 <= g <= interval for g in gaps)
    assert pings[-1] <= scan_until + max_scan_age  # nothing once stale: systemd will restart us
    assert pings[-1] >= scan_until + max_scan_age - interval  # but pings kept coming while fresh


def test_gate_resumes_at_once_when_health_returns():
    gate = WatchdogGate(2.0)
    assert gate.cycle(True, 0.0)
    assert not gate.cycle(False, 5.0)
    assert gate.cycle(True, 5.1)
    assert not gate.cycle(True, 5.2)


def test_gate_without_a_watchdog_never_pings_and_rejects_nonsense():
    assert not WatchdogGate(None).cycle(True, 0.0)
    with pytest.raises(ValueError):
        WatchdogGate(0.0)


def test_a_full_notify_queue_never_blocks_the_caller(tmp_path):
    path = str(tmp_path / "full")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(path)  # never read: the kernel's queue fills after a few datagrams
    notifier = SystemdNotifier(path, watchdog_usec=200_000)
    results = [notifier.status(f"cycle {i}") for i in range(200)]  # a blocking send would hang here
    assert results[0] and not results[-1]  # sent until the queue was full, then reported as not sent
    listener.close()
