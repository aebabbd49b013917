"""The coordinator's view in Foxglove schemas: what an MCAP holds decodes back to the plan that was made,
and the live view advertises and sends the same channels."""

from __future__ import annotations

import base64
import json
import math
import os
import socket
import struct

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from fleet import foxglove_live
from fleet.core import FleetConfig, FleetCore
from fleet.recording import FleetLog, record
from msgs.messages import CommandKind, FleetCommand

NOW = 1_700_000_000.0
TARGET = (3.0, 0.0)


def protobuf_class(schema):
    """The message class of an MCAP protobuf schema (a serialized FileDescriptorSet)."""
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def read_mcap(path):
    """{topic: [(log_time, decoded message)]}: protobuf messages decoded, JSON ones parsed."""
    out: dict[str, list] = {}
    classes = {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                value = json.loads(msg.data)
            else:
                if schema.id not in classes:
                    classes[schema.id] = protobuf_class(schema)
                value = classes[schema.id].FromString(msg.data)
            out.setdefault(channel.topic, []).append((msg.log_time, value))
    return out


@pytest.fixture
def planned(scene):
    """A core that planned for two robots behind a standing target in a 5 m corridor."""
    def make(mode="potential"):
        core = FleetCore(FleetConfig(mode=mode))
        walls = scene.corridor(5.0)
        robots = np.array([[0.0, 1.0], [0.0, -1.0]])
        reports = scene.reports(NOW, robots, walls, (*TARGET, 0.0, 0.0))
        plan = core.step(reports, NOW)
        assert plan is not None
        return core, reports, plan
    return make


def recorded(tmp_path, core, reports, plan):
    fleet_log = FleetLog()
    path = tmp_path / "view.mcap"
    with record(fleet_log, path):
        fleet_log.reports(reports, NOW)
        fleet_log.plan(plan, core, NOW)
        fleet_log.command(FleetCommand(NOW, CommandKind.ESTOP, "r1"), NOW)
    return read_mcap(path)


def grid_cells(grid):
    """(rows, cols, 2) occupancy and cost, and the target-frame centre of every cell, by Foxglove's Grid
    convention: cell (row, col) spans pose.position + (col, row) * cell_size."""
    cols = grid.column_count
    rows = len(grid.data) // grid.row_stride
    values = np.frombuffer(grid.data, np.float32).reshape(rows, cols, 2)
    cx = grid.pose.position.x + (np.arange(cols) + 0.5) * grid.cell_size.x
    cy = grid.pose.position.y + (np.arange(rows) + 0.5) * grid.cell_size.y
    return values, *np.meshgrid(cx, cy)


def test_the_field_grid_puts_the_corridor_walls_where_they_are_in_the_target_frame(tmp_path, planned):
    core, reports, plan = planned()
    grid = recorded(tmp_path, core, reports, plan)["/field"][0][1]
    assert grid.frame_id == "target" and [f.name for f in grid.fields] == ["occupancy", "cost"]
    values, x, y = grid_cells(grid)
    occupied = values[..., 0] > 0
    assert occupied.sum() > 50
    # The target stands at (3, 0) heading +x (away from the robots): the walls y = +-2.5 m stay at y = +-2.5.
    res = grid.cell_size.x
    assert np.all(np.abs(np.abs(y[occupied]) - 2.5) <= res), "occupied cells off the walls"
    cost = values[..., 1]
    assert np.all(np.isnan(cost[occupied])), "a goal may not be placed on a wall"
    r = np.hypot(x, y)
    band = (r >= core.cfg.field.comfort_min) & (r <= core.cfg.field.comfort_max) & ~occupied
    assert np.isfinite(cost[band]).any()


def test_scans_poses_target_and_goals_decode_to_what_was_planned(tmp_path, planned):
    core, reports, plan = planned()
    topics = recorded(tmp_path, core, reports, plan)
    for report in reports:
        cloud = topics[f"/robots/{report.robot_id}/scan"][0][1]
        assert cloud.frame_id == "fleet" and cloud.point_stride == 12
        xyz = np.frombuffer(cloud.data, np.float32).reshape(-1, 3)
        np.testing.assert_array_equal(xyz[:, :2], report.scan_points)
        pose = topics[f"/robots/{report.robot_id}/pose"][0][1].pose
        assert (pose.position.x, pose.position.y) == (report.pose.x, report.pose.y)
        assert cloud.timestamp.seconds + cloud.timestamp.nanos * 1e-9 == pytest.approx(report.stamp, abs=1e-6)
    target = topics["/target"][0][1].pose
    assert (target.position.x, target.position.y) == pytest.approx(TARGET, abs=0.05)
    heading = 2.0 * math.atan2(target.orientation.z, target.orientation.w)
    assert heading == pytest.approx(core.last.target_pose.theta)
    goals = topics["/goals"][0][1]
    decoded = np.array([[p.position.x, p.position.y] for p in goals.poses])
    np.testing.assert_allclose(decoded, plan.goals)
    for p, g in zip(goals.poses, decoded, strict=True):  # each goal faces the target
        facing = 2.0 * math.atan2(p.orientation.z, p.orientation.w)
        assert facing == pytest.approx(math.atan2(target.position.y - g[1], target.position.x - g[0]))
    recorded_plan = topics["/plan"][0][1]
    assert recorded_plan["robot_ids"] == list(plan.robot_ids) and recorded_plan["seq"] == plan.seq
    assert topics["/commands"][0][1] == {"stamp": NOW, "kind": "ESTOP", "robot_id": "r1", "x": 0.0, "y": 0.0}
    frames = {t.child_frame_id for _, m in topics["/tf"] for t in m.transforms}
    assert frames == {"r0/base_link", "r1/base_link", "target"}


def test_a_baseline_plan_records_the_map_without_a_field(tmp_path, planned):
    core, reports, plan = planned("fixed")
    values, _, _ = grid_cells(recorded(tmp_path, core, reports, plan)["/field"][0][1])
    assert (values[..., 0] > 0).any() and np.isnan(values[..., 1]).all()


class WebSocket:
    """The few RFC 6455 frames a test needs (no client library is a dependency of this project)."""

    def __init__(self, port: int, protocol: str = "foxglove.sdk.v1") -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {protocol}\r\n\r\n").encode())
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            self.buf += self.sock.recv(4096)
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 101"), head

    def _need(self, n: int) -> None:
        while len(self.buf) < n:
            self.buf += self.sock.recv(65536)

    def recv(self) -> tuple[int, bytes]:
        self._need(2)
        opcode, n, off = self.buf[0] & 0x0F, self.buf[1] & 0x7F, 2
        if n == 126:
            self._need(4)
            n, off = struct.unpack(">H", self.buf[2:4])[0], 4
        elif n == 127:
            self._need(10)
            n, off = struct.unpack(">Q", self.buf[2:10])[0], 10
        self._need(off + n)
        payload, self.buf = self.buf[off:off + n], self.buf[off + n:]
        return opcode, payload

    def send_text(self, text: str) -> None:
        data, mask = text.encode(), os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
        header = bytes([0x81, 0x80 | 126]) + struct.pack(">H", len(data)) if len(data) > 125 \
            else bytes([0x81, 0x80 | len(data)])
        self.sock.sendall(header + mask + masked)

    def close(self) -> None:
        self.sock.close()


def test_the_live_view_advertises_the_recording_channels_and_streams_the_goals(planned):
    core, reports, plan = planned()
    fleet_log = FleetLog()
    fleet_log.plan(plan, core, NOW)  # channels exist once logged to
    fleet_log.reports(reports, NOW)
    server = foxglove_live.serve(fleet_log, port=0)
    ws = WebSocket(server.port)
    try:
        info = json.loads(ws.recv()[1])
        assert info["op"] == "serverInfo"
        channels = {}
        while not {"/field", "/goals", "/robots/r0/scan"} <= set(channels):
            msg = json.loads(ws.recv()[1])
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        assert channels["/field"]["schemaName"] == "foxglove.Grid"
        assert channels["/robots/r0/scan"]["schemaName"] == "foxglove.PointCloud"
        goals = channels["/goals"]
        ws.send_text(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": goals["id"]}]}))
        ws.sock.settimeout(0.1)
        for _ in range(100):  # the subscription is taken up asynchronously: log until a message comes back
            fleet_log.plan(plan, core, NOW)
            try:
                opcode, payload = ws.recv()
            except TimeoutError:
                continue
            if opcode == 0x2 and payload[0] == 0x01:  # binary messageData: op, subscription id, time, message
                sub_id, = struct.unpack("<I", payload[1:5])
                break
        else:
            pytest.fail("no message on the subscribed channel")
        assert sub_id == 7
        schema = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(goals["schema"]))
        pool = descriptor_pool.DescriptorPool()
        for fd in schema.file:
            pool.Add(fd)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.PosesInFrame"))
        live = cls.FromString(payload[13:])
        np.testing.assert_allclose([[p.position.x, p.position.y] for p in live.poses], plan.goals)
    finally:
        ws.close()
        server.stop()
