"""The operator's side of the fleet: `follow-fleet status|estop|release|target --at X Y|console`.

Reaching the coordinator (`operator_settings`, `link_from_config`), asking it for its status
(`StatusReader`, checked by fleet.status_schema) and sending commands.

Commands go out on sf/<fleet>/cmd at e-stop priority, to other sessions only, as soon as some subscriber
matches (`CommandSender`): the coordinator relays them to every robot linked to it (fleet.command_relay),
and robots this session is linked to by itself get them directly as well. Afterwards `confirm` watches the
coordinator's status until every alive robot shows the command in its mode.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from fleet.command_relay import UrgentRemotePublisher, command_id
from fleet.status_schema import StatusError, check_status
from fleet.status_screen import fmt
from msgs import keys
from msgs.messages import CommandKind, FleetCommand
from msgs.zenoh_session import QueryError, RobotPresence, TypedSubscriber, ZenohSettings

ZENOH_TIMEOUT = "Timeout"  # the error reply zenoh itself gives a query that a matched queryable let time out


# -- reaching the coordinator -------------------------------------------------------------------------------

_ANY_HOST = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]"}


def operator_settings(coordinator: ZenohSettings) -> ZenohSettings:
    """How an operator command reaches a coordinator whose [zenoh] table is `coordinator`: connect to its
    listen endpoints (an any-address listener is reached on loopback), or to the same router in client mode.
    It listens nowhere itself."""
    if coordinator.mode == "client":
        return ZenohSettings(mode="client", connect=coordinator.connect, config_file=coordinator.config_file)
    endpoints = []
    for endpoint in coordinator.listen:
        proto, _, address = endpoint.partition("/")
        host, sep, port = address.rpartition(":")
        endpoints.append(f"{proto}/{_ANY_HOST.get(host, host)}{sep}{port}" if sep else endpoint)
    return ZenohSettings(connect=tuple(endpoints) or coordinator.connect)


def link_from_config(path: str, fleet: str | None = None) -> tuple[ZenohSettings, str]:
    """(operator settings, fleet name) from the coordinator's fleet.toml, reading only its `fleet` and
    [zenoh]: an operator command must not import the planner that fleet.fleet_config validates [core]
    with (a second or more of start-up). ConfigError names a bad key."""
    import tomllib

    from msgs.config import from_mapping
    from msgs.errors import ConfigError

    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file not found: {path}") from exc
    except ValueError as exc:  # TOMLDecodeError, non-UTF-8 bytes
        raise ConfigError(f"{path}: invalid TOML: {exc}") from exc
    name = fleet if fleet is not None else data.get("fleet", "default")
    try:
        keys.check_token(name, "fleet")
    except ValueError as exc:
        raise ConfigError(f"fleet: {exc}") from exc
    return operator_settings(from_mapping(ZenohSettings, data.get("zenoh", {}), prefix="zenoh")), name


# -- asking the coordinator ---------------------------------------------------------------------------------

def _secs(seconds: float) -> str:
    return f"{seconds:.2f} s" if seconds < 1.0 else f"{seconds:.1f} s"


def _linked(session: zenoh.Session) -> int:
    return len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))


class StatusReader:
    """Reads the coordinator's status on `session`, as often as asked.

    `read(timeout)` waits for a link, then for the coordinator's queryable to be known over it, then sends
    one query that may use all the time left: a coordinator busy for longer than a short per-try timeout is
    still heard (the answer to a query given up on is lost, and asking again only queues another one). The
    QueryError it raises says what was waited for and how long. `started` (monotonic) lets the time already
    spent (opening the session) count against `timeout`.
    """

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self.session = session
        self.fleet = fleet
        self.key = keys.coordinator_status(fleet)
        # Used for its matching status only: it tells when the queryable's declaration has arrived.
        self._querier = session.declare_querier(self.key)

    def read(self, timeout: float, started: float | None = None) -> dict[str, Any]:
        start = time.monotonic() if started is None else started
        deadline = start + timeout
        linked_at = matched_at = None
        unanswered = 0
        while True:
            now = time.monotonic()
            if linked_at is None and _linked(self.session):
                linked_at = now
            if linked_at is not None and matched_at is None and self._querier.matching_status.matching:
                matched_at = now
            if matched_at is not None:
                answer = self._ask(deadline - now, start)
                if answer is not None:
                    return answer
                unanswered += 1
                matched_at = None  # given up early: no route (the coordinator went); wait for it again
                time.sleep(0.02)
            elif now >= deadline:
                break
            else:
                time.sleep(0.005)
            if time.monotonic() >= deadline:
                break
        raise QueryError(self._why(timeout, start, linked_at, unanswered))

    def _ask(self, left: float, start: float) -> dict[str, Any] | None:
        """The checked answer to one query allowed `left` s; None if none came."""
        for reply in self.session.get(self.key, timeout=max(0.01, left)):
            after = _secs(time.monotonic() - start)
            if reply.ok is None:
                error = reply.err.payload.to_string()
                if error == ZENOH_TIMEOUT:
                    return None
                raise QueryError(f"coordinator of fleet {self.fleet} answered with an error after {after}: "
                                 f"{error}")
            try:
                answer = json.loads(reply.ok.payload.to_string())
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise QueryError(f"coordinator of fleet {self.fleet} answered with no JSON after {after}: "
                                 f"{exc}") from exc
            return check_status(answer)
        return None

    def _why(self, timeout: float, start: float, linked_at: float | None, unanswered: int) -> str:
        what = f"coordinator of fleet {self.fleet} did not answer within {_secs(timeout)}"
        waited = time.monotonic() - start
        if linked_at is None:
            return f"{what}: no link to any peer after {_secs(waited)}"
        peers = _linked(self.session)
        linked = f"linked to {peers} peer{'s' if peers != 1 else ''} after {_secs(linked_at - start)}"
        if not unanswered:
            return f"{what}: {linked}, none of them serves {self.key} (is the fleet name {self.fleet} right?)"
        return f"{what}: {linked}, {unanswered} quer{'ies' if unanswered != 1 else 'y'} unanswered"

    def close(self) -> None:
        self._querier.undeclare()

    def __enter__(self) -> StatusReader:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def fetch_status(session: zenoh.Session, fleet: str, timeout: float = 1.0) -> dict[str, Any]:
    """The coordinator's status, once (StatusReader.read). QueryError if it does not answer within
    `timeout` s, StatusError if its answer does not follow the schema."""
    with StatusReader(session, fleet) as reader:
        return reader.read(timeout)


# -- commands -----------------------------------------------------------------------------------------------

class CommandSender:
    """Publishes fleet commands on sf/<fleet>/cmd of `session` (to other sessions), and watches who gets them.

    `send(command, wait)` publishes as soon as some subscriber matches (at once on a session that is already
    linked), waiting `wait` s at most. Afterwards, until `settle()`, each robot that links to this session
    directly gets the command again (50 ms after its token appears, so its subscriber is known by then): for
    RELEASE and DESIGNATE_TARGET only while no other command has been seen since, so a stale release never
    undoes someone else's e-stop. `relayed` tells whether the coordinator's relay echoed the command back.
    """

    REPUBLISH_DELAY = 0.05  # s after a robot's token appears: its subscriber's declaration travels with it

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self._lock = threading.Lock()
        # Held from choosing what to publish until it is published: a late copy of an e-stop must never go
        # out after the release that replaced it.
        self._send_lock = threading.Lock()
        self._match = threading.Event()
        self._pending: FleetCommand | None = None
        self._seen_other = False
        self._relayed: set[tuple] = set()
        self._pub = UrgentRemotePublisher(session, keys.command(fleet))
        self._listener = self._pub.on_matching(self._on_matching)
        if self._pub.matched:
            self._match.set()
        self._echo = TypedSubscriber(session, keys.command(fleet), FleetCommand, self._on_command)
        self.presence = RobotPresence(session, fleet, on_join=self._on_join)

    def _on_matching(self, matched: bool) -> None:
        if matched:
            self._match.set()
        else:
            self._match.clear()

    def _on_command(self, _key: str, command: FleetCommand) -> None:
        with self._lock:
            if self._pending is not None and command_id(command) == command_id(self._pending):
                self._relayed.add(command_id(command))
            else:
                self._seen_other = True

    def _on_join(self, _robot_id: str) -> None:
        with self._lock:
            pending = self._pending
        if pending is not None:
            timer = threading.Timer(self.REPUBLISH_DELAY, self._republish_pending, (pending,))
            timer.daemon = True
            timer.start()

    def _republish_pending(self, command: FleetCommand) -> None:
        with self._send_lock:
            with self._lock:
                if self._pending is not command:
                    return
                if command.kind is not CommandKind.ESTOP and self._seen_other:
                    return
            self._pub.publish(command)

    @property
    def matched(self) -> bool:
        return self._match.is_set()

    def wait_matched(self, timeout: float) -> bool:
        return self._match.wait(max(0.0, timeout))

    def send(self, command: FleetCommand, wait: float = 0.0) -> bool:
        """Publish `command` once a subscriber matches (within `wait` s); whether one did and it went out."""
        if not self._match.wait(max(0.0, wait)):
            return False
        with self._send_lock:
            with self._lock:
                self._pending, self._seen_other = command, False
            self._pub.publish(command)
        return True

    def adopt(self, command: FleetCommand, relayed: bool = False) -> None:
        """`command` was published by other means (fleet.cli's first publish; `relayed`: its echo came
        back already): follow it up as if sent here."""
        with self._lock:
            self._pending, self._seen_other = command, False
            if relayed:
                self._relayed.add(command_id(command))

    def republish(self, command: FleetCommand) -> bool:
        """`command` again if it is still the last one sent (an e-stop some robot does not show yet)."""
        with self._send_lock:
            with self._lock:
                if self._pending is not command:
                    return False
            self._pub.publish(command)
        return True

    @property
    def superseded(self) -> bool:
        """Whether another command than the last one sent has been seen since (someone else's)."""
        with self._lock:
            return self._seen_other

    def relayed(self, command: FleetCommand) -> bool:
        with self._lock:
            return command_id(command) in self._relayed

    def settle(self) -> None:
        """No more republishing of the last command."""
        with self._lock:
            self._pending = None

    def close(self) -> None:
        self.settle()
        self.presence.close()
        self._echo.close()
        self._listener.undeclare()
        self._pub.close()

    def __enter__(self) -> CommandSender:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def shows(kind: CommandKind, mode: str | None) -> bool:
    """Whether a robot reporting `mode` (RobotReport.mode_text) shows that `kind` took effect."""
    if mode is None:
        return False
    estopped = "ESTOP" in mode.split("+")
    return estopped if kind is CommandKind.ESTOP else not estopped


@dataclasses.dataclass
class Outcome:
    """What became of a command: when it went out, who showed it, who did not and why."""

    command: FleetCommand
    sent_after: float | None = None  # s from the command's start to the first publish; None: never sent
    linked: frozenset[str] = frozenset()  # robots linked to this session directly (they got it from it)
    relayed: bool = False  # the coordinator's relay echoed it (every robot linked to the coordinator got it)
    confirmed: dict[str, str] = dataclasses.field(default_factory=dict)  # robot -> its mode, or how it has it
    missing: dict[str, str] = dataclasses.field(default_factory=dict)  # robot -> why it is not confirmed
    confirmed_after: float | None = None  # s from the start until the last robot confirmed
    status_error: str | None = None  # why the coordinator's status could not be read

    @property
    def ok(self) -> bool:
        return self.sent_after is not None and self.status_error is None and not self.missing

    def summary(self) -> str:
        """One line: who the command reached (shows it), who it did not and why, how it went out, how fast.

            ESTOP sent to all robots: reached r1, r2; NOT reached: r3 (mode FOLLOW_PLAN, report 0.05 s old);
            sent after 0.021 s (linked directly to r1, r2; relayed by the coordinator), all reached in 0.31 s
        """
        c = self.command
        where = f"robot {c.robot_id}" if c.robot_id else "all robots"
        if self.sent_after is None:
            return f"{c.kind.name} NOT sent to {where}: {self.status_error}"
        text = f"{c.kind.name} sent to {where}: reached {', '.join(sorted(self.confirmed)) or 'none'}"
        if self.missing:
            missing = sorted(self.missing.items())
            text += "; NOT reached: " + ", ".join(f"{rid} ({why})" for rid, why in missing)
        if self.status_error is not None:
            text += f"; cannot confirm: {self.status_error}"
        elif not self.confirmed and not self.missing:
            text += " (no alive robot in the coordinator's status)"
        via = [f"linked directly to {', '.join(sorted(self.linked))}" if self.linked else "",
               "relayed by the coordinator" if self.relayed else ""]
        via_text = "; ".join(v for v in via if v)
        text += f"; sent after {self.sent_after:.3f} s" + (f" ({via_text})" if via_text else "")
        if self.confirmed_after is not None and not self.missing and self.confirmed:
            text += f", all reached in {_secs(self.confirmed_after)}"
        return text


REPUBLISH_EVERY = 0.25  # s: an e-stop some robot does not show yet goes out again this often


def confirm(sender: CommandSender, reader: StatusReader, outcome: Outcome, deadline: float,
            started: float, poll: float = 0.05) -> Outcome:
    """Watch the coordinator's status until every alive robot the command is for shows it, or `deadline`
    (monotonic). ESTOP and RELEASE show in a robot's mode; DESIGNATE_TARGET does not: a robot counts as
    having it when it is linked to this session or the coordinator relayed it. An e-stop is published
    again every REPUBLISH_EVERY s while some robot does not show it."""
    command = outcome.command
    last_sent = time.monotonic()
    while True:
        try:
            status = reader.read(deadline - started, started=started)
        except (QueryError, StatusError) as exc:
            outcome.status_error = str(exc)
            break
        outcome.status_error = None
        outcome.linked = sender.presence.alive()
        outcome.relayed = sender.relayed(command)
        rows = {r["id"]: r for r in status["robots"]}
        wanted = ([command.robot_id] if command.robot_id
                  else sorted(rid for rid, r in rows.items() if r["alive"]))
        outcome.confirmed, outcome.missing = {}, {}
        for rid in wanted:
            row = rows.get(rid)
            if row is None or not row["alive"]:
                outcome.missing[rid] = "not alive in the coordinator's status"
            elif command.kind is CommandKind.DESIGNATE_TARGET:
                if rid in outcome.linked or outcome.relayed:
                    outcome.confirmed[rid] = "linked" if rid in outcome.linked else "relayed"
                else:
                    outcome.missing[rid] = "neither linked to this session nor relayed"
            elif shows(command.kind, row["mode"]):
                outcome.confirmed[rid] = row["mode"]
            else:
                age = fmt(row["report_age"], ".2f", " s")
                outcome.missing[rid] = f"mode {row['mode'] or 'unknown'}, report {age} old"
        if not outcome.missing:
            outcome.confirmed_after = time.monotonic() - started
            break
        if time.monotonic() + poll >= deadline:
            break
        if command.kind is CommandKind.ESTOP and time.monotonic() - last_sent >= REPUBLISH_EVERY:
            sender.republish(command)
            last_sent = time.monotonic()
        time.sleep(poll)
    sender.settle()
    return outcome


def send_and_confirm(session: zenoh.Session, fleet: str, command: FleetCommand, wait: float,
                     started: float | None = None, on_sent: Callable[[Outcome], None] | None = None,
                     sent_after: float | None = None, relayed: bool = False) -> Outcome:
    """The `follow-fleet estop|release|target` path: publish `command` as soon as it can be delivered, then
    confirm it (see `confirm`), all within `wait` s of `started` (monotonic; default now). `sent_after`: the
    caller has published it already, that many seconds after `started` (fleet.cli's first publish), and
    `relayed` says whether the coordinator's echo of it came back meanwhile."""
    start = time.monotonic() if started is None else started
    deadline = start + wait
    outcome = Outcome(command)
    with CommandSender(session, fleet) as sender, StatusReader(session, fleet) as reader:
        if sent_after is not None:
            sender.adopt(command, relayed)
        elif sender.send(command, wait=deadline - time.monotonic()):
            sent_after = time.monotonic() - start
            if on_sent is not None:
                on_sent(dataclasses.replace(outcome, sent_after=sent_after))
        else:
            peers = _linked(session)
            outcome.status_error = (f"no subscriber of {keys.command(fleet)} linked within {_secs(wait)} "
                                    f"(linked to {peers} peer{'s' if peers != 1 else ''})")
            return outcome
        outcome.sent_after = sent_after
        outcome.linked = sender.presence.alive()
        return confirm(sender, reader, outcome, deadline, start)
