"""`follow-sim bench`: how fast the batch world steps, lidar scans included.

The headline, `world_robot_steps_per_s`, is B x R robot-steps per wall-clock second, where one batch step is
`BatchWorld.step` followed by `BatchWorld.scan_ranges` for every robot (what training and evaluation do).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from sim_hil.scenarios import random_scenario
from sim_hil.world import BatchWorld, LidarSpec, RobotSpec


@dataclass(frozen=True, slots=True)
class BenchConfig:
    worlds: int = 64
    robots: int = 3
    beams: int = 360
    pedestrians: int = 10
    shapes: int = 20  # static obstacles per world, besides the room's walls
    steps: int = 100
    warmup: int = 5  # compiles the lidar kernel (or loads it from numba's cache)
    seed: int = 0


def run_bench(cfg: BenchConfig) -> dict:
    scenarios = [
        random_scenario(
            cfg.seed + b,
            n_robots=cfg.robots,
            n_pedestrians=cfg.pedestrians,
            n_obstacles=(cfg.shapes, cfg.shapes),
        )
        for b in range(cfg.worlds)
    ]
    spec = RobotSpec(lidar=LidarSpec(beams=cfg.beams))
    bw = BatchWorld(scenarios, seed=cfg.seed, n_robots=cfg.robots, robot_spec=spec)
    rng = np.random.default_rng(cfg.seed)

    def commands():
        return np.stack(
            [
                rng.uniform(0.0, 0.7, (cfg.worlds, cfg.robots)),
                rng.uniform(-1.5, 1.5, (cfg.worlds, cfg.robots)),
            ],
            axis=-1,
        )

    for _ in range(cfg.warmup):
        bw.step(commands())
        bw.scan_ranges()
    step_s = scan_s = 0.0
    start = time.perf_counter()
    for _ in range(cfg.steps):
        t0 = time.perf_counter()
        bw.step(commands())
        t1 = time.perf_counter()
        bw.scan_ranges()
        t2 = time.perf_counter()
        step_s += t1 - t0
        scan_s += t2 - t1
    total = time.perf_counter() - start
    return {
        "worlds": cfg.worlds,
        "robots": cfg.robots,
        "beams": cfg.beams,
        "pedestrians": cfg.pedestrians,
        "static_shapes": cfg.shapes,
        "segments_per_world": int(bw.n_segments.max()),
        "steps": cfg.steps,
        "batch_steps_per_s": round(cfg.steps / total, 2),
        "step_ms": round(1e3 * step_s / cfg.steps, 3),
        "scan_ms": round(1e3 * scan_s / cfg.steps, 3),
        "world_robot_steps_per_s": round(cfg.worlds * cfg.robots * cfg.steps / total, 1),
    }
