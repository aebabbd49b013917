"""Everything the coordinator sees and decides, as Foxglove messages, into MCAP (`follow-fleet run --record`).

`FleetLog` turns reports, plans and commands into well-known Foxglove schemas on one `foxglove.Context`. Its
sinks are an MCAP file (`record`, below) and a live WebSocket (fleet/foxglove_live.py): the same channels
either way, so a recording replays in Foxglove exactly as the live view looked. The foxglove-sdk writes the
MCAP itself (protobuf-encoded Foxglove schemas, zstd chunks, indexed); the `mcap` package reads it back.

    /robots/<id>/scan   foxglove.PointCloud     the report's decimated scan points (x, y, z=0), frame fleet
    /robots/<id>/pose   foxglove.PoseInFrame    the robot's pose, frame fleet
    /target             foxglove.PoseInFrame    the planned target pose (fused position, plan heading), fleet
    /goals              foxglove.PosesInFrame   one goal per planned robot in /plan's order, facing the target
    /field              foxglove.Grid           target-centred map, frame target: fields occupancy [0, 1] and
                                                cost = F_ro + F_ra + F_a (NaN where no goal may go, and
                                                everywhere in the baseline modes)
    /tf                 foxglove.FrameTransforms fleet -> <id> for each reporting robot, fleet -> target
    /plan               JSON                    stamp, seq, mode, robot_ids, goals [[x, y] m], fleet frame
    /status             JSON                    the status snapshot of fleet.operator, once per cycle
    /commands           JSON                    every FleetCommand seen on sf/<fleet>/cmd

`Ros2Log` writes the same view with ROS 2 schemas (ros2msg + CDR via ros2face.messages, `[ros2] record`) for
`ros2 bag` and Foxglove's ROS 2 panels; the field's cost has no ROS 2 type (docs/ros2.md lists the topics).

Log times are the coordinator's UNIX time of the cycle; a message's own timestamp is its data's stamp. A
message is built only for a channel some sink listens to. The coordinator calls this from its recording thread
(fleet.record_queue), never from the planning thread.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    FrameTransformsChannel,
    GridChannel,
    PointCloudChannel,
    PoseInFrameChannel,
    PosesInFrameChannel,
)
from foxglove.mcap import MCAPWriteOptions, MCAPWriter
from foxglove.messages import (
    FrameTransform,
    FrameTransforms,
    Grid,
    PackedElementField,
    PackedElementFieldNumericType,
    PointCloud,
    Pose,
    PoseInFrame,
    PosesInFrame,
    Quaternion,
    Timestamp,
    Vector2,
    Vector3,
)
from mcap.writer import CompressionType, Writer

from fleet.core import FleetCore, PlanSnapshot
from fleet.potential_field import PotentialField
from msgs.geometry import Pose2D
from msgs.messages import FleetCommand, FormationPlan, RobotReport

FLEET_FRAME = "fleet"
TARGET_FRAME = "target"
_F32 = PackedElementFieldNumericType.Float32


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _yaw(theta: float) -> Quaternion:
    # A rotation by theta about z as a unit quaternion: (0, 0, sin(theta/2), cos(theta/2)).
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _pose(x: float, y: float, theta: float) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=0.0), orientation=_yaw(theta))


def _fields(*names: str) -> list[PackedElementField]:
    return [PackedElementField(name=n, offset=4 * i, type=_F32) for i, n in enumerate(names)]


def robot_frame(robot_id: str) -> str:
    return f"{robot_id}/base_link"


class FleetLog:
    """The coordinator's view as Foxglove channels on `context` (a new one by default). Not thread-safe:
    call it from one thread at a time."""

    def __init__(self, context: foxglove.Context | None = None) -> None:
        self.context = context if context is not None else foxglove.Context()
        ctx = self.context
        self._target = PoseInFrameChannel("/target", context=ctx)
        self._goals = PosesInFrameChannel("/goals", context=ctx)
        self._field = GridChannel("/field", context=ctx)
        self._tf = FrameTransformsChannel("/tf", context=ctx)
        self._plan = foxglove.Channel("/plan", context=ctx)
        self._status = foxglove.Channel("/status", context=ctx)
        self._commands = foxglove.Channel("/commands", context=ctx)
        self._scans: dict[str, PointCloudChannel] = {}
        self._poses: dict[str, PoseInFrameChannel] = {}

    def reports(self, reports: Iterable[RobotReport], now: float) -> None:
        """Each report's scan and pose (call with the reports that are new since the last cycle)."""
        transforms = []
        for r in reports:
            if r.robot_id not in self._scans:
                ctx = self.context
                self._scans[r.robot_id] = PointCloudChannel(f"/robots/{r.robot_id}/scan", context=ctx)
                self._poses[r.robot_id] = PoseInFrameChannel(f"/robots/{r.robot_id}/pose", context=ctx)
            stamp = Timestamp.from_epoch_secs(r.stamp)
            scans = self._scans[r.robot_id]
            if scans.has_sinks():
                xy = np.asarray(r.scan_points, dtype=np.float32).reshape(-1, 2)
                xyz = np.zeros((len(xy), 3), np.float32)
                xyz[:, :2] = xy
                scans.log(PointCloud(timestamp=stamp, frame_id=FLEET_FRAME, pose=_pose(0.0, 0.0, 0.0),
                                     point_stride=12, fields=_fields("x", "y", "z"), data=xyz.tobytes()),
                          log_time=_ns(now))
            poses = self._poses[r.robot_id]
            if poses.has_sinks():
                poses.log(PoseInFrame(timestamp=stamp, frame_id=FLEET_FRAME,
                                      pose=_pose(r.pose.x, r.pose.y, r.pose.theta)), log_time=_ns(now))
            transforms.append((stamp, robot_frame(r.robot_id), r.pose))
        if transforms and self._tf.has_sinks():
            self._tf.log(FrameTransforms(transforms=[_transform(*t) for t in transforms]), log_time=_ns(now))

    def plan(self, plan: FormationPlan, core: FleetCore, now: float) -> None:
        """The plan `core` just made: `plan_from` its `last` snapshot and its field. Call it on the thread
        that owns `core`, before its next step."""
        self.plan_from(plan, core.last, core.field, now)

    def plan_from(self, plan: FormationPlan, snap: PlanSnapshot, field: PotentialField, now: float) -> None:
        """The plan made from `snap` (FleetCore.last) with `field` (FleetCore.field): target, goals, the field
        grid and the plan."""
        stamp = Timestamp.from_epoch_secs(plan.stamp)
        tp = snap.target_pose
        if self._tf.has_sinks():
            self._tf.log(FrameTransforms(transforms=[_transform(stamp, TARGET_FRAME, tp)]), log_time=_ns(now))
        if self._target.has_sinks():
            self._target.log(PoseInFrame(timestamp=stamp, frame_id=FLEET_FRAME,
                                         pose=_pose(tp.x, tp.y, tp.theta)), log_time=_ns(now))
        goals = np.asarray(plan.goals, dtype=np.float64).reshape(-1, 2)
        if self._goals.has_sinks():
            poses = [_pose(float(gx), float(gy), math.atan2(tp.y - gy, tp.x - gx)) for gx, gy in goals]
            self._goals.log(PosesInFrame(timestamp=stamp, frame_id=FLEET_FRAME, poses=poses),
                            log_time=_ns(now))
        if self._field.has_sinks():
            self._field.log(field_grid(snap, field, stamp), log_time=_ns(now))
        if self._plan.has_sinks():
            self._plan.log({"stamp": plan.stamp, "seq": plan.seq, "mode": plan.mode,
                            "robot_ids": list(plan.robot_ids), "goals": goals.tolist()}, log_time=_ns(now))

    def status(self, status: dict[str, Any], now: float) -> None:
        if self._status.has_sinks():
            self._status.log(status, log_time=_ns(now))

    def command(self, command: FleetCommand, now: float) -> None:
        if self._commands.has_sinks():
            self._commands.log({"stamp": command.stamp, "kind": command.kind.name,
                                "robot_id": command.robot_id, "x": command.x, "y": command.y},
                               log_time=_ns(now))


def _transform(stamp: Timestamp, child: str, pose: Pose2D) -> FrameTransform:
    return FrameTransform(timestamp=stamp, parent_frame_id=FLEET_FRAME, child_frame_id=child,
                          translation=Vector3(x=pose.x, y=pose.y, z=0.0), rotation=_yaw(pose.theta))


def field_grid(snap: PlanSnapshot, field: PotentialField, stamp: Timestamp) -> Grid:
    """The target-centred map of the plan made from `snap` with `field`, as a foxglove.Grid in the target
    frame: rows along y, columns along x, the grid's corner at (-half, -half)."""
    grid = field.grid
    n = grid.cells
    # Our arrays are [ix, iy]; Foxglove's Grid is row-major with rows along y: transposed into the cells.
    cells = np.empty((n, n, 2), dtype=np.float32)
    cells[..., 0] = snap.occupancy.T
    cells[..., 1] = np.nan if snap.field is None else field.cost_grid(snap.field, snap.points).T
    return Grid(timestamp=stamp, frame_id=TARGET_FRAME, pose=_pose(-grid.half, -grid.half, 0.0),
                column_count=n, cell_size=Vector2(x=grid.resolution, y=grid.resolution),
                row_stride=8 * n, cell_stride=8, fields=_fields("occupancy", "cost"), data=cells.tobytes())


def record(log: FleetLog, path: str | Path, overwrite: bool = False) -> MCAPWriter:
    """Write everything `log` logs to the MCAP file `path` from now on. Close the writer to finish the file
    (its summary and index are written then).

    Chunks are zstd level 1, compressed on the thread that logs (the recording's own). Against the default,
    level 3 on a pool of worker threads, that saves a fifth to a third of the recording's CPU (0.4-0.6 ms a
    cycle of 3 robots) for 8 % more bytes (26 kB instead of 24 kB a cycle)."""
    return foxglove.open_mcap(Path(path), allow_overwrite=overwrite, context=log.context,
                              writer_options=MCAPWriteOptions(compression_level=1, compression_threads=0))


def ros2_path(path: str | Path) -> Path:
    """Where `ros2.record = "both"` puts the ROS 2 file: run.mcap -> run.ros2.mcap."""
    path = Path(path)
    return path.with_name(f"{path.stem}.ros2{path.suffix or '.mcap'}")


class Ros2Log:
    """FleetLog's calls, written with ROS 2 schemas into the new MCAP file `path` (never overwritten).
    Call `close()` to finish the file. Not thread-safe: call it from one thread at a time."""

    def __init__(self, path: str | Path) -> None:
        from ros2face import messages  # rosbags, with the `fleet` extra

        self._m = messages
        self._file = Path(path).open("xb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="socialfollow")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._closed = False

    def _write(self, topic: str, msg: object, log_time: float, publish_time: float) -> None:
        ros_type = msg.__msgtype__
        channel = self._channels.get(topic)
        if channel is None:
            schema = self._schemas.get(ros_type)
            if schema is None:
                t = self._m.ros_type(ros_type)
                schema = self._writer.register_schema(t.name, "ros2msg", t.schema.encode())
                self._schemas[ros_type] = schema
            channel = self._writer.register_channel(topic, "cdr", schema)
            self._channels[topic] = channel
        self._writer.add_message(channel, _ns(log_time), self._m.cdr(msg), _ns(publish_time))

    def reports(self, reports: Iterable[RobotReport], now: float) -> None:
        m = self._m
        transforms = []
        for r in reports:
            prefix = f"/robots/{r.robot_id}"
            self._write(f"{prefix}/scan", m.point_cloud(r.stamp, FLEET_FRAME, r.scan_points), now, r.stamp)
            self._write(f"{prefix}/pose", m.pose_stamped(r.stamp, FLEET_FRAME, r.pose), now, r.stamp)
            transforms.append((r.stamp, FLEET_FRAME, robot_frame(r.robot_id), r.pose))
        if transforms:
            self._write("/tf", m.tf_message(transforms), now, max(t[0] for t in transforms))

    def plan_from(self, plan: FormationPlan, snap: PlanSnapshot, field: PotentialField, now: float) -> None:
        from ros2face.coordinator import goal_poses, map_origin

        m, tp, grid = self._m, snap.target_pose, field.grid
        t = plan.stamp
        self._write("/tf", m.tf_message([(t, FLEET_FRAME, TARGET_FRAME, tp)]), now, t)
        self._write("/target", m.pose_stamped(t, FLEET_FRAME, tp), now, t)
        self._write("/goals", m.pose_array(t, FLEET_FRAME, goal_poses(tp, plan.goals)), now, t)
        origin = map_origin(Pose2D(0.0, 0.0, 0.0), grid.half)
        occupancy = m.occupancy_grid(t, TARGET_FRAME, origin, grid.resolution, snap.occupancy)
        self._write("/field", occupancy, now, t)
        goals = np.asarray(plan.goals, dtype=np.float64).reshape(-1, 2).tolist()
        text = json.dumps({"stamp": plan.stamp, "seq": plan.seq, "mode": plan.mode,
                           "robot_ids": list(plan.robot_ids), "goals": goals})
        self._write("/plan", m.string(text), now, plan.stamp)

    def status(self, status: dict[str, Any], now: float) -> None:
        self._write("/status", self._m.string(json.dumps(status)), now, now)

    def command(self, command: FleetCommand, now: float) -> None:
        text = json.dumps({"stamp": command.stamp, "kind": command.kind.name, "robot_id": command.robot_id,
                           "x": command.x, "y": command.y})
        self._write("/commands", self._m.string(text), now, command.stamp)

    def close(self) -> None:
        """Write the summary and index and close the file. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()
