"""The wire format's frame, and the FleetCommand body, without numpy (docs/protocol.md).

`msgs.wire` frames every message with these; the operator's command line encodes its command with
`encode_command` before anything that imports numpy has loaded, so an e-stop leaves sooner.
"""

from __future__ import annotations

import struct

MAGIC = b"SF"
VERSION = 4  # 2: FormationPlan.robot_positions; 3: RobotReport.rearms; 4: plan epoch, report estopped
HEADER = struct.Struct("<2sBBI")  # magic, version, type id, body length
FLEET_COMMAND = 7  # the type id of FleetCommand (msgs.wire.TYPE_IDS)
_COMMAND_HEAD = struct.Struct("<dBB")  # stamp, kind, robot_id length
_COMMAND_TAIL = struct.Struct("<dd")  # x, y


def frame(type_id: int, body: bytes) -> bytes:
    return HEADER.pack(MAGIC, VERSION, type_id, len(body)) + body


def command_body(stamp: float, kind: int, robot_id: str, x: float, y: float) -> bytes:
    rid = robot_id.encode("utf-8")
    if len(rid) > 255:
        raise ValueError(f"robot id longer than 255 bytes: {robot_id[:32]!r}...")
    return _COMMAND_HEAD.pack(stamp, kind, len(rid)) + rid + _COMMAND_TAIL.pack(x, y)


def encode_command(stamp: float, kind: int, robot_id: str = "", x: float = 0.0, y: float = 0.0) -> bytes:
    """A FleetCommand's payload, byte for byte what msgs.wire.encode writes (kind: CommandKind's value)."""
    return frame(FLEET_COMMAND, command_body(stamp, kind, robot_id, x, y))
