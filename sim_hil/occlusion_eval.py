"""`follow-sim eval --table occlusion`: the fleet's target hidden from every lidar for a while, in the fast
fleet, over many seeded episodes: how soon the team finds the target again, and how often a robot takes
someone else for it.

Each episode runs the crowd scene with the shipped policy and the potential-field coordinator (Table III's
"ours"); from `hide_at` for `hide_s` seconds a wall stands between every lidar and the target
(`World.scan_ranges_target_behind_wall`, as the SIL's `target-occlude` fault does with real processes).
Every step, each robot's report that says TRACKING is judged by where its estimate lies in the world: the
robot's reported pose and target (both in the fleet frame) give the target relative to the robot, and the
robot's true pose puts that in the world, so the robots' odometry drift does not count. An estimate within
`RIGHT_M` of the true target is on it; one farther than `WRONG_M` from it is on someone else (or on
nothing); none is expected while the target is hidden.

Per episode: `reacquire_s`, the first step after the hide at which a robot's TRACKING estimate is on the
target; `plan_reacquire_s`, the first plan after the hide whose target is TRACKING; `wrong_robot_s`,
robot-seconds of TRACKING estimates on someone else (during and after the hide); `target_contacts`, robot
steps in contact with the target while it was hidden (the walls are only in the lidars' scans: a robot that
drove through the wall it sees would touch the target; none is expected).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleet.core import FleetConfig
from msgs.geometry import Pose2D
from msgs.messages import TargetStatus
from sim_hil.evaluation import run_pool, save_outputs
from sim_hil.fast_fleet import FastFleet, FastFleetConfig
from sim_hil.scenarios import load_scenario

SCENE = "crowd"
RIGHT_M = 0.3  # an estimate this close to the true target is on it
WRONG_M = 0.5  # one farther than this is on someone else
REACQUIRE_BOUND_S = 2.0  # the SIL occlusion test's bound (tests/sil/test_faults.py), counted here too
AFTER_S = 8.0  # s the episode runs on after the hide


@dataclass(frozen=True, slots=True)
class OcclusionEpisode:
    seed: int
    hide_at: float  # s into the episode
    hide_s: float
    model_path: str  # "" = the dynamic-window planner
    robots: int = 3


def run_occlusion_episode(ep: OcclusionEpisode) -> dict:
    ff = FastFleet(load_scenario(SCENE), seed=ep.seed, n_robots=ep.robots,
                   cfg=FastFleetConfig(model_path=ep.model_path, fleet=FleetConfig(mode="potential")))
    w = ff.world
    end = ep.hide_at + ep.hide_s
    reacquire = plan_reacquire = None
    wrong_steps = contacts = 0
    for _ in range(int(round((end + AFTER_S) / w.dt))):
        now = w.time
        ff.hide_target = ep.hide_at <= now < end
        poses, target = w.robot_poses, w.target_pose[:2].copy()
        step = ff.step()
        if ff.hide_target:
            contacts += sum(kind == "target" for _, kind in step.info.collision_kinds)
        for out, pose in zip(step.outputs, poses, strict=True):
            est = out.report.target
            if est is None or est.status is not TargetStatus.TRACKING:
                continue
            seen_from = out.report.pose.inverse().apply(np.array([est.x, est.y]))[0]
            off = float(np.hypot(*(Pose2D(*pose).apply(seen_from)[0] - target)))
            if off > WRONG_M or ff.hide_target:
                wrong_steps += 1
            elif off <= RIGHT_M and now >= end and reacquire is None:
                reacquire = now - end
        if now >= end and plan_reacquire is None and step.plan is not None and step.plan.target is not None \
                and step.plan.target.status is TargetStatus.TRACKING:
            plan_reacquire = now - end
    return {"seed": ep.seed, "reacquire_s": reacquire, "plan_reacquire_s": plan_reacquire,
            "wrong_robot_s": wrong_steps * w.dt, "target_contacts": contacts}


def summarize(rows: list[dict]) -> dict:
    """Rates as fractions of the episodes; times over the episodes that re-acquired."""
    n = len(rows)
    times = sorted(r["reacquire_s"] for r in rows if r["reacquire_s"] is not None)
    return {
        "episodes": n,
        "reacquired_rate": len(times) / n if n else 0.0,
        "reacquired_within_bound_rate": sum(t <= REACQUIRE_BOUND_S for t in times) / n if n else 0.0,
        "reacquire_median_s": float(np.median(times)) if times else math.nan,
        "reacquire_p90_s": float(np.percentile(times, 90)) if times else math.nan,
        "wrong_track_rate": sum(r["wrong_robot_s"] > 0 for r in rows) / n if n else 0.0,
        "wrong_robot_s_mean": float(np.mean([r["wrong_robot_s"] for r in rows])) if n else 0.0,
        "hidden_contact_rate": sum(r["target_contacts"] > 0 for r in rows) / n if n else 0.0,
        "bound_s": REACQUIRE_BOUND_S,
    }


def occlusion_table(episodes: int, seed: int, model_path: str, hide_at: float = 3.0, hide_s: float = 5.0,
                    workers: int = 1, progress: Callable[[int], None] | None = None) -> dict:
    """{"summary": ..., "episodes": [per-episode rows]} over seeds seed .. seed + episodes - 1."""
    eps = [OcclusionEpisode(seed + k, hide_at, hide_s, model_path) for k in range(episodes)]
    rows = run_pool(run_occlusion_episode, eps, workers, progress)
    return {"summary": summarize(rows), "hide_at_s": hide_at, "hide_s": hide_s, "episodes": rows}


def markdown(result: dict, planner: str) -> str:
    s = result["summary"]
    return "\n".join([
        f"Planner: {planner}. Target behind a wall from every lidar for {result['hide_s']:g} s from "
        f"t = {result['hide_at_s']:g} s, {SCENE}, 3 robots, potential field.", "",
        "| episodes | re-acquired | within 2 s | median | p90 | episodes with a wrong track | "
        "wrong robot-seconds per episode | episodes with a robot touching the hidden target |",
        "|---|---|---|---|---|---|---|---|",
        f"| {s['episodes']} | {100 * s['reacquired_rate']:.1f} % "
        f"| {100 * s['reacquired_within_bound_rate']:.1f} % | {s['reacquire_median_s']:.2f} s "
        f"| {s['reacquire_p90_s']:.2f} s | {100 * s['wrong_track_rate']:.1f} % "
        f"| {s['wrong_robot_s_mean']:.2f} s | {100 * s['hidden_contact_rate']:.1f} % |", ""])


def plot(result: dict, path: Path) -> Path:
    """Re-acquisition times (never: at the right edge) and each episode's wrong robot-seconds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["episodes"]
    never = AFTER_S + 0.5
    times = [never if r["reacquire_s"] is None else r["reacquire_s"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.hist(times, bins=np.arange(0.0, never + 0.75, 0.25))
    a.axvline(REACQUIRE_BOUND_S, color="k", ls="--", lw=1, label=f"{REACQUIRE_BOUND_S:g} s")
    a.set_xlabel(f"re-acquired after the hide (s; {never:g} = never)")
    a.set_ylabel("episodes")
    a.legend(fontsize=8)
    b.bar([r["seed"] for r in rows], [r["wrong_robot_s"] for r in rows])
    b.set_xlabel("seed")
    b.set_ylabel("robot-seconds tracking someone else")
    fig.suptitle(f"follow-sim eval --table occlusion: hidden {result['hide_s']:g} s from t = "
                 f"{result['hide_at_s']:g} s")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(result: dict, out: Path, meta: dict) -> dict[str, str]:
    """occlusion.json (summary, per-episode rows and how they were made), occlusion.md and occlusion.png."""
    return save_outputs("occlusion", result, out, meta, markdown(result, meta["planner"]),
                        lambda path: plot(result, path))
