"""`follow-sim bench`: how fast the batch world steps, lidar scans included.

The headline, `world_robot_steps_per_s`, is B x R robot-steps per wall-clock second, where one batch step is
`BatchWorld.step` followed by `BatchWorld.scan_ranges` for every robot (what training and evaluation do).

`fleet_realtime_factor` is simulated seconds per wall-clock second of the fast in-process fleet
(`sim_hil.fast_fleet`): the `crowd` scene with `robots` robots and `pedestrians` pedestrians, every robot's
OnboardCore with the ONNX policy (the shipped one, else a random actor of the reference shape), the
coordinator at `plan_rate_hz`. Beside it, where the wall time went: onboard cores, coordinator, and the rest
(world, sensors, wire codec). The onboard share is every robot's `OnboardCore.sense` and `finish` plus the
one batched policy run per step that the fast fleet makes for all robots (`OnboardCore.step` is those three),
and its `correct_heading` (the scan match each robot runs once its command is out).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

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
    fleet_seconds: float = 20.0  # simulated seconds of the fast fleet; 0 skips it
    plan_rate_hz: float = 5.0


def _timed(fn, total: list[float]):
    def call(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            total[0] += time.perf_counter() - t0

    return call


def fleet_bench(cfg: BenchConfig) -> dict:
    from onboard.observation import ObservationSpec
    from sim_hil.evaluation import SHIPPED_MODEL
    from sim_hil.fast_fleet import FastFleet, FastFleetConfig
    from sim_hil.scenarios import load_scenario

    sc = load_scenario("crowd")
    sc = replace(sc, pedestrians=replace(sc.pedestrians, count=cfg.pedestrians))
    spec = ObservationSpec()
    if not SHIPPED_MODEL.exists():
        raise SystemExit(f"no shipped model at {SHIPPED_MODEL}")
    fleet_cfg = FastFleetConfig(plan_rate_hz=cfg.plan_rate_hz, model_path=str(SHIPPED_MODEL))
    ff = FastFleet(sc, seed=cfg.seed, n_robots=cfg.robots, cfg=fleet_cfg, spec=spec)
    ff.run(1.0)  # first plans, numba kernels, onnxruntime warm-up
    onboard, fleet = [0.0], [0.0]
    for core in ff.robots:
        core.sense = _timed(core.sense, onboard)
        core.finish = _timed(core.finish, onboard)
        core.correct_heading = _timed(core.correct_heading, onboard)
    ff.policy.act_many = _timed(ff.policy.act_many, onboard)
    ff.fleet.step = _timed(ff.fleet.step, fleet)
    plans0 = ff.stats.plans
    start = time.perf_counter()
    steps = ff.run(cfg.fleet_seconds)
    wall = time.perf_counter() - start
    n = len(steps)
    plans = ff.stats.plans - plans0
    return {
        "fleet_realtime_factor": round(cfg.fleet_seconds / wall, 2),
        "fleet_policy": SHIPPED_MODEL.name,
        "fleet_plan_rate_hz": cfg.plan_rate_hz,
        "fleet_onboard_ms_per_robot_step": round(1e3 * onboard[0] / (n * ff.world.n_robots), 3),
        "fleet_coordinator_ms_per_call": round(1e3 * fleet[0] / max(1, n // ff._plan_every), 3),
        "fleet_plans": plans,
        "fleet_other_ms_per_step": round(1e3 * (wall - onboard[0] - fleet[0]) / n, 3),
        "fleet_share_onboard": round(onboard[0] / wall, 3),
        "fleet_share_coordinator": round(fleet[0] / wall, 3),
    }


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
        **(fleet_bench(cfg) if cfg.fleet_seconds > 0 else {}),
    }
