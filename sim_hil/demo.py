"""`follow-sim demo`: one scenario with scripted followers (go-to-slot behind the target), its metrics and a
top-down picture. Until the fleet exists this is what `make demo` shows."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim_hil.metrics import episode_metrics
from sim_hil.plot import plot_episode
from sim_hil.scenarios import load_scenario
from sim_hil.scripted import go_to_goal, slot_behind
from sim_hil.world import World
from sim_hil.world.recording import Recorder

log = logging.getLogger(__name__)


def run_demo(
    scenario: str, seed: int, n_robots: int | None, out: Path, duration: float | None = None
) -> dict:
    sc = load_scenario(scenario)
    w = World(sc, seed=seed, n_robots=n_robots)
    steps = int(round((duration or sc.duration) / w.dt))
    angles = w.scan(0).angles()
    # Catch scenes succeed inside catch_distance, so the slot must lie inside it.
    behind = 0.8 * sc.success.catch_distance if sc.success.kind == "catch" else 1.5
    rec = Recorder()
    for _ in tqdm(range(steps), desc=f"demo {sc.name}", unit="step", leave=False):
        scans = w.scan_ranges()
        cmd = np.array(
            [
                go_to_goal(
                    w.robot_poses[i],
                    slot_behind(w.target_pose, i, w.n_robots, behind),
                    scans[i],
                    angles,
                    w.robot_spec,
                )
                for i in range(w.n_robots)
            ]
        )
        rec.add(w, w.step(cmd))
    record = rec.record()
    s = sc.success
    metrics = episode_metrics(record, w.static_map, w.robot_spec, s.kind, s.catch_distance, s.max_lost_time)
    png = plot_episode(
        out,
        w.static_map,
        record,
        title=f"{sc.name}, seed {seed}: scripted followers, following score {metrics['following_score']:.1f}",
        robot_radius=w.robot_spec.radius,
        target_radius=w.target_radius,
        bounds=sc.bounds,
    )
    log.info("demo scenario=%s seed=%d png=%s", sc.name, seed, png)
    return {"scenario": sc.name, "seed": seed, "robots": w.n_robots, "png": str(png), **metrics}
