"""Names on the ROS 2 graph as rmw_zenoh writes them (ros2/rmw_zenoh docs/design.md, liveliness_utils.cpp).

A topic's data key is `<domain_id>/<fully_qualified_name without its leading slash>/<dds type>/<type hash>`;
a node or an endpoint announces itself with a liveliness token under `@ros2_lv/<domain_id>/<zid>/...`, in
which every `/` of a name is written `%` and the QoS is compact text (`qos_keyexpr`). An endpoint's GID is
the XXH3-128 of its token, and each sample carries a 33-byte attachment: sequence number and source time
(int64 little-endian), then the GID's length (16) and the GID.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from enum import IntEnum

ADMIN_SPACE = "@ros2_lv"
GID_SIZE = 16  # RMW_GID_STORAGE_SIZE since Iron
MAX_DOMAIN_ID = 232  # ROS_DOMAIN_ID's documented range is 0-232
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_ATTACHMENT = struct.Struct("<qqB16s")


class Reliability(IntEnum):  # rmw_qos_reliability_policy_e
    RELIABLE = 1
    BEST_EFFORT = 2


class Durability(IntEnum):  # rmw_qos_durability_policy_e
    TRANSIENT_LOCAL = 1
    VOLATILE = 2


class History(IntEnum):  # rmw_qos_history_policy_e
    KEEP_LAST = 1
    KEEP_ALL = 2


@dataclass(frozen=True, slots=True)
class QoS:
    """The QoS policies we set; deadline, lifespan and liveliness stay at rmw_zenoh's defaults."""

    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    history: History = History.KEEP_LAST
    depth: int = 10


# rmw_zenoh's defaults (qos.cpp): a field equal to its default is left empty in the token.
ZENOH_DEFAULT_QOS = QoS(Reliability.RELIABLE, Durability.VOLATILE, History.KEEP_LAST, 42)
SENSOR_QOS = QoS(Reliability.BEST_EFFORT, depth=5)  # rclcpp::SensorDataQoS
TF_QOS = QoS(depth=100)  # tf2_ros::DynamicBroadcasterQoS
DEFAULT_QOS = QoS()  # rclcpp::QoS(10)


def qos_keyexpr(qos: QoS) -> str:
    """`reliability:durability:history,depth:deadline s,ns:lifespan s,ns:liveliness,lease s,ns`, each field
    empty where it equals rmw_zenoh's default."""
    d = ZENOH_DEFAULT_QOS

    def differs(value: int, default: int) -> str:
        return "" if value == default else str(int(value))

    return (f"{differs(qos.reliability, d.reliability)}:{differs(qos.durability, d.durability)}:"
            f"{differs(qos.history, d.history)},{differs(qos.depth, d.depth)}:,:,:,,")


def check_name(name: str, what: str) -> str:
    """A ROS 2 name token (node name, one level of a namespace or topic): [A-Za-z_][A-Za-z0-9_]*."""
    if not isinstance(name, str) or not _TOKEN.match(name):
        raise ValueError(f"{what} {name!r} must be a ROS 2 name: a letter or _ then letters, digits or _")
    return name


def check_namespace(namespace: str) -> str:
    """An absolute namespace: "/" or "/a/b" with ROS 2 name tokens between the slashes."""
    if namespace == "/":
        return namespace
    if not isinstance(namespace, str) or not namespace.startswith("/") or namespace.endswith("/"):
        raise ValueError(f"namespace {namespace!r} must be absolute (\"/\" or \"/robot1\"), without a "
                         "trailing /")
    for part in namespace[1:].split("/"):
        check_name(part, "namespace level")
    return namespace


def fully_qualified(namespace: str, topic: str) -> str:
    """The fully qualified name of `topic` in `namespace` (an absolute `topic` stays as it is)."""
    if topic.startswith("/"):
        name = topic
    else:
        name = ("" if check_namespace(namespace) == "/" else namespace) + "/" + topic
    for part in name[1:].split("/"):
        check_name(part, "topic level")
    return name


def dds_type_name(ros_type: str) -> str:
    """"sensor_msgs/msg/LaserScan" -> "sensor_msgs::msg::dds_::LaserScan_": the name in rmw_zenoh's keys."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def mangle(name: str) -> str:
    return name.replace("/", "%")


def check_domain(domain_id: int) -> int:
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"domain id {domain_id!r} must be an integer in [0, {MAX_DOMAIN_ID}]")
    return domain_id


def topic_key(domain_id: int, name: str, ros_type: str, type_hash: str) -> str:
    """The key expression samples of the topic `name` (fully qualified) are put on."""
    return f"{check_domain(domain_id)}/{name.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True, slots=True)
class NodeName:
    """A node as the graph knows it: where it lives (domain, zenoh session id) and what it is called."""

    domain_id: int
    zid: str
    node_id: int
    namespace: str
    name: str
    enclave: str = ""

    def __post_init__(self) -> None:
        check_domain(self.domain_id)
        check_namespace(self.namespace)
        check_name(self.name, "node name")

    def _prefix(self, entity_id: int, kind: str) -> str:
        return (f"{ADMIN_SPACE}/{self.domain_id}/{self.zid}/{self.node_id}/{entity_id}/{kind}/"
                f"{mangle(self.enclave) or '%'}/{mangle(self.namespace)}/{self.name}")

    def token(self) -> str:
        """The node's own liveliness token (entity kind NN; its entity id is its node id)."""
        return self._prefix(self.node_id, "NN")

    def endpoint_token(self, entity_id: int, kind: str, topic: str, ros_type: str, type_hash: str,
                       qos: QoS) -> str:
        """A publisher's ("MP") or subscription's ("MS") liveliness token on the fully qualified `topic`."""
        if kind not in ("MP", "MS"):
            raise ValueError(f"entity kind {kind!r} is not MP or MS")
        return (f"{self._prefix(entity_id, kind)}/{mangle(topic)}/{dds_type_name(ros_type)}/{type_hash}/"
                f"{qos_keyexpr(qos)}")


def gid(token: str) -> bytes:
    """An entity's 16-byte GID: XXH3-128 of its liveliness token, low 64 bits then high, little-endian."""
    import xxhash  # the `ros2` extra: config validation imports this module on robots without it

    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


def attachment(sequence_number: int, source_timestamp_ns: int, source_gid: bytes) -> bytes:
    if len(source_gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, not {len(source_gid)}")
    return _ATTACHMENT.pack(sequence_number, source_timestamp_ns, GID_SIZE, source_gid)
