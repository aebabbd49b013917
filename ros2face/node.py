"""A ROS 2 node on our zenoh session, as rmw_zenoh announces one, and the thread that publishes for it.

`Ros2Node` declares the node's liveliness token; `advertise` a publisher (its token, a zenoh publisher on
the topic's key, samples with rmw_zenoh's attachment and a sequence number from 1); `subscribe` a
subscription (its token and a zenoh subscriber). Our own traffic comes first: the face's samples go at
priority DATA_LOW and are dropped, never queued, under congestion.

`Courier` keeps the face off a control loop: `hand(item)` stores the newest item in a one-slot box and
returns; its thread builds, serializes and publishes. An item not yet taken when the next arrives is
dropped (counted): ROS 2 viewers want the newest state, and the loop never waits on them. `Face` is a node
with its publishers and a courier that runs the subclass's `_publish` (the robot's and the coordinator's).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, Generic, TypeVar

import zenoh

from ros2face import graph

log = logging.getLogger(__name__)

T = TypeVar("T")
ERROR_LOG_EVERY = 10.0  # s between two tracebacks of a failing courier


class Ros2Publisher:
    """One ROS 2 publisher: `publish(cdr_bytes)` puts a sample with its attachment."""

    def __init__(self, session: zenoh.Session, node: graph.NodeName, entity_id: int, topic: str,
                 ros_type: str, type_hash: str, qos: graph.QoS) -> None:
        self.topic = topic
        self.key = graph.topic_key(node.domain_id, topic, ros_type, type_hash)
        self.token_key = node.endpoint_token(entity_id, "MP", topic, ros_type, type_hash, qos)
        self.gid = graph.gid(self.token_key)
        reliability = (zenoh.Reliability.RELIABLE if qos.reliability is graph.Reliability.RELIABLE
                       else zenoh.Reliability.BEST_EFFORT)
        self._pub = session.declare_publisher(self.key, priority=zenoh.Priority.DATA_LOW,
                                              congestion_control=zenoh.CongestionControl.DROP,
                                              reliability=reliability)
        self._token = session.liveliness().declare_token(self.token_key)
        self.sequence = 0

    def publish(self, payload: bytes, source_time_ns: int | None = None) -> None:
        self.sequence += 1
        stamp = time.time_ns() if source_time_ns is None else source_time_ns
        self._pub.put(payload, attachment=graph.attachment(self.sequence, stamp, self.gid))

    def close(self) -> None:
        self._token.undeclare()
        self._pub.undeclare()


class Ros2Subscription:
    """One ROS 2 subscription: `on_sample(key, payload, attachment or None)` on a zenoh thread."""

    def __init__(self, session: zenoh.Session, node: graph.NodeName, entity_id: int, topic: str,
                 ros_type: str, type_hash: str, qos: graph.QoS,
                 on_sample: Callable[[str, bytes, bytes | None], None]) -> None:
        self.topic = topic
        self.key = graph.topic_key(node.domain_id, topic, ros_type, type_hash)
        self.token_key = node.endpoint_token(entity_id, "MS", topic, ros_type, type_hash, qos)
        self._on_sample = on_sample
        self._sub = session.declare_subscriber(self.key, self._deliver)
        self._token = session.liveliness().declare_token(self.token_key)

    def _deliver(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        try:
            self._on_sample(str(sample.key_expr), sample.payload.to_bytes(), attachment)
        except Exception:  # never into zenoh's thread
            log.exception("ros2 subscription handler failed topic=%s", self.topic)

    def close(self) -> None:
        self._token.undeclare()
        self._sub.undeclare()


class Ros2Node:
    """A node `name` in `namespace` on `session`; entity ids count up from the node id, as in rmw_zenoh."""

    def __init__(self, session: zenoh.Session, domain_id: int, namespace: str, name: str) -> None:
        self.session = session
        self.name = graph.NodeName(domain_id, str(session.zid()), 0, namespace, name)
        self._token = session.liveliness().declare_token(self.name.token())
        self._next_id = self.name.node_id + 1
        self._endpoints: list[Ros2Publisher | Ros2Subscription] = []

    def topic(self, name: str) -> str:
        """The fully qualified name of `name` (relative to this node's namespace unless it starts with /)."""
        return graph.fully_qualified(self.name.namespace, name)

    def _entity_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def advertise(self, topic: str, ros_type: str, type_hash: str, qos: graph.QoS) -> Ros2Publisher:
        pub = Ros2Publisher(self.session, self.name, self._entity_id(), self.topic(topic), ros_type,
                            type_hash, qos)
        self._endpoints.append(pub)
        return pub

    def advertise_all(self, types: Mapping[str, Any],
                      qos: Mapping[str, graph.QoS]) -> dict[str, Ros2Publisher]:
        """A publisher per topic of `types` (topic -> a type with `name` and `hash`: messages.ros_type), with
        its QoS from `qos` (default graph.DEFAULT_QOS)."""
        return {topic: self.advertise(topic, t.name, t.hash, qos.get(topic, graph.DEFAULT_QOS))
                for topic, t in types.items()}

    def subscribe(self, topic: str, ros_type: str, type_hash: str, qos: graph.QoS,
                  on_sample: Callable[[str, bytes, bytes | None], None]) -> Ros2Subscription:
        sub = Ros2Subscription(self.session, self.name, self._entity_id(), self.topic(topic), ros_type,
                               type_hash, qos, on_sample)
        self._endpoints.append(sub)
        return sub

    def close(self) -> None:
        """Endpoints first, then the node's token. Safe to call twice."""
        endpoints, self._endpoints = self._endpoints, []
        for endpoint in reversed(endpoints):
            endpoint.close()
        if self._token is not None:
            self._token.undeclare()
            self._token = None


class Courier(Generic[T]):
    """`work(item)` on a thread of its own for the newest item handed over; see the module docstring."""

    def __init__(self, work: Callable[[T], None], name: str) -> None:
        self._work = work
        self._cond = threading.Condition()
        self._item: T | None = None
        self._closing = False
        self.handed = self.done = self.dropped = self.errors = 0
        self.cpu_s = 0.0  # thread CPU time spent in `work`
        self._error_logged_at = -float("inf")
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def hand(self, item: T) -> None:
        with self._cond:
            if self._item is not None:
                self.dropped += 1
            self._item = item
            self.handed += 1
            self._cond.notify()

    def counts(self) -> dict[str, Any]:
        with self._cond:
            return {"handed": self.handed, "published": self.done, "dropped": self.dropped,
                    "errors": self.errors, "cpu_s": round(self.cpu_s, 4)}

    def close(self, timeout: float = 1.0) -> None:
        """Finish the item in hand (for at most `timeout` s) and stop. Safe to call twice."""
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._item is None and not self._closing:
                    self._cond.wait()
                if self._item is None:
                    return
                item, self._item = self._item, None
            t0 = time.thread_time()
            try:
                self._work(item)
                ok = True
            except Exception:  # a viewer's by-product must not end its thread
                ok = False
                now = time.monotonic()
                if now - self._error_logged_at >= ERROR_LOG_EVERY:
                    self._error_logged_at = now
                    log.exception("ros2 publish failed thread=%s", self._thread.name)
            with self._cond:
                self.cpu_s += time.thread_time() - t0
                if ok:
                    self.done += 1
                else:
                    self.errors += 1


class Face(Generic[T]):
    """A node, its `publishers` and a courier that runs `_publish(state)` on its own thread for the newest
    state handed over."""

    def __init__(self, node: Ros2Node, publishers: dict[str, Ros2Publisher]) -> None:
        self.node, self.publishers = node, publishers
        self._courier: Courier[T] = Courier(self._publish, "ros2-face")

    def hand(self, state: T) -> None:
        """From the loop: returns at once."""
        self._courier.hand(state)

    def counts(self) -> dict[str, Any]:
        return self._courier.counts()

    def _publish(self, state: T) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """The courier first (it publishes through the node), then the node's endpoints and token."""
        self._courier.close()
        self.node.close()
