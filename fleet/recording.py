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

Message log times are the coordinator's UNIX time of the cycle; each message's own timestamp is the stamp of
the data (the report's scan time, the plan's time).
"""

from __future__ import annotations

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
from foxglove.mcap import MCAPWriter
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

from fleet.core import FleetCore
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
    call it from the coordinator's loop only."""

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
            xy = np.asarray(r.scan_points, dtype=np.float32).reshape(-1, 2)
            xyz = np.concatenate([xy, np.zeros((len(xy), 1), np.float32)], axis=1)
            self._scans[r.robot_id].log(
                PointCloud(timestamp=stamp, frame_id=FLEET_FRAME, pose=_pose(0.0, 0.0, 0.0), point_stride=12,
                           fields=_fields("x", "y", "z"), data=np.ascontiguousarray(xyz).tobytes()),
                log_time=_ns(now))
            pose = _pose(r.pose.x, r.pose.y, r.pose.theta)
            self._poses[r.robot_id].log(PoseInFrame(timestamp=stamp, frame_id=FLEET_FRAME, pose=pose),
                                        log_time=_ns(now))
            transforms.append(_transform(stamp, robot_frame(r.robot_id), r.pose))
        if transforms:
            self._tf.log(FrameTransforms(transforms=transforms), log_time=_ns(now))

    def plan(self, plan: FormationPlan, core: FleetCore, now: float) -> None:
        """The plan `core` just made (its `last` snapshot): target, goals, the field grid and the plan."""
        snap = core.last
        stamp = Timestamp.from_epoch_secs(plan.stamp)
        tp = snap.target_pose
        self._tf.log(FrameTransforms(transforms=[_transform(stamp, TARGET_FRAME, tp)]), log_time=_ns(now))
        self._target.log(PoseInFrame(timestamp=stamp, frame_id=FLEET_FRAME, pose=_pose(tp.x, tp.y, tp.theta)),
                         log_time=_ns(now))
        goals = np.asarray(plan.goals, dtype=np.float64).reshape(-1, 2)
        poses = [_pose(float(gx), float(gy), math.atan2(tp.y - gy, tp.x - gx)) for gx, gy in goals]
        self._goals.log(PosesInFrame(timestamp=stamp, frame_id=FLEET_FRAME, poses=poses), log_time=_ns(now))
        self._field.log(field_grid(core, stamp), log_time=_ns(now))
        self._plan.log({"stamp": plan.stamp, "seq": plan.seq, "mode": plan.mode,
                        "robot_ids": list(plan.robot_ids), "goals": goals.tolist()}, log_time=_ns(now))

    def status(self, status: dict[str, Any], now: float) -> None:
        self._status.log(status, log_time=_ns(now))

    def command(self, command: FleetCommand, now: float) -> None:
        self._commands.log({"stamp": command.stamp, "kind": command.kind.name, "robot_id": command.robot_id,
                            "x": command.x, "y": command.y}, log_time=_ns(now))


def _transform(stamp: Timestamp, child: str, pose: Pose2D) -> FrameTransform:
    return FrameTransform(timestamp=stamp, parent_frame_id=FLEET_FRAME, child_frame_id=child,
                          translation=Vector3(x=pose.x, y=pose.y, z=0.0), rotation=_yaw(pose.theta))


def field_grid(core: FleetCore, stamp: Timestamp) -> Grid:
    """The last plan's target-centred map as a foxglove.Grid in the target frame: rows along y, columns
    along x, the grid's corner at (-half, -half)."""
    snap = core.last
    grid = core.map.grid
    occupancy = np.asarray(snap.occupancy, dtype=np.float32)
    if snap.field is not None:
        cost = core.field.cost_grid(snap.field, snap.points).astype(np.float32)
    else:
        cost = np.full_like(occupancy, np.nan)
    # Our arrays are [ix, iy]; Foxglove's Grid is row-major with rows along y: transpose.
    cells = np.ascontiguousarray(np.stack([occupancy.T, cost.T], axis=-1), dtype=np.float32)
    return Grid(timestamp=stamp, frame_id=TARGET_FRAME, pose=_pose(-grid.half, -grid.half, 0.0),
                column_count=grid.cells, cell_size=Vector2(x=grid.resolution, y=grid.resolution),
                row_stride=8 * grid.cells, cell_stride=8, fields=_fields("occupancy", "cost"),
                data=cells.tobytes())


def record(log: FleetLog, path: str | Path, overwrite: bool = False) -> MCAPWriter:
    """Write everything `log` logs to the MCAP file `path` from now on. Close the writer to finish the file
    (its summary and index are written then)."""
    return foxglove.open_mcap(Path(path), allow_overwrite=overwrite, context=log.context)
