"""`follow-sim eval`: the paper's three tables in the fast simulator (`sim_hil.fast_fleet`), over seeded
episodes.

- `formation` (Table I): scenes `corridor` and `circle`, three robots, 30 s each; the coordinator in `fixed`
  (points evenly around the target, blind to the map) or `potential` (the paper's field) mode. Per cell: the
  success rate (`sim_hil.metrics.follow_success`: no collision and the team never loses the target for longer
  than the scene's `max_lost_time`) and the average robot-to-closest-obstacle distance.
- `overall` (Table III): scene `crowd` for its whole duration; `single` (one robot, one point behind the
  target), `fixed` (three robots, fixed positions), `ours` (three robots, potential field). Per method: the
  team following score (percent) and the average closest-obstacle distance.
- `local` (Table II): `sim_hil.local_eval.evaluate_local`, the same code as `follow-train evaluate`.

Episode k of every cell runs with seed `seed + k`, so the methods of a table meet the same crowds. Metrics are
`sim_hil.metrics.episode_metrics` on the ground-truth record; docs/evaluation.md defines them.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleet.core import FleetConfig
from sim_hil.fast_fleet import FastFleet, FastFleetConfig
from sim_hil.metrics import episode_metrics
from sim_hil.scenarios import load_scenario
from sim_hil.world.recording import Recorder

TABLES = ("formation", "local", "overall")
FORMATION_SCENES = ("corridor", "circle")
FORMATION_MODES = ("fixed", "potential")
FORMATION_DURATION = 30.0  # s, the paper's Table I: "in a fixed length of time, in our case, 30s"
OVERALL_SCENE = "crowd"
# method -> (coordinator mode, robots)
OVERALL_METHODS = {"single": ("single", 1), "fixed": ("fixed", 3), "ours": ("potential", 3)}
SHIPPED_MODEL = Path(__file__).resolve().parent.parent / "models" / "shipped" / "policy.onnx"

# The paper's published figures, printed beside ours.
PAPER = {
    "formation": {"corridor": {"fixed": (0.54, 0.834), "potential": (0.637, 1.0)},
                  "circle": {"fixed": (0.287, 0.95), "potential": (0.386, 1.0)}},  # (avg distance m, success)
    "local": {"passing": (1.0, 17.1), "crossing": (0.95, 15.8), "random": (0.90, 17.7)},  # (success, time s)
    # (score %, distance m)
    "overall": {"single": (57.9, 1.25), "fixed": (75.1, 0.826), "ours": (85.3, 1.05)},
}
LABELS = {"fixed": "Fixed positions", "potential": "Potential field", "single": "Single robot",
          "ours": "Ours (potential field + local planner)"}


@dataclass(frozen=True, slots=True)
class Episode:
    """One episode to run: everything a pool worker needs (picklable)."""

    scene: str
    mode: str  # the coordinator's mode
    robots: int
    seed: int
    duration: float
    model_path: str  # "" = the dynamic-window planner
    plan_rate_hz: float
    plot: str = ""  # PNG path for this episode's trajectory, "" = none
    plan_plot: str = ""  # PNG path for the coordinator's plan at mid-episode (Figure 5), "" = none


def run_episode(ep: Episode) -> dict:
    """Run one episode of the fast fleet and return its metrics (`episode_metrics`) plus plan delivery."""
    sc = load_scenario(ep.scene)
    cfg = FastFleetConfig(plan_rate_hz=ep.plan_rate_hz, model_path=ep.model_path,
                          fleet=FleetConfig(mode=ep.mode))
    ff = FastFleet(sc, seed=ep.seed, n_robots=ep.robots, cfg=cfg)
    rec = Recorder()
    steps = int(round(ep.duration / ff.world.dt))
    for k in range(steps):
        rec.add(ff.world, ff.step().info)
        if ep.plan_plot and k == steps // 2 and ff.fleet.last is not None:
            from fleet.plot import plot_plan

            Path(ep.plan_plot).parent.mkdir(parents=True, exist_ok=True)
            title = f"{ep.scene}, seed {ep.seed}, t = {ff.time:.1f} s: {ep.mode} plan"
            plot_plan(ff.fleet, ep.plan_plot, title)
    record = rec.record()
    s = sc.success
    m = episode_metrics(record, ff.world.static_map, ff.world.robot_spec, "follow", s.catch_distance,
                        s.max_lost_time)
    if ep.plot:
        from sim_hil.plot import plot_episode

        plot_episode(ep.plot, ff.world.static_map, record,
                     f"{ep.scene}, {ep.mode}, seed {ep.seed}: following score {m['following_score']:.1f} %, "
                     f"distance {m['average_distance']:.2f} m", ff.world.robot_spec.radius,
                     ff.world.target_radius, sc.bounds)
    m["plans_delivered_min"] = min(ff.stats.plans_delivered.values())
    m["plans"] = ff.stats.plans
    return m


def summarize(metrics: list[dict]) -> dict:
    """One table cell from its episodes' metrics. collisions: episodes with at least one collision (as in
    `sim_hil.local_eval`); collision_events: all collision events over all episodes."""
    n = len(metrics)
    return {
        "success_rate": sum(m["success"] for m in metrics) / n if n else 0.0,
        "following_score": float(np.mean([m["following_score"] for m in metrics])) if n else 0.0,
        "avg_obstacle_distance_m": (float(np.mean([m["average_distance"] for m in metrics])) if n
                                    else math.nan),
        "collisions": sum(m["collisions"]["total"] > 0 for m in metrics),
        "collision_events": sum(m["collisions"]["total"] for m in metrics),
        "episodes": n,
        "episodes_without_plan": sum(m["plans_delivered_min"] == 0 for m in metrics),
    }


def default_workers() -> int:
    """The cores this process may run on: `follow-sim eval` runs that many episodes at once."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_pool(fn: Callable, items: list, workers: int, progress: Callable[[int], None] | None = None,
             cost: Callable | None = None) -> list:
    """[fn(item) for item in items], in a pool of `workers` processes when more than one, in order;
    `progress(1)` after each. `fn` must be picklable (a module-level function). `cost(item)`: its relative
    run time; the pool starts the costliest first, so that no worker is left with a long one at the end
    while the others idle."""
    if workers <= 1 or len(items) <= 1:
        out = []
        for r in map(fn, items):
            out.append(r)
            if progress is not None:
                progress(1)
        return out
    order = sorted(range(len(items)), key=lambda i: -cost(items[i])) if cost else list(range(len(items)))
    out = [None] * len(items)
    # spawn: no fork of a parent that may hold onnxruntime/numba threads; one item at a time (chunksize 1)
    # so that a worker takes the next as soon as it is free
    with multiprocessing.get_context("spawn").Pool(min(workers, len(items))) as pool:
        for i, r in pool.imap_unordered(_indexed, [(fn, i, items[i]) for i in order]):
            out[i] = r
            if progress is not None:
                progress(1)
    return out


def _indexed(job: tuple) -> tuple:
    fn, i, item = job
    return i, fn(item)


def episode_cost(ep: Episode) -> float:
    """An episode's relative run time: its duration times (robots + 1), for per step each robot's core costs
    about as much as the world and the coordinator together."""
    return ep.duration * (1 + ep.robots)


def _episodes(cells: dict[tuple[str, str], tuple[str, str, int, float]], n: int, seed: int, model_path: str,
              plan_rate_hz: float, out: Path | None) -> list[Episode]:
    """Cells {(row, col): (scene, mode, robots, duration)} -> their n episodes each, cell-major."""
    eps = []
    for (a, b), (scene, mode, robots, duration) in cells.items():
        for k in range(n):
            first = out is not None and k == 0
            eps.append(Episode(scene, mode, robots, seed + k, duration, model_path, plan_rate_hz,
                               str(out / f"{a}_{b}_episode.png") if first else "",
                               str(out / f"{a}_{b}_plan.png") if first and mode == "potential" else ""))
    return eps


def formation_cells() -> dict[tuple[str, str], tuple[str, str, int, float]]:
    return {(scene, mode): (scene, mode, 3, FORMATION_DURATION) for scene in FORMATION_SCENES
            for mode in FORMATION_MODES}


def overall_cells(duration: float | None = None) -> dict[tuple[str, str], tuple[str, str, int, float]]:
    d = duration or load_scenario(OVERALL_SCENE).duration
    return {(OVERALL_SCENE, method): (OVERALL_SCENE, mode, robots, d)
            for method, (mode, robots) in OVERALL_METHODS.items()}


def evaluate_cells(cells, episodes: int, seed: int, model_path: str = "", plan_rate_hz: float = 5.0,
                   workers: int = 1, out: Path | None = None,
                   progress: Callable[[int], None] | None = None) -> dict[tuple[str, str], dict]:
    eps = _episodes(cells, episodes, seed, model_path, plan_rate_hz, out)
    results = run_pool(run_episode, eps, workers, progress, episode_cost)
    return {key: summarize(results[i * episodes:(i + 1) * episodes]) for i, key in enumerate(cells)}


def formation_table(episodes: int, seed: int, **kw) -> dict:
    """{"corridor": {"fixed": cell, "potential": cell}, "circle": {...}} (Table I)."""
    cells = evaluate_cells(formation_cells(), episodes, seed, **kw)
    return {scene: {mode: cells[(scene, mode)] for mode in FORMATION_MODES} for scene in FORMATION_SCENES}


def overall_table(episodes: int, seed: int, duration: float | None = None, **kw) -> dict:
    """{"single": cell, "fixed": cell, "ours": cell} (Table III), in `crowd`."""
    cells = evaluate_cells(overall_cells(duration), episodes, seed, **kw)
    return {method: cells[(OVERALL_SCENE, method)] for method in OVERALL_METHODS}


def local_table(episodes: int, seed: int, model_path: str = "", progress=None) -> dict:
    """Table II through `sim_hil.local_eval` (the same code as `follow-train evaluate`)."""
    from onboard.observation import ObservationSpec
    from sim_hil.local_eval import ClassicalPlanner, OnnxPlanner, evaluate_local

    spec = ObservationSpec()
    planner = OnnxPlanner(model_path, spec) if model_path else ClassicalPlanner()
    return evaluate_local(planner, episodes, seed, spec, progress=progress)


# ----- the markdown tables and the summary plots -----------------------------------------------------------

def _f(x, fmt: str) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def markdown(table: str, result: dict, planner: str) -> str:
    lines = [f"Planner: {planner}.", ""]
    if table == "formation":
        lines += ["| | Corridor distance | Corridor success | Circle distance | Circle success | collisions "
                  "(episodes) | episodes |", "|---|---|---|---|---|---|---|"]
        for mode in FORMATION_MODES:
            c, o = result["corridor"][mode], result["circle"][mode]
            pc, po = PAPER["formation"]["corridor"][mode], PAPER["formation"]["circle"][mode]
            lines.append(
                f"| {LABELS[mode]} | {c['avg_obstacle_distance_m']:.3f} m (paper {pc[0]} m) "
                f"| {100 * c['success_rate']:.1f} % (paper {100 * pc[1]:.1f} %) "
                f"| {o['avg_obstacle_distance_m']:.3f} m (paper {po[0]} m) "
                f"| {100 * o['success_rate']:.1f} % (paper {100 * po[1]:.1f} %) "
                f"| {c['collisions']} / {o['collisions']} | {c['episodes']} / {o['episodes']} |")
    elif table == "overall":
        lines += ["| | Following score | Average distance | collisions (episodes) | episodes |",
                  "|---|---|---|---|---|"]
        for method in OVERALL_METHODS:
            c, p = result[method], PAPER["overall"][method]
            lines.append(f"| {LABELS[method]} | {c['following_score']:.1f} % (paper {p[0]} %) "
                         f"| {c['avg_obstacle_distance_m']:.3f} m (paper {p[1]} m) | {c['collisions']} "
                         f"| {c['episodes']} |")
    else:
        lines += ["| | Success rate | Average time | collisions (episodes) | episodes |",
                  "|---|---|---|---|---|"]
        for scene, c in result.items():
            p = PAPER["local"].get(scene, (math.nan, math.nan))
            lines.append(f"| {scene} | {100 * c['success_rate']:.1f} % (paper {100 * p[0]:.0f} %) "
                         f"| {_f(c.get('avg_time_s'), '.1f')} s (paper {p[1]} s) | {c['collisions']} "
                         f"| {c['episodes']} |")
    return "\n".join(lines) + "\n"


def plot_table(table: str, result: dict, path: Path) -> Path:
    """Bars of ours beside the paper's figures, one panel per metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if table == "formation":
        names = [f"{s}\n{m}" for s in FORMATION_SCENES for m in FORMATION_MODES]
        ours = [[result[s][m]["avg_obstacle_distance_m"] for s in FORMATION_SCENES for m in FORMATION_MODES],
                [100 * result[s][m]["success_rate"] for s in FORMATION_SCENES for m in FORMATION_MODES]]
        paper = [[PAPER["formation"][s][m][0] for s in FORMATION_SCENES for m in FORMATION_MODES],
                 [100 * PAPER["formation"][s][m][1] for s in FORMATION_SCENES for m in FORMATION_MODES]]
        metrics = ("average closest-obstacle distance (m)", "success rate (%)")
    elif table == "overall":
        names = list(OVERALL_METHODS)
        ours = [[result[m]["following_score"] for m in names],
                [result[m]["avg_obstacle_distance_m"] for m in names]]
        paper = [[PAPER["overall"][m][0] for m in names], [PAPER["overall"][m][1] for m in names]]
        metrics = ("following score (%)", "average closest-obstacle distance (m)")
    else:
        names = list(result)
        ours = [[100 * result[s]["success_rate"] for s in names],
                [result[s].get("avg_time_s") or math.nan for s in names]]
        paper = [[100 * PAPER["local"][s][0] for s in names], [PAPER["local"][s][1] for s in names]]
        metrics = ("success rate (%)", "average time (s)")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    x = np.arange(len(names))
    for ax, label, o, p in zip(axes, metrics, ours, paper, strict=True):
        ax.bar(x - 0.2, o, 0.4, label="ours (fast simulator)")
        ax.bar(x + 0.2, p, 0.4, label="paper", alpha=0.6)
        ax.set_xticks(x, names)
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"follow-sim eval --table {table}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(table: str, result: dict, out: Path, meta: dict) -> dict[str, str]:
    """JSON (result and how it was made), markdown table and summary plot under `out`."""
    return save_outputs(table, result, out, meta, markdown(table, result, meta["planner"]),
                        lambda path: plot_table(table, result, path))


def save_outputs(table: str, result: dict, out: Path, meta: dict, text: str,
                 plot: Callable[[Path], Path]) -> dict[str, str]:
    """`out/TABLE.json` (result and how it was made), `out/TABLE.md` (`text`) and `out/TABLE.png` (`plot`)."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"json": out / f"{table}.json", "markdown": out / f"{table}.md", "plot": out / f"{table}.png"}
    files["json"].write_text(json.dumps({**meta, "table": table, "result": result}, indent=2) + "\n")
    files["markdown"].write_text(text)
    plot(files["plot"])
    return {k: str(v) for k, v in files.items()}


def resolve_model(planner: str, model: str | None) -> str:
    """"policy" -> the given or shipped ONNX file; "classical" -> ""; "auto" -> the shipped file if there is
    one, else the classical planner."""
    if planner == "classical":
        return ""
    path = Path(model) if model else SHIPPED_MODEL
    if planner == "policy":
        if not path.exists():
            raise FileNotFoundError(f"no policy at {path}; pass --model PATH or --planner classical")
        return str(path)
    return str(path) if path.exists() else ""


def contract_view(result: dict, table: str) -> dict:
    """The result with only the output contract's keys per cell (the last line); the JSON file keeps all."""
    keep = {"formation": ("success_rate", "avg_obstacle_distance_m", "collisions", "episodes"),
            "overall": ("following_score", "avg_obstacle_distance_m", "collisions", "episodes")}.get(table)
    if keep is None:
        return result

    def cell(c: dict) -> dict:
        return {k: c[k] for k in keep}

    if table == "formation":
        return {s: {m: cell(c) for m, c in row.items()} for s, row in result.items()}
    return {m: cell(c) for m, c in result.items()}

