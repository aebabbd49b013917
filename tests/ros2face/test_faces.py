"""The robot's and the coordinator's faces over two zenoh peers on 127.0.0.1, read as a ROS 2 node under
rmw_zenoh would read them: liveliness tokens under @ros2_lv, samples on the topic keys, each with its
attachment, decoded by rosbags."""

from __future__ import annotations

import math
import struct
import threading
import time

import numpy as np
import pytest
import zenoh

from msgs.geometry import Pose2D
from msgs.messages import LaserScan
from msgs.zenoh_session import ZenohSettings, open_session
from ros2face import graph, messages
from ros2face.coordinator import CoordinatorFace, PlanState
from ros2face.node import Courier
from ros2face.robot import RobotFace, RobotState
from ros2face.settings import RobotRos2Settings, Ros2Settings
from tests.loopback import free_endpoint, wait_for


@pytest.fixture
def pair():
    ep = free_endpoint()
    a = open_session(ZenohSettings(listen=(ep,)))
    b = open_session(ZenohSettings(connect=(ep,)))
    try:
        assert wait_for(lambda: list(a.info.peers_zid()) and list(b.info.peers_zid()))
        yield a, b
    finally:
        b.close()
        a.close()


class Listener:
    """What a ROS 2 peer sees: data samples under domain `domain` and the graph's tokens."""

    def __init__(self, session, domain: int = 0) -> None:
        self.lock = threading.Lock()
        self.samples: dict[str, list[tuple[bytes, bytes | None]]] = {}
        self.tokens: set[str] = set()
        self._sub = session.declare_subscriber(f"{domain}/**", self._on_sample)
        self._lv = session.liveliness().declare_subscriber("@ros2_lv/**", self._on_token, history=True)

    def _on_sample(self, s) -> None:
        with self.lock:
            att = s.attachment.to_bytes() if s.attachment is not None else None
            self.samples.setdefault(str(s.key_expr), []).append((s.payload.to_bytes(), att))

    def _on_token(self, s) -> None:
        with self.lock:
            if s.kind == zenoh.SampleKind.PUT:
                self.tokens.add(str(s.key_expr))
            else:
                self.tokens.discard(str(s.key_expr))

    def on(self, topic_part: str) -> list[tuple[bytes, bytes | None]]:
        with self.lock:
            return next((v for k, v in self.samples.items() if f"/{topic_part}/" in k), [])


def yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def attachment(data: bytes) -> tuple[int, int, bytes]:
    """rmw_zenoh's layout (docs/design.md, "Publishers"): int64 LE sequence, int64 LE ns, GID length, GID."""
    assert len(data) == 33 and data[16] == 16
    seq, stamp = struct.unpack_from("<qq", data)
    return seq, stamp, data[17:]


def scan(stamp: float) -> LaserScan:
    return LaserScan(stamp, -np.pi, 2 * np.pi / 360, 0.05, 12.0, np.full(360, 3.0, np.float32))


def test_a_robot_face_announces_its_node_and_topics_and_publishes_what_the_loop_handed(pair):
    a, b = pair
    seen = Listener(b)
    face = RobotFace(a, RobotRos2Settings(enabled=True, domain_id=0), "r1", Pose2D(0.05, 0.0, 0.0))
    try:
        zid = str(a.zid())
        assert wait_for(lambda: len(seen.tokens) == 5), seen.tokens
        assert f"@ros2_lv/0/{zid}/0/0/NN/%/%r1/follow_onboard" in seen.tokens
        for pub in face.publishers.values():
            assert pub.token_key in seen.tokens
        kinds = {t.split("/")[9]: t.split("/")[-1] for t in seen.tokens if "/MP/" in t}
        assert kinds == {"%r1%scan": "2::,5:,:,:,,", "%r1%odom": "::,10:,:,:,,", "%r1%tf": "::,100:,:,:,,",
                         "%r1%cmd_vel": "::,10:,:,:,,"}
        now = time.time()
        for i in range(2):
            face.hand(RobotState(now + i, scan(now + i), Pose2D(1.0, 2.0, 0.5), 0.3, 0.1, 0.25, -0.2))
            assert wait_for(lambda i=i: len(seen.on("cmd_vel")) == i + 1)
        assert wait_for(lambda: all(len(seen.on(t)) == 2 for t in ("scan", "odom", "tf")))
        scan_type = messages.ros_type("sensor_msgs/msg/LaserScan")
        assert f"0/r1/scan/sensor_msgs::msg::dds_::LaserScan_/{scan_type.hash}" in seen.samples
        for topic, pub in face.publishers.items():
            (first, att1), (_, att2) = seen.on(topic)
            seq1, stamp_ns, gid = attachment(att1)
            assert (seq1, attachment(att2)[0]) == (1, 2)  # rmw_zenoh counts from 1
            assert gid == graph.gid(pub.token_key)
            assert abs(stamp_ns * 1e-9 - time.time()) < 5.0
        m = messages.decode(seen.on("scan")[0][0], "sensor_msgs/msg/LaserScan")
        assert m.header.frame_id == "laser" and len(m.ranges) == 360 and np.all(np.asarray(m.ranges) == 3.0)
        odom = messages.decode(seen.on("odom")[0][0], "nav_msgs/msg/Odometry")
        assert (odom.pose.pose.position.x, odom.twist.twist.linear.x) == (1.0, 0.3)
        tf = messages.decode(seen.on("tf")[0][0], "tf2_msgs/msg/TFMessage")
        assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [
            ("odom", "base_link"), ("base_link", "laser")]
        assert tf.transforms[1].transform.translation.x == 0.05
        cmd = messages.decode(seen.on("cmd_vel")[0][0], "geometry_msgs/msg/TwistStamped")
        assert (cmd.twist.linear.x, cmd.twist.angular.z) == (0.25, -0.2)
    finally:
        face.close()
    assert wait_for(lambda: not seen.tokens), "tokens outlived the face"


def test_a_coordinator_face_publishes_target_goals_and_map_in_the_fleet_frame(pair):
    a, b = pair
    seen = Listener(b, domain=3)
    face = CoordinatorFace(a, Ros2Settings(enabled=True, domain_id=3))
    try:
        assert wait_for(lambda: len(seen.tokens) == 4)
        assert any(t.endswith("/NN/%/%fleet/follow_fleet") for t in seen.tokens)
        occ = np.zeros((40, 40))
        occ[30, 20] = 1.0  # centre (1.05, 0.05) m in the target frame (0.1 m cells, half = 2 m)
        target = Pose2D(5.0, 1.0, np.pi / 2)
        face.hand(PlanState(time.time(), target, np.array([[5.0, 0.0], [4.0, 1.0]]), occ, 0.1, 2.0))
        assert wait_for(lambda: all(seen.on(t) for t in ("target", "goals", "map")))
        t = messages.decode(seen.on("target")[0][0], "geometry_msgs/msg/PoseStamped")
        assert (t.header.frame_id, t.pose.position.x, t.pose.position.y) == ("fleet", 5.0, 1.0)
        goals = messages.decode(seen.on("goals")[0][0], "geometry_msgs/msg/PoseArray")
        assert [(p.position.x, p.position.y) for p in goals.poses] == [(5.0, 0.0), (4.0, 1.0)]
        assert yaw(goals.poses[0].orientation) == pytest.approx(np.pi / 2)  # faces the target
        grid = messages.decode(seen.on("map")[0][0], "nav_msgs/msg/OccupancyGrid")
        o = grid.info.origin
        cells = np.asarray(grid.data).reshape(grid.info.height, grid.info.width)
        iy, ix = np.argwhere(cells == 100)[0]
        # The cell's centre through the map's origin pose: 1.05 m ahead of the target (heading +y), 0.05 m
        # to its left (-x).
        th = yaw(o.orientation)
        cx, cy = (ix + 0.5) * 0.1, (iy + 0.5) * 0.1
        x = o.position.x + np.cos(th) * cx - np.sin(th) * cy
        y = o.position.y + np.sin(th) * cx + np.cos(th) * cy
        assert (x, y) == pytest.approx((5.0 - 0.05, 1.0 + 1.05), abs=1e-9)
    finally:
        face.close()


def test_the_courier_never_makes_the_loop_wait_and_keeps_only_the_newest_item():
    release, started, done = threading.Event(), threading.Event(), []

    def slow(item: int) -> None:
        started.set()
        release.wait(5.0)
        done.append(item)

    courier: Courier[int] = Courier(slow, "test-courier")
    courier.hand(0)
    assert started.wait(5.0)
    t0 = time.perf_counter()
    for i in range(1, 100):  # the worker is stuck in item 0
        courier.hand(i)
    assert time.perf_counter() - t0 < 0.5
    release.set()
    assert wait_for(lambda: courier.counts()["published"] == 2)
    courier.close()
    assert done == [0, 99]
    assert courier.counts()["dropped"] == 98
