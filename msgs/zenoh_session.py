"""The zenoh edge: one session per process, typed pub/sub over `msgs.wire`, liveliness, JSON queries.

The defaults follow the deployment contract of docs/protocol.md: peer mode on explicit endpoints, multicast
scouting off, and a 1 s transport lease with 4 keep-alives per lease, so a peer that falls silent (power loss,
a cable, a frozen process) is declared dead, and its liveliness tokens withdrawn, within about 1 s. A peer
that exits or is killed closes its TCP link and is noticed at once.

Callbacks from zenoh run on zenoh's own threads. Nothing here lets an exception escape into them: a payload
that does not decode and validate is counted per source key and reason (msgs.rejections) and dropped; a
failing handler is logged.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from msgs import keys, validate, wire
from msgs.errors import DecodeError
from msgs.rejections import Rejections
from msgs.zenoh_config import ZenohSettings, zenoh_config

__all__ = ["RobotPresence", "TypedPublisher", "TypedSubscriber", "ZenohSettings", "declare_alive",
           "open_session", "query_json", "serve_json", "zenoh_config"]

log = logging.getLogger(__name__)

T = TypeVar("T")

def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open the process's zenoh session. Close it (or use it as a context manager) on the way out."""
    session = zenoh.open(zenoh_config(settings))
    log.info("zenoh session open zid=%s mode=%s listen=%s connect=%s multicast=%s lease_s=%.2f",
             session.zid(), settings.mode, ",".join(settings.listen) or "-",
             ",".join(settings.connect) or "-", settings.multicast_scouting, settings.lease)
    return session


class TypedPublisher:
    """Publishes messages on one key, encoded by `msgs.wire.encode`.

    `urgent=True` (fleet commands, e-stop) sends at interactive-high priority, express (not batched) and
    blocking under congestion instead of dropping, so a stop is never queued behind scan data or lost.
    """

    def __init__(self, session: zenoh.Session, key: str, urgent: bool = False) -> None:
        self.key = key
        if urgent:
            self._pub = session.declare_publisher(key, priority=zenoh.Priority.INTERACTIVE_HIGH, express=True,
                                                  congestion_control=zenoh.CongestionControl.BLOCK)
        else:
            self._pub = session.declare_publisher(key)

    def publish(self, message: Any) -> None:
        self._pub.put(wire.encode(message))

    @property
    def matched(self) -> bool:
        """Whether some subscriber on a linked session matches this key right now."""
        return self._pub.matching_status.matching

    def close(self) -> None:
        self._pub.undeclare()

    def __enter__(self) -> TypedPublisher:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class TypedSubscriber(Generic[T]):
    """Subscribes to `key_expr`, decodes every payload as `kind` within `limits` and calls
    `on_message(key, message)`.

    A payload `msgs.wire.decode` rejects (malformed, the wrong type, a value out of range) is dropped and
    counted in `rejections` (shared by the process's receivers, or this subscriber's own) under its source
    key and reason; `on_reject(key, error)` hears of it too. `on_message` runs on a zenoh thread: keep it
    short (store the message, set an event) and do the work in your own loop.
    """

    def __init__(self, session: zenoh.Session, key_expr: str, kind: type[T],
                 on_message: Callable[[str, T], None], limits: validate.Limits = validate.DEFAULT_LIMITS,
                 rejections: Rejections | None = None,
                 on_reject: Callable[[str, DecodeError], None] | None = None) -> None:
        self.key_expr = key_expr
        self.kind = kind
        self.limits = limits
        self.rejections = rejections if rejections is not None else Rejections()
        self._on_message = on_message
        self._on_reject = on_reject
        self._lock = threading.Lock()
        self._received = 0
        self._sub = session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        source = str(sample.key_expr)
        try:
            message = wire.decode(sample.payload.to_bytes(), expect=self.kind, limits=self.limits)
        except DecodeError as exc:
            reason = f"{exc.reason}:{exc.field}" if exc.reason == "out_of_range" else exc.reason
            self.rejections.count(source, reason, f"expect={self.kind.__name__} error={exc}")
            if self._on_reject is not None:
                self._call(self._on_reject, source, exc)
            return
        with self._lock:
            self._received += 1
        self._call(self._on_message, source, message)

    def _call(self, handler: Callable[[str, Any], None], source: str, arg: Any) -> None:
        try:
            handler(source, arg)
        except Exception:  # an escaping exception would end up in zenoh's thread; log it with its traceback
            log.exception("message handler failed key=%s type=%s", source, self.kind.__name__)

    @property
    def malformed(self) -> dict[str, int]:
        """Rejected payloads so far per source key (of every receiver sharing `rejections`)."""
        return self.rejections.snapshot()["by_key"]

    @property
    def received(self) -> int:
        """Valid messages delivered so far."""
        with self._lock:
            return self._received

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self) -> TypedSubscriber[T]:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def declare_alive(session: zenoh.Session, key: str) -> zenoh.LivelinessToken:
    """A liveliness token on `key` (keys.robot_alive or keys.coordinator_alive), withdrawn when the session
    closes, the process dies, or the peer stays silent for a lease. Keep the returned token referenced:
    zenoh undeclares a token that is garbage-collected."""
    return session.liveliness().declare_token(key)


class RobotPresence:
    """Which robots of a fleet hold a liveliness token, from a liveliness subscriber with history.

    Tokens present before this object was made are reported as joins too. on_join(robot_id) and
    on_leave(robot_id) run on a zenoh thread, once per change (a repeated announcement is not a new join).
    """

    def __init__(self, session: zenoh.Session, fleet: str, on_join: Callable[[str], None] | None = None,
                 on_leave: Callable[[str], None] | None = None) -> None:
        self._on_join = on_join
        self._on_leave = on_leave
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._sub = session.liveliness().declare_subscriber(keys.all_robots_alive(fleet), self._on_sample,
                                                            history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            robot_id = keys.robot_id_from_key(str(sample.key_expr))
        except ValueError as exc:
            log.warning("liveliness token ignored key=%s error=%s", sample.key_expr, exc)
            return
        joined = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            changed = (robot_id not in self._alive) if joined else (robot_id in self._alive)
            if joined:
                self._alive.add(robot_id)
            else:
                self._alive.discard(robot_id)
        if not changed:
            return
        log.info("robot %s robot_id=%s", "joined" if joined else "left", robot_id)
        callback = self._on_join if joined else self._on_leave
        if callback is None:
            return
        try:
            callback(robot_id)
        except Exception:  # never into zenoh's thread
            log.exception("presence handler failed robot_id=%s joined=%s", robot_id, joined)

    def alive(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._alive)

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self) -> RobotPresence:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def serve_json(session: zenoh.Session, key: str, snapshot: Callable[[], Any]) -> zenoh.Queryable:
    """A queryable on `key` that answers every query with `json.dumps(snapshot())`.

    `snapshot` runs on a zenoh thread and must be quick and thread-safe (return a copy of the state). If it
    fails, the query gets an error reply naming the failure instead of silence.
    """

    def answer(query: zenoh.Query) -> None:
        try:
            body = json.dumps(snapshot(), allow_nan=False)
        except Exception as exc:  # report to the asker; never into zenoh's thread
            log.exception("status snapshot failed key=%s", key)
            query.reply_err(f"{type(exc).__name__}: {exc}")
            return
        query.reply(key, body, encoding=zenoh.Encoding.APPLICATION_JSON)

    return session.declare_queryable(key, answer)


class QueryError(RuntimeError):
    """A JSON query got no usable answer (nobody answered in time, an error reply, or not JSON)."""


def query_json(session: zenoh.Session, key: str, timeout: float = 1.0) -> Any:
    """Ask the queryable on `key` and return its decoded JSON answer; raises QueryError, never hangs past
    `timeout` seconds."""
    problems = []
    for reply in session.get(key, timeout=timeout):
        if reply.ok is None:
            problems.append(f"error reply: {reply.err.payload.to_string()}")
            continue
        try:
            return json.loads(reply.ok.payload.to_string())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            problems.append(f"reply from {reply.ok.key_expr} is not JSON: {exc}")
    if problems:
        raise QueryError(f"{key}: " + "; ".join(problems))
    raise QueryError(f"{key}: no answer within {timeout:.1f} s")
