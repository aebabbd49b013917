"""Key expressions, liveliness tokens, QoS text, GIDs and the attachment, against rmw_zenoh's own examples.

DESIGN = ros2/rmw_zenoh docs/design.md (commit 2feea92b2e423b74ae2a4c0171c56ac851db45af), sections "Topic and
Service name mapping to Zenoh key expressions", "Graph Cache" and "Publishers". LIVELINESS = ros2/rmw_zenoh
rmw_zenoh_cpp/src/detail/liveliness_utils.cpp (qos_to_keyexpr, Entity::Entity, mangle_name) and qos.cpp
(the defaults it compares against).
"""

import struct

import pytest

from ros2face import graph, messages

# DESIGN, "Topic and Service name mapping": std_msgs/msg/String's type hash in every example.
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
# DESIGN, the add_two_ints examples.
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"


def test_the_type_hash_of_std_msgs_string_is_the_one_in_rmw_zenohs_examples():
    assert messages.ros_type("std_msgs/msg/String").hash == STRING_HASH


@pytest.mark.parametrize(("domain", "namespace", "topic", "ros_type", "type_hash", "expected"), [
    # DESIGN: "`chatter` topic (with `ROS_DOMAIN_ID=0` by default)"
    (0, "/", "chatter", "std_msgs/msg/String", STRING_HASH,
     f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"),
    # DESIGN: "`chatter` topic, using `/robot1` as a namespace"
    (0, "/robot1", "chatter", "std_msgs/msg/String", STRING_HASH,
     f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"),
    # DESIGN: "`add_two_ints` service with `DOMAIN_ID=2`" (a service's key has the same shape)
    (2, "/", "add_two_ints", "example_interfaces/srv/AddTwoInts", ADD_TWO_INTS_HASH,
     f"2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/{ADD_TWO_INTS_HASH}"),
])
def test_topic_keys_match_the_design_documents_examples(domain, namespace, topic, ros_type, type_hash,
                                                       expected):
    assert graph.topic_key(domain, graph.fully_qualified(namespace, topic), ros_type, type_hash) == expected


def test_an_absolute_topic_ignores_the_namespace_and_a_relative_one_joins_it():
    assert graph.fully_qualified("/r1", "scan") == "/r1/scan"
    assert graph.fully_qualified("/r1", "/target_pose") == "/target_pose"
    assert graph.fully_qualified("/", "scan") == "/scan"


def test_the_node_token_matches_the_listener_example():
    # DESIGN, "Graph Cache": "`listener` node"
    node = graph.NodeName(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
    assert node.token() == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"


def test_endpoint_tokens_match_the_talker_and_listener_examples():
    # DESIGN, "Graph Cache": the listener's subscription (depth 10) and the talker's publisher (depth 7)
    listener = graph.NodeName(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
    talker = graph.NodeName(2, "8b20917502ee955ac4476e0266340d5c", 0, "/", "talker")
    ros_type = "std_msgs/msg/String"
    assert listener.endpoint_token(10, "MS", "/chatter", ros_type, STRING_HASH, graph.QoS(depth=10)) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,")
    assert talker.endpoint_token(10, "MP", "/chatter", ros_type, STRING_HASH, graph.QoS(depth=7)) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,")


def test_a_namespace_is_mangled_into_one_chunk_of_the_token():
    # LIVELINESS, Entity::Entity and mangle_name: every "/" of the namespace and topic becomes "%"
    node = graph.NodeName(0, "0123456789abcdef0123456789abcdef", 0, "/r1", "follow_onboard")
    token = node.endpoint_token(1, "MP", "/r1/scan", "sensor_msgs/msg/LaserScan", "RIHS01_x",
                                graph.SENSOR_QOS)
    parts = token.split("/")
    assert parts[:9] == ["@ros2_lv", "0", "0123456789abcdef0123456789abcdef", "0", "1", "MP", "%", "%r1",
                         "follow_onboard"]
    assert parts[9:11] == ["%r1%scan", "sensor_msgs::msg::dds_::LaserScan_"]


@pytest.mark.parametrize(("qos", "text"), [
    # LIVELINESS qos_to_keyexpr against qos.cpp's defaults (RELIABLE, VOLATILE, KEEP_LAST, depth 42):
    (graph.ZENOH_DEFAULT_QOS, "::,:,:,:,,"),
    (graph.SENSOR_QOS, "2::,5:,:,:,,"),  # BEST_EFFORT = 2 (rmw/types.h)
    (graph.QoS(durability=graph.Durability.TRANSIENT_LOCAL, depth=1), ":1:,1:,:,:,,"),
    (graph.QoS(history=graph.History.KEEP_ALL), "::2,10:,:,:,,"),
])
def test_qos_is_written_with_only_the_fields_that_differ_from_rmw_zenohs_defaults(qos, text):
    assert graph.qos_keyexpr(qos) == text


def test_the_gid_is_xxh3_128_of_the_token_low_half_first():
    # LIVELINESS, Entity::Entity: memcpy of XXH3_128's low64 then high64 (little-endian hosts). XXH3-128 of
    # the empty input is 99aa06d3014798d8 6001c324468d497f (xxHash's reference value, high half first).
    assert graph.gid("") == bytes.fromhex("7f498d4624c30160") + bytes.fromhex("d8984701d306aa99")
    assert graph.gid("a") != graph.gid("b") and len(graph.gid("a")) == 16


def test_the_attachment_is_sequence_timestamp_then_the_gid_with_its_length():
    # DESIGN, "Publishers": int64 LE sequence number, int64 LE ns since the epoch, 1 byte GID length (16),
    # 16 bytes GID
    gid = bytes(range(16))
    data = graph.attachment(7, 1_700_000_000_123_456_789, gid)
    assert data == struct.pack("<q", 7) + struct.pack("<q", 1_700_000_000_123_456_789) + b"\x10" + gid
    with pytest.raises(ValueError):
        graph.attachment(7, 0, gid[:-1])


@pytest.mark.parametrize("namespace", ["r1", "/r1/", "/1r", "/r-1", "//r1"])
def test_a_namespace_that_is_not_an_absolute_ros_name_is_refused(namespace):
    with pytest.raises(ValueError):
        graph.check_namespace(namespace)


def test_a_domain_outside_ros_domain_ids_range_is_refused():
    with pytest.raises(ValueError):
        graph.topic_key(233, "/scan", "sensor_msgs/msg/LaserScan", "RIHS01_x")
