"""Versioned binary wire codec for every message (specified byte for byte in docs/protocol.md).

    header (8 bytes): magic b"SF" | version u8 | type u8 | body_length u32     (all little-endian)
    body:             the message's fields in declaration order, see docs/protocol.md

`decode` checks the magic, version, type, exact length, a size cap, enum values, finiteness and shapes, then
every value's physical range (msgs.validate), and raises `DecodeError` with a message that says what was
wrong and `field` naming where. It never raises anything else.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from msgs import validate
from msgs.errors import DecodeError
from msgs.framing import FLEET_COMMAND, HEADER, MAGIC, VERSION, command_body, frame
from msgs.geometry import Pose2D
from msgs.messages import (
    CommandKind,
    FleetCommand,
    FormationPlan,
    LaserScan,
    Odometry,
    RobotMode,
    RobotReport,
    TargetEstimate,
    TargetStatus,
    WheelState,
)

MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB: a 100-robot plan or a 4096-beam scan fit many times over
MAX_STRING_BYTES = 255
MAX_ARRAY_LEN = 65536

TYPE_IDS: dict[type, int] = {
    LaserScan: 1,
    WheelState: 2,
    Odometry: 3,
    TargetEstimate: 4,
    RobotReport: 5,
    FormationPlan: 6,
    FleetCommand: FLEET_COMMAND,
}
_TYPES = {v: k for k, v in TYPE_IDS.items()}
# the f64 fields at the head of a LaserScan and a TargetEstimate body, in wire order (docs/protocol.md)
_SCAN_SCALARS = (
    "stamp", "angle_min", "angle_increment", "range_min", "range_max", "time_increment", "scan_time"
)
_TARGET_SCALARS = ("stamp", "x", "y", "vx", "vy")
_TARGET_FIELDS = tuple(f"target.{f}" for f in _TARGET_SCALARS)
_COVARIANCE_FIELDS = tuple(f"target.covariance[{i}]" for i in range(16))
_F64S = {n: struct.Struct(f"<{n}d") for n in (3, 5, 16)}  # the f64 runs that decode reads at once


class _Writer:
    def __init__(self) -> None:
        self.parts: list[bytes] = []

    def f64(self, *values: float) -> None:
        self.parts.append(struct.pack(f"<{len(values)}d", *values))

    def u8(self, v: int) -> None:
        self.parts.append(struct.pack("<B", v))

    def u32(self, v: int) -> None:
        self.parts.append(struct.pack("<I", v))

    def u64(self, v: int) -> None:
        self.parts.append(struct.pack("<Q", v))

    def string(self, s: str) -> None:
        b = s.encode("utf-8")
        if len(b) > MAX_STRING_BYTES:
            raise ValueError(f"string longer than {MAX_STRING_BYTES} bytes: {s[:32]!r}...")
        self.u8(len(b))
        self.parts.append(b)

    def array(self, a: np.ndarray, dtype: str, cols: int = 1) -> None:
        arr = np.ascontiguousarray(a, dtype=dtype).reshape(-1)
        if cols > 1 and arr.size % cols:
            raise ValueError(f"array of {arr.size} values is not a multiple of {cols} columns")
        rows = arr.size // cols
        if rows > MAX_ARRAY_LEN:
            raise ValueError(f"array of {rows} rows exceeds {MAX_ARRAY_LEN}")
        self.u32(rows)
        self.parts.append(arr.tobytes())

    def bytes(self) -> bytes:
        return b"".join(self.parts)


class _Reader:
    def __init__(self, buf: bytes, what: str) -> None:
        self.buf = memoryview(buf)
        self.pos = 0
        self.what = what

    def _take(self, n: int, field: str) -> memoryview:
        if self.pos + n > len(self.buf):
            raise DecodeError(f"{self.what}: truncated at {field} (need {n} bytes at offset {self.pos}, "
                              f"have {len(self.buf) - self.pos})", field)
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def f64(self, field: str, finite: bool = True) -> float:
        (v,) = struct.unpack("<d", self._take(8, field))
        if finite and not math.isfinite(v):
            raise DecodeError(f"{self.what}: {field} is not finite ({v})", field)
        return v

    def f64s(self, fields: tuple[str, ...]) -> tuple[float, ...]:
        """`f64` for consecutive finite fields, in one unpack; the same errors, naming the first bad field."""
        n = len(fields)
        if self.pos + 8 * n > len(self.buf):
            return tuple(self.f64(f) for f in fields)  # raises at the field that is cut off
        values = _F64S[n].unpack_from(self.buf, self.pos)
        if not all(map(math.isfinite, values)):
            bad = next(i for i, v in enumerate(values) if not math.isfinite(v))
            raise DecodeError(f"{self.what}: {fields[bad]} is not finite ({values[bad]})", fields[bad])
        self.pos += 8 * n
        return values

    def u8(self, field: str) -> int:
        return self._take(1, field)[0]

    def u32(self, field: str) -> int:
        (v,) = struct.unpack("<I", self._take(4, field))
        return v

    def u64(self, field: str) -> int:
        (v,) = struct.unpack("<Q", self._take(8, field))
        return v

    def flag(self, field: str) -> bool:
        v = self.u8(field)
        if v not in (0, 1):
            raise DecodeError(f"{self.what}: {field}={v} must be 0 or 1", field)
        return v == 1

    def string(self, field: str) -> str:
        n = self.u8(field)
        try:
            return bytes(self._take(n, field)).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DecodeError(f"{self.what}: {field} is not valid UTF-8", field) from exc

    def enum(self, cls, field: str):
        v = self.u8(field)
        try:
            return cls(v)
        except ValueError as exc:
            raise DecodeError(f"{self.what}: {field}={v} is not a valid {cls.__name__}", field) from exc

    def array(self, dtype: str, field: str, cols: int = 1, allow_posinf: bool = False) -> np.ndarray:
        rows = self.u32(field)
        if rows > MAX_ARRAY_LEN:
            raise DecodeError(f"{self.what}: {field} has {rows} rows, more than {MAX_ARRAY_LEN}", field)
        itemsize = np.dtype(dtype).itemsize
        raw = self._take(rows * cols * itemsize, field)
        arr = np.frombuffer(raw, dtype=dtype).astype(dtype.lstrip("<"), copy=True)
        bad = np.isnan(arr) | (np.isinf(arr) & ~(allow_posinf & (arr > 0)))
        if bad.any():
            raise DecodeError(f"{self.what}: {field} holds {int(bad.sum())} non-finite value(s)", field)
        return arr.reshape(rows, cols) if cols > 1 else arr

    def end(self) -> None:
        if self.pos != len(self.buf):
            raise DecodeError(f"{self.what}: {len(self.buf) - self.pos} trailing byte(s)", "body_length")


# --- per-message bodies -------------------------------------------------------------------------------------

def _w_target(w: _Writer, m: TargetEstimate) -> None:
    w.f64(m.stamp, m.x, m.y, m.vx, m.vy)
    w.f64(*np.asarray(m.covariance, dtype=np.float64).reshape(16))
    w.u8(int(m.status))
    w.string(m.frame_id)


def _r_target(r: _Reader) -> TargetEstimate:
    stamp, x, y, vx, vy = r.f64s(_TARGET_FIELDS)
    cov = np.array(r.f64s(_COVARIANCE_FIELDS)).reshape(4, 4)
    status = r.enum(TargetStatus, "target.status")
    return TargetEstimate(stamp, x, y, vx, vy, cov, status, r.string("target.frame_id"))


def _w_pose(w: _Writer, p: Pose2D) -> None:
    w.f64(p.x, p.y, p.theta)


def _r_pose(r: _Reader, name: str) -> Pose2D:
    return Pose2D(*r.f64s((f"{name}.x", f"{name}.y", f"{name}.theta")))


def _write_body(w: _Writer, m) -> None:
    if isinstance(m, LaserScan):
        w.f64(*(getattr(m, f) for f in _SCAN_SCALARS))
        w.string(m.frame_id)
        w.array(m.ranges, "<f4")
        w.array(m.intensities, "<f4")
    elif isinstance(m, WheelState):
        w.f64(m.stamp, m.left_position, m.right_position, m.left_velocity, m.right_velocity)
    elif isinstance(m, Odometry):
        w.f64(m.stamp)
        _w_pose(w, m.pose)
        w.f64(m.v, m.w)
    elif isinstance(m, TargetEstimate):
        _w_target(w, m)
    elif isinstance(m, RobotReport):
        w.string(m.robot_id)
        w.f64(m.stamp)
        _w_pose(w, m.pose)
        w.f64(m.v, m.w)
        w.u8(int(m.mode))
        w.u8(0 if m.target is None else 1)
        if m.target is not None:
            _w_target(w, m.target)
        w.array(m.scan_points, "<f4", cols=2)
        w.string(m.safety_reason)
        w.u8(len(m.faults))
        for f in m.faults:
            w.string(f)
        w.u32(m.rearms)
        w.u8(1 if m.estopped else 0)
    elif isinstance(m, FormationPlan):
        w.f64(m.stamp)
        w.u32(m.seq)
        w.string(m.mode)
        _w_target(w, m.target)
        if len(m.robot_ids) != len(m.goals):
            raise ValueError("FormationPlan: robot_ids and goals differ in length")
        w.u32(len(m.robot_ids))
        for rid in m.robot_ids:
            w.string(rid)
        w.array(m.goals, "<f8", cols=2)
        w.array(m.robot_positions, "<f8", cols=2)
        w.u64(m.epoch)
    elif isinstance(m, FleetCommand):
        w.parts.append(command_body(m.stamp, int(m.kind), m.robot_id, m.x, m.y))
    else:
        raise TypeError(f"no wire format for {type(m).__name__}")


def _read_body(r: _Reader, kind: type):
    if kind is LaserScan:
        s, amin, ainc, rmin, rmax, tinc, st = (r.f64(n) for n in _SCAN_SCALARS)
        frame = r.string("frame_id")
        ranges = r.array("<f4", "ranges", allow_posinf=True)
        intens = r.array("<f4", "intensities")
        if intens.size not in (0, ranges.size):
            raise DecodeError(f"LaserScan: {intens.size} intensities for {ranges.size} ranges", "intensities")
        if not (0.0 <= rmin < rmax):
            raise DecodeError(f"LaserScan: range_min {rmin} / range_max {rmax} are not 0 <= min < max",
                              "range_min")
        if (ranges < 0).any():
            raise DecodeError("LaserScan: negative range", "ranges")
        return LaserScan(s, amin, ainc, rmin, rmax, ranges, intens, tinc, st, frame)
    if kind is WheelState:
        return WheelState(*(r.f64(n) for n in ("stamp", "left_position", "right_position",
                                                 "left_velocity", "right_velocity")))
    if kind is Odometry:
        stamp = r.f64("stamp")
        pose = _r_pose(r, "pose")
        return Odometry(stamp, pose, r.f64("v"), r.f64("w"))
    if kind is TargetEstimate:
        return _r_target(r)
    if kind is RobotReport:
        rid = r.string("robot_id")
        stamp = r.f64("stamp")
        pose = _r_pose(r, "pose")
        v, w = r.f64("v"), r.f64("w")
        mode = r.enum(RobotMode, "mode")
        target = _r_target(r) if r.flag("has_target") else None
        points = r.array("<f4", "scan_points", cols=2)
        reason = r.string("safety_reason")
        faults = tuple(r.string(f"faults[{i}]") for i in range(r.u8("fault_count")))
        rearms = r.u32("rearms")
        return RobotReport(rid, stamp, pose, v, w, mode, target, points, reason, faults, rearms,
                           r.flag("estopped"))
    if kind is FormationPlan:
        stamp = r.f64("stamp")
        seq = r.u32("seq")
        mode = r.string("mode")
        target = _r_target(r)
        n = r.u32("robot_count")
        if n > MAX_ARRAY_LEN:
            raise DecodeError(f"FormationPlan: robot_count {n} exceeds {MAX_ARRAY_LEN}", "robot_count")
        ids = tuple(r.string(f"robot_ids[{i}]") for i in range(n))
        goals = r.array("<f8", "goals", cols=2)
        if len(goals) != n:
            raise DecodeError(f"FormationPlan: {len(goals)} goals for {n} robots", "goals")
        positions = r.array("<f8", "robot_positions", cols=2)
        return FormationPlan(stamp, seq, mode, target, ids, goals.reshape(n, 2), positions.reshape(-1, 2),
                             r.u64("epoch"))
    if kind is FleetCommand:
        stamp = r.f64("stamp")
        cmd = r.enum(CommandKind, "kind")
        return FleetCommand(stamp, cmd, r.string("robot_id"), r.f64("x"), r.f64("y"))
    raise DecodeError(f"no decoder for {kind.__name__}", "type")


def encode(message) -> bytes:
    """Message -> bytes. TypeError for an unknown type; ValueError for a message that cannot be sent."""
    type_id = TYPE_IDS.get(type(message))
    if type_id is None:
        raise TypeError(f"no wire format for {type(message).__name__}")
    w = _Writer()
    _write_body(w, message)
    body = w.bytes()
    if HEADER.size + len(body) > MAX_MESSAGE_BYTES:
        raise ValueError(f"{type(message).__name__} of {len(body)} bytes exceeds the {MAX_MESSAGE_BYTES} cap")
    return frame(type_id, body)


def decode(payload: bytes | bytearray | memoryview, expect: type | None = None,
           limits: validate.Limits = validate.DEFAULT_LIMITS):
    """bytes -> a validated message. Raises DecodeError (only) for anything malformed or out of `limits`
    (msgs.validate), with `field` naming the field at fault; `expect` pins the message type."""
    buf = bytes(payload)
    if len(buf) > MAX_MESSAGE_BYTES:
        raise DecodeError(f"payload of {len(buf)} bytes exceeds the {MAX_MESSAGE_BYTES} cap", "body_length")
    if len(buf) < HEADER.size:
        raise DecodeError(f"payload of {len(buf)} bytes is shorter than the {HEADER.size}-byte header",
                          "header")
    magic, version, type_id, length = HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise DecodeError(f"bad magic {magic!r}, expected {MAGIC!r}", "magic")
    if version != VERSION:
        raise DecodeError(f"unsupported wire version {version}, this build speaks {VERSION}", "version")
    kind = _TYPES.get(type_id)
    if kind is None:
        raise DecodeError(f"unknown message type {type_id}", "type")
    if expect is not None and kind is not expect:
        raise DecodeError(f"expected {expect.__name__}, got {kind.__name__}", "type", "wrong_type")
    if length != len(buf) - HEADER.size:
        have = len(buf) - HEADER.size
        raise DecodeError(f"{kind.__name__}: header says {length} body bytes, payload has {have}",
                          "body_length")
    r = _Reader(buf[HEADER.size:], kind.__name__)
    msg = _read_body(r, kind)
    r.end()
    return validate.check(msg, limits)
