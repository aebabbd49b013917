"""`follow-sim diagnose`: why the team stopped following, over fast-fleet episodes of one scene and method.

Every step where no robot follows (`metrics.following_mask`, the following score's own test) gets one cause,
judged in this order:
- `wrong_estimate`: the coordinator's target estimate (the last plan's) is missing or more than `wrong_m`
  from the true target: the team is after someone, or somewhere, else;
- `behind`: the estimate is right and every robot is beyond the comfort band's outer edge;
- `people_in_view`: the estimate is right, and some robot would follow but for pedestrians in its line of
  sight;
- `other`: the estimate is right and a robot is in reach, but walls, robots, the field of view or the band's
  inner edge keep every robot from following.
Each run of wrong estimates of at least a second is listed with how it began: `took_someone` (a robot's own
track was TRACKING a body `wrong_m` or more from the target), `coasted_off` (no robot saw the target; the
estimate was a drifting prediction), or `no_estimate`.
"""

from __future__ import annotations

import numpy as np

from fleet.core import FleetConfig
from sim_hil.evaluation import OVERALL_METHODS
from sim_hil.fast_fleet import FastFleet, FastFleetConfig
from sim_hil.metrics import COMFORT_BAND, following_mask
from sim_hil.scenarios import load_scenario

CAUSES = ("wrong_estimate", "behind", "people_in_view", "other")


def _runs(flags: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """(start, end) of the runs of True at least `min_len` long."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], flags.astype(np.int8), [0]))))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= min_len]


def diagnose_episode(scene: str, method: str, seed: int, model_path: str, wrong_m: float = 1.0,
                     duration: float | None = None) -> dict:
    """One episode of `scene` (name or file) with `method` (single, fixed, ours), `duration` s (None: the
    scene's): the share of steps lost to each cause (percent of all steps) and the runs of wrong
    estimates."""
    mode, robots = OVERALL_METHODS[method]
    sc = load_scenario(scene)
    ff = FastFleet(sc, seed=seed, n_robots=robots,
                   cfg=FastFleetConfig(model_path=model_path, fleet=FleetConfig(mode=mode)))
    w = ff.world
    steps = int(round((duration or sc.duration) / w.dt))
    truth, poses, people = np.zeros((steps, 2)), np.zeros((steps, robots, 3)), []
    estimate = np.full((steps, 2), np.nan)
    status = np.full(steps, "none", dtype=object)
    own_wrong = np.zeros(steps, dtype=bool)  # a robot's own TRACKING track is on another body
    last = (np.nan, np.nan, "none")
    for k in range(steps):
        out = ff.step()
        if out.plan is not None:
            t = out.plan.target
            last = (t.x, t.y, t.status.name) if t is not None else (np.nan, np.nan, "none")
        truth[k], poses[k] = w.target_pose[:2], w.robot_poses
        people.append(w.batch.agent_pos[0, 1:].copy())
        estimate[k], status[k] = last[:2], last[2]
        own_wrong[k] = any(o.report.target is not None and o.report.target.status.name == "TRACKING"
                           and np.hypot(o.report.target.x - truth[k, 0], o.report.target.y - truth[k, 1])
                           >= wrong_m for o in out.outputs)
    radii = w.batch.agent_radius[0, 1:]
    peds = np.array(people).reshape(steps, -1, 2)
    args = (poses, truth, w.static_map, w.robot_spec.lidar)
    following = following_mask(*args, peds, radii, w.robot_spec.radius).any(axis=1)
    without_people = following_mask(*args, None, radii, w.robot_spec.radius).any(axis=1)
    error = np.hypot(*(estimate - truth).T)
    wrong = ~(error < wrong_m)  # NaN: no estimate
    behind = np.linalg.norm(poses[..., :2] - truth[:, None], axis=-1).min(axis=1) > COMFORT_BAND[1]
    lost = ~following
    cause = {"wrong_estimate": lost & wrong, "behind": lost & ~wrong & behind,
             "people_in_view": lost & ~wrong & ~behind & without_people}
    cause["other"] = lost & ~wrong & ~behind & ~without_people
    runs = []
    for a, b in _runs(wrong, int(round(1.0 / w.dt))):
        began = "no_estimate" if status[a] == "none" else "took_someone" if own_wrong[a] else "coasted_off"
        runs.append({"start_s": round(a * w.dt, 1), "length_s": round((b - a) * w.dt, 1),
                     "max_error_m": round(float(np.nanmax(error[a:b])), 2) if np.isfinite(error[a:b]).any()
                     else None, "status": status[a], "began": began})
    return {"seed": seed, "following_score": round(100.0 * following.mean(), 1),
            **{c: round(100.0 * m.mean(), 1) for c, m in cause.items()}, "wrong_estimate_runs": runs}


def diagnose(scene: str, method: str, episodes: int, seed: int, model_path: str, wrong_m: float = 1.0,
             progress=None) -> dict:
    """`diagnose_episode` for seeds seed, seed + 1, ... and the mean share of each cause."""
    rows = []
    for k in range(episodes):
        rows.append(diagnose_episode(scene, method, seed + k, model_path, wrong_m))
        if progress is not None:
            progress(1)
    mean = {key: round(float(np.mean([r[key] for r in rows])), 1) for key in ("following_score", *CAUSES)}
    began = [run["began"] for r in rows for run in r["wrong_estimate_runs"]]
    return {"scene": load_scenario(scene).name, "method": method, "episodes": episodes, "seed": seed,
            "mean": mean, "wrong_estimate_runs_began": {b: began.count(b) for b in sorted(set(began))},
            "per_episode": rows}
