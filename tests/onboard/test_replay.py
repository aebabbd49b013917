"""onboard.replay: a robot's recorded inputs round-trip, a bad file is refused by name, and the bench
replays the shipped recording through the real core."""

import gzip
from types import SimpleNamespace

import numpy as np
import pytest

from msgs.errors import DecodeError
from msgs.messages import FormationPlan, LaserScan, TargetEstimate, TargetStatus, WheelState
from onboard import bench
from onboard.core import OnboardConfig
from onboard.replay import SHIPPED_REPLAY, Cycle, read, write


def _cycle(k: int, with_plan: bool) -> Cycle:
    scan = LaserScan(0.1 * k, -np.pi, 2 * np.pi / 8, 0.1, 10.0, np.full(8, 2.0 + k, np.float32))
    target = TargetEstimate(0.1 * k, 1.0, 0.0, 0.0, 0.0, np.eye(4), TargetStatus.TRACKING)
    plan = FormationPlan(0.1 * k, k, "fixed", target, ("r3",), np.array([[0.5, 0.5]]), epoch=7)
    return Cycle(0.1 * k, scan, WheelState(0.1 * k, k, k, 0.0, 0.0) if k % 2 else None,
                 plan if with_plan else None)


def test_cycles_and_the_config_round_trip(tmp_path):
    cfg = OnboardConfig(robot_id="r3", anchor=(1.0, 2.0, 0.5), target_hint=(3.0, 4.0))
    path = tmp_path / "x.sfreplay"
    assert write(path, cfg, [_cycle(k, k % 3 == 0) for k in range(5)], "a test") == 5
    back, header, cycles = read(path)
    cycles = list(cycles)
    assert back == cfg and header["source"] == "a test" and len(cycles) == 5
    assert [c.wheels is None for c in cycles] == [True, False, True, False, True]
    assert [c.plan is not None for c in cycles] == [True, False, False, True, False]
    assert cycles[3].plan.epoch == 7 and cycles[4].scan.ranges[0] == 6.0


def test_a_file_that_is_not_a_replay_is_refused(tmp_path):
    path = tmp_path / "bad.sfreplay"
    path.write_bytes(b"plain bytes")
    with pytest.raises(DecodeError, match="not a gzip replay"):
        read(path)
    path.write_bytes(gzip.compress(b"SFREPLAY9\n"))
    with pytest.raises(DecodeError, match="bad magic"):
        read(path)
    write(path, OnboardConfig(), [_cycle(1, True)], "cut")
    path.write_bytes(gzip.compress(gzip.decompress(path.read_bytes())[:-10]))
    with pytest.raises(DecodeError, match="cut off"):
        list(read(path)[2])


def test_the_bench_replays_the_shipped_crowd_recording():
    assert SHIPPED_REPLAY.exists()
    _cfg, _header, cycles = read(SHIPPED_REPLAY)
    cycles = list(cycles)
    assert len(cycles) == 600 and sum(c.plan is not None for c in cycles) > 100
    out = bench.run_replay(SHIPPED_REPLAY, iterations=50, warmup=10)
    assert out["cycles"] == 600 and out["cycle_ms_p50"] >= out["total_ms_p50"] > 0
    assert {f"{s}_ms_p50" for s in bench.STAGES} <= set(out)
    assert bench.main(SimpleNamespace(replay=None, iterations=20, warmup=5)) == 0
