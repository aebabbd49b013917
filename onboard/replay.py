"""A robot's recorded inputs, cycle by cycle, for `follow-onboard bench --replay FILE`.

A replay file is gzip over: b"SFREPLAY1\\n", a u32-length-prefixed JSON header {"config": the robot's
OnboardConfig as a table, "source": where it was recorded}, then one record per control cycle: f64 now, u8
flags (1: wheel state, 2: plan), then u32-length-prefixed `msgs.wire` payloads of the LaserScan, the
WheelState and the FormationPlan when present. Messages go through the wire codec, so a replay is decoded and
validated like live traffic. `sim_hil` records one from a fast-fleet run (`follow-sim record-replay`).
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from msgs import wire
from msgs.config import from_mapping
from msgs.errors import DecodeError
from msgs.messages import FormationPlan, LaserScan, WheelState
from onboard.core import OnboardConfig

MAGIC = b"SFREPLAY1\n"
_LEN = struct.Struct("<I")
_CYCLE = struct.Struct("<dB")
SHIPPED_REPLAY = Path(__file__).resolve().parent / "replays" / "crowd-r0.sfreplay"


@dataclass(frozen=True, slots=True, eq=False)
class Cycle:
    """The inputs of one OnboardCore.step (the fleet target is the plan's, as the daemon passes it)."""

    now: float
    scan: LaserScan
    wheels: WheelState | None
    plan: FormationPlan | None


def _blob(data: bytes) -> bytes:
    return _LEN.pack(len(data)) + data


def write(path: str | Path, cfg: OnboardConfig, cycles: Iterable[Cycle], source: str) -> int:
    """Write `cycles` to `path`; the number written."""
    header = json.dumps({"config": dataclasses.asdict(cfg), "source": source}).encode()
    n = 0
    with gzip.open(path, "wb", compresslevel=9) as f:
        f.write(MAGIC + _blob(header))
        for c in cycles:
            flags = (1 if c.wheels is not None else 0) | (2 if c.plan is not None else 0)
            f.write(_CYCLE.pack(c.now, flags) + _blob(wire.encode(c.scan)))
            if c.wheels is not None:
                f.write(_blob(wire.encode(c.wheels)))
            if c.plan is not None:
                f.write(_blob(wire.encode(c.plan)))
            n += 1
    return n


class _Stream:
    def __init__(self, data: bytes, path: Path) -> None:
        self.data, self.pos, self.path = data, 0, path

    def take(self, n: int, what: str) -> bytes:
        if self.pos + n > len(self.data):
            raise DecodeError(f"{self.path}: cut off in {what} at byte {self.pos}")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def blob(self, what: str) -> bytes:
        (n,) = _LEN.unpack(self.take(_LEN.size, what))
        return self.take(n, what)


def read(path: str | Path) -> tuple[OnboardConfig, dict, Iterator[Cycle]]:
    """(the robot's config, the header, its cycles). DecodeError for a file that is not a valid replay."""
    path = Path(path)
    try:
        data = gzip.decompress(path.read_bytes())
    except (OSError, EOFError) as exc:
        raise DecodeError(f"{path}: not a gzip replay file: {exc}") from exc
    s = _Stream(data, path)
    if s.take(len(MAGIC), "the magic") != MAGIC:
        raise DecodeError(f"{path}: not a socialfollow replay (bad magic)")
    try:
        header = json.loads(s.blob("the header"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DecodeError(f"{path}: header is not JSON: {exc}") from exc
    cfg = from_mapping(OnboardConfig, header["config"])

    def cycles() -> Iterator[Cycle]:
        while s.pos < len(s.data):
            now, flags = _CYCLE.unpack(s.take(_CYCLE.size, "a cycle"))
            scan = wire.decode(s.blob("a scan"), LaserScan)
            wheels = wire.decode(s.blob("a wheel state"), WheelState) if flags & 1 else None
            plan = wire.decode(s.blob("a plan"), FormationPlan) if flags & 2 else None
            yield Cycle(now, scan, wheels, plan)

    return cfg, header, cycles()
