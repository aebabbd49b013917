"""The coordinator's command relay: a command seen once is republished once, to other sessions only, so an
operator linked to the coordinator alone reaches a robot it has no link to; two relays never echo forever."""

import threading
import time

import pytest

from fleet.command_relay import CommandRelay, RecentCommands, UrgentRemotePublisher, command_id
from fleet.operator import CommandSender
from msgs import keys
from msgs.messages import CommandKind, FleetCommand
from msgs.zenoh_session import TypedSubscriber, ZenohSettings, open_session
from tests.loopback import free_endpoint, wait_for

FLEET = "relay"
QUIET = 0.5  # s: how long nothing more must arrive for "no echo" to hold


class Inbox:
    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, _key, message):
        with self.lock:
            self.items.append(message)

    def got(self):
        with self.lock:
            return list(self.items)


def test_the_same_command_within_the_window_is_remembered_and_a_new_one_is_not():
    recent = RecentCommands(window=10.0)
    estop = command_id(FleetCommand(100.0, CommandKind.ESTOP))
    assert recent.first_time(estop, now=0.0)
    assert not recent.first_time(estop, now=9.9)
    assert recent.first_time(command_id(FleetCommand(100.5, CommandKind.ESTOP)), now=9.9)  # another press
    assert recent.first_time(command_id(FleetCommand(100.0, CommandKind.ESTOP, "r1")), now=9.9)
    assert recent.first_time(command_id(FleetCommand(100.0, CommandKind.DESIGNATE_TARGET, x=1.0)), now=9.9)
    assert recent.first_time(estop, now=10.1)  # the window is over: a (very late) echo goes out once more


def test_the_memory_is_bounded():
    recent = RecentCommands(window=10.0, capacity=100)
    for i in range(1000):
        assert recent.first_time(command_id(FleetCommand(float(i), CommandKind.ESTOP)), now=i * 0.001)
    assert len(recent) == 100
    assert not recent.first_time(command_id(FleetCommand(999.0, CommandKind.ESTOP)), now=1.0)


def test_offer_relays_a_command_once():
    clock = [0.0]
    with open_session(ZenohSettings()) as session, CommandRelay(session, FLEET, clock=lambda: clock[0]) as r:
        estop = FleetCommand(time.time(), CommandKind.ESTOP)
        assert r.offer(estop)
        assert not r.offer(estop)
        clock[0] = 5.0
        assert not r.offer(FleetCommand(estop.stamp, CommandKind.ESTOP))  # equal by value: the same command
        assert r.offer(FleetCommand(time.time(), CommandKind.RELEASE))
        assert (r.relayed, r.dropped) == (2, 2)


@pytest.fixture
def coordinator():
    """A listening session with a relay fed by its own command subscriber, as in fleet.daemon."""
    endpoint = free_endpoint()
    session = open_session(ZenohSettings(listen=(endpoint,)))
    relay = CommandRelay(session, FLEET)
    seen = Inbox()

    def on_command(key, command):
        seen(key, command)
        relay.offer(command)

    sub = TypedSubscriber(session, keys.command(FLEET), FleetCommand, on_command)
    yield endpoint, session, relay, seen
    sub.close()
    relay.close()
    session.close()


def test_the_coordinator_never_hears_its_own_relay(coordinator):
    endpoint, _session, relay, seen = coordinator
    with open_session(ZenohSettings(connect=(endpoint,))) as other:
        heard = Inbox()
        sub = TypedSubscriber(other, keys.command(FLEET), FleetCommand, heard)
        pub = UrgentRemotePublisher(other, keys.command(FLEET))
        assert wait_for(lambda: pub.matched)
        estop = FleetCommand(time.time(), CommandKind.ESTOP)
        pub.publish(estop)
        assert wait_for(lambda: heard.got() == [estop])  # the relay's copy, to the other session only
        time.sleep(QUIET)
        assert seen.got() == [estop] and heard.got() == [estop]
        assert (relay.relayed, relay.dropped) == (1, 0)
        sub.close()
        pub.close()


def test_an_operator_linked_to_the_coordinator_alone_reaches_a_robot_through_the_relay(coordinator):
    endpoint, _session, relay, _seen = coordinator
    # The robot listens nowhere, so the operator cannot link to it, by gossip or otherwise.
    robot = open_session(ZenohSettings(connect=(endpoint,)))
    operator = open_session(ZenohSettings(connect=(endpoint,)))
    try:
        got = Inbox()
        robot_sub = TypedSubscriber(robot, keys.command(FLEET), FleetCommand, got)
        with CommandSender(operator, FLEET) as sender:
            estop = FleetCommand(time.time(), CommandKind.ESTOP)
            t0 = time.monotonic()
            assert sender.send(estop, wait=5.0)
            assert wait_for(lambda: got.got() == [estop], timeout=5.0)
            print(f"\noperator -> coordinator relay -> robot: {(time.monotonic() - t0) * 1e3:.1f} ms")
            assert wait_for(lambda: sender.relayed(estop))  # the relay's copy came back to the operator
        assert len(list(operator.info.peers_zid())) == 1  # the coordinator only
        time.sleep(QUIET)
        assert got.got() == [estop] and relay.relayed == 1
        robot_sub.close()
    finally:
        operator.close()
        robot.close()


def test_two_coordinators_relaying_for_each_other_stop_after_one_round(coordinator):
    endpoint, _session, relay_a, seen_a = coordinator
    b = open_session(ZenohSettings(connect=(endpoint,)))
    relay_b = CommandRelay(b, FLEET)
    seen_b = Inbox()

    def on_b(key, command):
        seen_b(key, command)
        relay_b.offer(command)

    sub_b = TypedSubscriber(b, keys.command(FLEET), FleetCommand, on_b)
    operator = open_session(ZenohSettings(connect=(endpoint,)))
    try:
        pub = UrgentRemotePublisher(operator, keys.command(FLEET))
        assert wait_for(lambda: pub.matched) and wait_for(lambda: len(list(b.info.peers_zid())) >= 1)
        estop = FleetCommand(time.time(), CommandKind.ESTOP)
        pub.publish(estop)
        assert wait_for(lambda: relay_a.relayed == 1 and relay_b.relayed == 1)
        time.sleep(QUIET)
        # Each relayed it once and dropped the other's echo; nothing keeps bouncing.
        assert (relay_a.relayed, relay_b.relayed) == (1, 1)
        assert relay_a.dropped + relay_b.dropped >= 1
        assert len(seen_a.got()) <= 3 and len(seen_b.got()) <= 3
        pub.close()
    finally:
        operator.close()
        sub_b.close()
        relay_b.close()
        b.close()
