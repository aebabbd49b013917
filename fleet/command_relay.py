"""The coordinator's command relay: every fleet command it sees, published again to its own links.

zenoh peers do not forward for one another: a command published by the operator's CLI reaches exactly the
sessions the CLI is linked to. Every robot links to the coordinator, so the coordinator republishing what it
sees on sf/<fleet>/cmd lets one link (operator -> coordinator) reach the whole fleet, however the operator's
own links to the robots stand. Robots then get a command twice (directly and relayed); ESTOP, RELEASE and
DESIGNATE_TARGET are idempotent.

The republication goes to REMOTE subscribers only, so the coordinator's own subscriber never hears its
echo. Another coordinator (or another relay) does hear it and relays it back: each relay therefore drops a
command it relayed or saw within the last `window` s, identified by (stamp, kind, robot_id, x, y). The
memory is bounded (`capacity` commands; beyond that the oldest is forgotten first).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable

import zenoh

from msgs import keys, wire
from msgs.messages import FleetCommand

WINDOW = 10.0  # s: a command relayed or seen this recently is not relayed again
CAPACITY = 1024  # commands remembered at most (a person sends a few per minute)

CommandId = tuple[float, int, str, float, float]


def command_id(command: FleetCommand) -> CommandId:
    """What makes two fleet commands the same command (one operator's one key press)."""
    return (command.stamp, int(command.kind), command.robot_id, command.x, command.y)


class RecentCommands:
    """The commands seen in the last `window` s, at most `capacity` of them. Pure: the caller passes `now`."""

    def __init__(self, window: float = WINDOW, capacity: int = CAPACITY) -> None:
        self.window = window
        self.capacity = capacity
        self._seen: OrderedDict[CommandId, float] = OrderedDict()  # id -> when first seen, oldest first

    def first_time(self, ident: CommandId, now: float) -> bool:
        """True (and remembered from `now`) if `ident` was not seen within the window; False otherwise."""
        while self._seen:
            oldest, at = next(iter(self._seen.items()))
            if now - at <= self.window and len(self._seen) < self.capacity:
                break
            del self._seen[oldest]
        if ident in self._seen:
            return False
        self._seen[ident] = now
        return True

    def __len__(self) -> int:
        return len(self._seen)


class UrgentRemotePublisher:
    """A publisher at e-stop priority (as msgs.zenoh_session.TypedPublisher(urgent=True): interactive-high,
    express, blocking under congestion) that delivers to subscribers of other sessions only."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.key = key
        self._pub = session.declare_publisher(key, priority=zenoh.Priority.INTERACTIVE_HIGH, express=True,
                                              congestion_control=zenoh.CongestionControl.BLOCK,
                                              allowed_destination=zenoh.Locality.REMOTE)

    def publish(self, message: FleetCommand) -> None:
        self._pub.put(wire.encode(message))

    @property
    def matched(self) -> bool:
        """Whether a subscriber of another session, over a link of this one, matches the key now."""
        return self._pub.matching_status.matching

    def on_matching(self, callback: Callable[[bool], None]) -> zenoh.MatchingListener:
        """`callback(matched)` on a zenoh thread each time `matched` changes. Keep the listener referenced."""
        return self._pub.declare_matching_listener(lambda status: callback(status.matching))

    def close(self) -> None:
        self._pub.undeclare()


class CommandRelay:
    """Relays fleet commands on sf/<fleet>/cmd of `session` (module docstring).

    The coordinator calls `offer(command)` for every command its subscriber delivers (on a zenoh thread:
    thread-safe, and it only publishes). `clock` is monotonic seconds (the window is local bookkeeping).
    """

    def __init__(self, session: zenoh.Session, fleet: str, window: float = WINDOW, capacity: int = CAPACITY,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._recent = RecentCommands(window, capacity)
        self._pub = UrgentRemotePublisher(session, keys.command(fleet))
        self.relayed = 0
        self.dropped = 0  # duplicates within the window

    def offer(self, command: FleetCommand) -> bool:
        """Republish `command` unless the same one was relayed or seen within the window; whether it was."""
        with self._lock:
            fresh = self._recent.first_time(command_id(command), self._clock())
            if not fresh:
                self.dropped += 1
                return False
            self.relayed += 1
        self._pub.publish(command)
        return True

    def close(self) -> None:
        self._pub.close()

    def __enter__(self) -> CommandRelay:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
