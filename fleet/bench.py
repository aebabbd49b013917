"""`follow-fleet bench`: plan time of FleetCore.step for N robots, each reporting a 360-beam scan.

The scene is a 20 m x 12 m hall with pillars and boxes; robots stand at random free places, their scans cast
against that geometry once (the bench times planning, not ray casting), and the target walks through the hall
at 0.35 m/s. Every timed plan runs fusion, map, field, formation and assignment.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from fleet.core import FleetCore
from msgs.geometry import Pose2D
from msgs.messages import RobotMode, RobotReport, TargetEstimate, TargetStatus

SIZES = (1, 3, 10, 30, 100)
BEAMS = 360
RANGE_MAX = 10.0


def hall_segments(rng: np.random.Generator) -> np.ndarray:
    """(S, 4) segments x0, y0, x1, y1: the hall's walls and square pillars / boxes in it."""
    corners = [(-10, -6), (10, -6), (10, 6), (-10, 6)]
    segs = [(*corners[i], *corners[(i + 1) % 4]) for i in range(4)]
    for cx, cy in rng.uniform((-8, -4.5), (8, 4.5), size=(10, 2)):
        if abs(cy) < 1.5:  # keep the target's lane along y = 0 open
            continue
        h = rng.uniform(0.2, 0.6)
        box = [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]
        segs += [(*box[i], *box[(i + 1) % 4]) for i in range(4)]
    return np.array(segs, dtype=np.float64)


def cast(origins: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """(N, BEAMS, 2) hit points (NaN for no return) of 360-beam scans from `origins` (N, 2)."""
    a = 2.0 * math.pi * np.arange(BEAMS) / BEAMS
    d = np.stack([np.cos(a), np.sin(a)], axis=-1)  # (B, 2)
    p, e = segs[:, :2], segs[:, 2:] - segs[:, :2]  # (S, 2)
    out = np.full((len(origins), BEAMS, 2), np.nan)
    for i, o in enumerate(origins):
        w = p - o  # (S, 2)
        den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # (B, S)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / den
            u = (w[None, :, 0] * d[:, None, 1] - w[None, :, 1] * d[:, None, 0]) / den
        t = np.where((den != 0) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf).min(axis=1)
        hit = t < RANGE_MAX
        out[i, hit] = o + t[hit, None] * d[hit]
    return out


def free_spots(rng: np.random.Generator, segs: np.ndarray, n: int) -> np.ndarray:
    """n random places in the hall at least 0.5 m from all geometry and from each other and off the lane."""
    spots: list[np.ndarray] = []
    while len(spots) < n:
        q = rng.uniform((-9.5, -5.5), (9.5, 5.5))
        p, e = segs[:, :2], segs[:, 2:] - segs[:, :2]
        s = np.clip(((q - p) * e).sum(axis=1) / (e * e).sum(axis=1), 0.0, 1.0)
        if np.hypot(*(p + s[:, None] * e - q).T).min() < 0.5 or abs(q[1]) < 0.6:
            continue
        if spots and np.hypot(*(np.array(spots) - q).T).min() < 0.5:
            continue
        spots.append(q)
    return np.array(spots)


def bench_size(n: int, repeats: int, seed: int) -> list[float]:
    rng = np.random.default_rng(seed)
    segs = hall_segments(rng)
    robots = free_spots(rng, segs, n)
    scans = cast(robots, segs)
    points = [s[np.isfinite(s[:, 0])].astype(np.float32) for s in scans]
    cov = np.diag([0.01, 0.01, 0.02, 0.02])
    core = FleetCore()
    times = []
    warmup = 5
    for k in range(warmup + repeats):
        t = 0.1 * k
        tx = -8.0 + 0.35 * t
        est = TargetEstimate(t, tx, 0.0, 0.35, 0.0, cov, TargetStatus.TRACKING)
        reports = [RobotReport(f"r{i:03d}", t, Pose2D(float(p[0]), float(p[1]), 0.0), 0.0, 0.0,
                               RobotMode.FOLLOW_PLAN, est, points[i]) for i, p in enumerate(robots)]
        start = time.perf_counter()
        plan = core.step(reports, t)
        elapsed = time.perf_counter() - start
        if plan is None or len(plan.robot_ids) != n:
            raise RuntimeError(f"bench: no full plan for N={n} at t={t:.1f}")
        if k >= warmup:
            times.append(1e3 * elapsed)
    return times


def run_bench(sizes=SIZES, repeats: int = 100, seed: int = 0) -> dict:
    p50, p99 = {}, {}
    for n in sizes:
        times = bench_size(n, repeats, seed)
        p50[str(n)] = round(float(np.percentile(times, 50)), 3)
        p99[str(n)] = round(float(np.percentile(times, 99)), 3)
        print(f"N={n:4d}  plan p50 {p50[str(n)]:8.3f} ms  p99 {p99[str(n)]:8.3f} ms", flush=True)
    return {"plan_ms_p50": p50, "plan_ms_p99": p99}


def main(sizes=SIZES, repeats: int = 100, seed: int = 0) -> int:
    print(json.dumps(run_bench(sizes, repeats, seed)))
    return 0
