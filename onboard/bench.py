"""`follow-onboard bench`: scan-to-command latency of the whole onboard pipeline, per stage, as JSON.

`--replay FILE` (or `--replay shipped`: onboard/replays/crowd-r0.sfreplay, 600 cycles of a robot in the
crowd) times the same core over a recording of a robot's real inputs instead (onboard.replay); otherwise:

A synthetic room (walls, a few pillars, a walking target) is scanned with 360 beams; each cycle runs
`OnboardCore.step` with an ONNX policy and records every stage with time.perf_counter; then, as the daemon
does once the motors have their command, `OnboardCore.correct_heading` (`scan_match_ms_*`, not part of the
scan-to-command latency, but of the same 100 ms lidar period); `cycle_ms_*` is the two together. The
network's inference
alone is also timed in onnxruntime and, where torch and `models` are installed (not on a robot), in torch
eager by `python -m models.policy_timing` in a separate process, so `onboard` itself never imports torch.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from msgs.messages import FormationPlan, LaserScan, TargetEstimate, TargetStatus, WheelState
from onboard.core import STAGES, OnboardConfig, OnboardCore
from onboard.observation import ObservationSpec, build_observation
from onboard.policy import OnnxPolicy

SHIPPED_MODEL = Path(__file__).resolve().parent.parent / "models" / "shipped" / "policy.onnx"


def _room_ranges(pose: np.ndarray, target: np.ndarray, beams: int) -> np.ndarray:
    """Ranges from `pose` inside a 10 m x 8 m room with two pillars and the target (r = 0.25 m)."""
    a = pose[2] + np.arange(beams) * (2.0 * math.pi / beams) - math.pi
    d = np.stack([np.cos(a), np.sin(a)], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(d[:, 0] > 0, (5.0 - pose[0]) / d[:, 0], (-5.0 - pose[0]) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (4.0 - pose[1]) / d[:, 1], (-4.0 - pose[1]) / d[:, 1])
    r = np.minimum(tx, ty)
    for c, rad in ((np.array([2.0, 1.5]), 0.3), (np.array([-1.0, -2.0]), 0.3), (target, 0.25)):
        oc = pose[:2] - c
        b = d @ oc
        disc = b * b - (oc @ oc - rad * rad)
        hit = (disc >= 0) & (-b - np.sqrt(np.maximum(disc, 0)) > 0)
        r = np.where(hit, np.minimum(r, -b - np.sqrt(np.maximum(disc, 0))), r)
    return r.astype(np.float32)


def _torch_p50_ms(iterations: int) -> float | None:
    """The same network in torch eager (models.policy_timing), or None where torch or models is missing."""
    if importlib.util.find_spec("torch") is None or importlib.util.find_spec("models") is None:
        return None
    out = subprocess.run([sys.executable, "-m", "models.policy_timing", "--iterations", str(iterations)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["policy_torch_ms_p50"]


def _pct(x: list[float], q: float) -> float:
    return round(float(np.percentile(np.asarray(x) * 1e3, q)), 4)


def run(iterations: int = 2000, warmup: int = 100, beams: int = 360) -> dict:
    spec = ObservationSpec()
    if not SHIPPED_MODEL.exists():
        raise SystemExit(f"no shipped model at {SHIPPED_MODEL}")
    policy = OnnxPolicy(SHIPPED_MODEL, spec)
    cfg = OnboardConfig(target_hint=(1.5, 0.0))
    core = OnboardCore(cfg, spec, policy)
    dt, r, b = 0.1, cfg.odometry.wheel_radius, cfg.odometry.track_width
    pose = np.array([0.0, 0.0, 0.0])
    wl = wr = 0.0
    v, w = 0.3, 0.2
    stage: dict[str, list[float]] = {s: [] for s in STAGES}
    total: list[float] = []
    matching: list[float] = []  # OnboardCore.correct_heading, after the command
    for k in range(warmup + iterations):
        t = k * dt
        target = np.array([1.5 + 0.3 * math.sin(0.1 * t), 0.3 * math.cos(0.1 * t)])
        # the robot drives a gentle arc around the room's centre (the bench measures time, not behaviour)
        pose = np.array(
            [pose[0] + v * dt * math.cos(pose[2]), pose[1] + v * dt * math.sin(pose[2]), pose[2] + w * dt]
        )
        if abs(pose[0]) > 3.0 or abs(pose[1]) > 2.5:
            pose = np.array([0.0, 0.0, pose[2]])
        wl += (v - 0.5 * w * b) / r * dt
        wr += (v + 0.5 * w * b) / r * dt
        scan = LaserScan(t, -math.pi, 2.0 * math.pi / beams, 0.1, 10.0, _room_ranges(pose, target, beams))
        ws = WheelState(t, wl, wr, (v - 0.5 * w * b) / r, (v + 0.5 * w * b) / r)
        est = TargetEstimate(
            t, float(target[0]), float(target[1]), 0.0, 0.0, np.eye(4) * 0.01, TargetStatus.TRACKING
        )
        plan = FormationPlan(
            t, k, "single", est, (cfg.robot_id,), np.array([[target[0] - 1.0, target[1]]])
        )
        t0 = time.perf_counter()
        out = core.step(scan, ws, plan, est, t, clock=time.perf_counter)
        t1 = time.perf_counter()
        core.correct_heading()
        t2 = time.perf_counter()
        if k >= warmup:
            total.append(t1 - t0)
            matching.append(t2 - t1)
            for s in STAGES:
                stage[s].append(out.stage_s[s])
    obs = build_observation(
        spec, core.maps.grids(core.history.at(t)), np.zeros((spec.goal_history, 2)), np.zeros(2)
    )
    batched = {k: v[None] for k, v in obs.items()}
    ort_t = []
    for _ in range(warmup + iterations):
        t0 = time.perf_counter()
        policy.raw(batched)
        ort_t.append(time.perf_counter() - t0)
    result: dict = {
        "beams": beams,
        "iterations": iterations,
        "model": SHIPPED_MODEL.name,
        "total_ms_p50": _pct(total, 50),
        "total_ms_p99": _pct(total, 99),
        "scan_match_ms_p50": _pct(matching, 50),
        "scan_match_ms_p99": _pct(matching, 99),
        "cycle_ms_p50": _pct(np.add(total, matching).tolist(), 50),
        "cycle_ms_p99": _pct(np.add(total, matching).tolist(), 99),
    }
    for s in STAGES:
        result[f"{s}_ms_p50"] = _pct(stage[s], 50)
        result[f"{s}_ms_p99"] = _pct(stage[s], 99)
    result["policy_ort_ms_p50"] = _pct(ort_t[warmup:], 50)
    result["policy_torch_ms_p50"] = _torch_p50_ms(iterations // 4)
    return result


def run_replay(path: str | Path, iterations: int = 2000, warmup: int = 100) -> dict:
    """The same figures over a recorded robot's inputs (onboard.replay): the real work of a crowd cycle.
    The recording is replayed from the start with a fresh core until `iterations` cycles are timed."""
    from onboard.replay import read

    cfg, header, cycles = read(path)
    cycles = list(cycles)
    spec = ObservationSpec()
    policy = OnnxPolicy(SHIPPED_MODEL, spec)
    stage: dict[str, list[float]] = {s: [] for s in STAGES}
    total: list[float] = []
    matching: list[float] = []
    done = 0
    while len(total) < iterations:
        core = OnboardCore(cfg, spec, policy)
        for c in cycles:
            t0 = time.perf_counter()
            out = core.step(c.scan, c.wheels, c.plan, None if c.plan is None else c.plan.target, c.now,
                            clock=time.perf_counter)
            t1 = time.perf_counter()
            core.correct_heading()
            t2 = time.perf_counter()
            done += 1
            if done > warmup and len(total) < iterations:
                total.append(t1 - t0)
                matching.append(t2 - t1)
                for s in STAGES:
                    stage[s].append(out.stage_s[s])
    cycle = np.add(total, matching).tolist()
    result: dict = {"replay": str(path), "source": header.get("source", ""), "cycles": len(cycles),
                    "iterations": iterations, "model": SHIPPED_MODEL.name,
                    "total_ms_p50": _pct(total, 50), "total_ms_p99": _pct(total, 99),
                    "scan_match_ms_p50": _pct(matching, 50), "scan_match_ms_p99": _pct(matching, 99),
                    "cycle_ms_p50": _pct(cycle, 50), "cycle_ms_p99": _pct(cycle, 99)}
    for s in STAGES:
        result[f"{s}_ms_p50"] = _pct(stage[s], 50)
        result[f"{s}_ms_p99"] = _pct(stage[s], 99)
    return result


def main(args) -> int:
    if args.replay is not None:
        from onboard.replay import SHIPPED_REPLAY

        path = SHIPPED_REPLAY if args.replay == "shipped" else Path(args.replay)
        print(json.dumps(run_replay(path, iterations=args.iterations, warmup=args.warmup)))
        return 0
    result = run(iterations=args.iterations, warmup=args.warmup)
    print(json.dumps(result))
    return 0
