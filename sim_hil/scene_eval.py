"""`follow-sim eval --scenario FILE_OR_NAME ...`: Table III's methods on any scenes, with Table III's metrics;
`--table hard`: the same on the shipped hard suite (sim_hil/scenarios/hard/*.toml).

Each scene is loaded once up front (a bad file fails before any episode runs, with the loader's error naming
the key); episodes then run through `sim_hil.evaluation.evaluate_cells`, so episode k of every method meets
the same seed `seed + k`. The result is keyed by each scenario's `name`:
`{SCENE: {METHOD: {following_score, success_rate, avg_obstacle_distance_m, collisions, episodes}}}`; the
JSON file under `--out` keeps every figure of `evaluation.summarize`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from msgs.errors import ConfigError
from sim_hil import evaluation as ev
from sim_hil.scenarios import ScenarioError, load_scenario
from sim_hil.scenarios.loader import HARD

METHODS = tuple(ev.OVERALL_METHODS)  # single, fixed, ours
CONTRACT = ("following_score", "success_rate", "avg_obstacle_distance_m", "collisions", "episodes")


def parse_methods(text: str) -> tuple[str, ...]:
    methods = tuple(m.strip() for m in text.split(",") if m.strip())
    unknown = [m for m in methods if m not in METHODS]
    if not methods or unknown:
        raise ConfigError(f"methods must be a comma-separated subset of {','.join(METHODS)}; got {text!r}")
    return methods


def load_scenes(refs: list[str]) -> dict[str, str]:
    """{scenario name: what to load it by} (files made absolute for the pool's workers). Raises
    ScenarioError for a bad file or two scenes of one name."""
    scenes: dict[str, str] = {}
    for ref in refs:
        sc = load_scenario(ref)
        if sc.name in scenes:
            raise ScenarioError(f"two scenes are named {sc.name!r} ({scenes[sc.name]}, {ref}): rename one")
        is_file = ref.endswith(".toml") or "/" in ref
        scenes[sc.name] = str(Path(ref).resolve()) if is_file else ref
    return scenes


def hard_scenes() -> dict[str, str]:
    """The hard suite: doors between rooms, a corridor with corners, a narrow corridor with people both ways,
    a dense open crowd (docs/scenarios.md)."""
    return load_scenes([str(p) for p in sorted(HARD.glob("*.toml"))])


def scenes_table(scenes: dict[str, str], methods: tuple[str, ...], episodes: int, seed: int,
                 duration: float | None = None, **kw) -> dict[str, dict[str, dict]]:
    """{scene: {method: evaluation.summarize cell}}; `duration` None: each scene's own."""
    cells = {}
    for name, ref in scenes.items():
        d = duration or load_scenario(ref).duration
        for method in methods:
            mode, robots = ev.OVERALL_METHODS[method]
            cells[(name, method)] = (ref, mode, robots, d)
    out = ev.evaluate_cells(cells, episodes, seed, **kw)
    return {name: {method: out[(name, method)] for method in methods} for name in scenes}


def contract_view(result: dict) -> dict:
    return {s: {m: {k: c[k] for k in CONTRACT} for m, c in row.items()} for s, row in result.items()}


def markdown(result: dict, planner: str) -> str:
    lines = [f"Planner: {planner}.", "", "| scene | method | following score | success | average distance | "
             "collisions (episodes) | episodes |", "|---|---|---|---|---|---|---|"]
    for scene, row in result.items():
        for method, c in row.items():
            lines.append(f"| {scene} | {method} | {c['following_score']:.1f} % "
                         f"| {100 * c['success_rate']:.0f} % | {c['avg_obstacle_distance_m']:.3f} m "
                         f"| {c['collisions']} | {c['episodes']} |")
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> Path:
    """Following score and success rate per scene, one bar per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(result)
    methods = list(next(iter(result.values())))
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 2.5 * len(scenes)), 4))
    x, width = np.arange(len(scenes)), 0.8 / len(methods)
    for ax, key, label, scale in ((axes[0], "following_score", "following score (%)", 1),
                                  (axes[1], "success_rate", "success rate (%)", 100)):
        for i, method in enumerate(methods):
            ax.bar(x + (i - (len(methods) - 1) / 2) * width, [scale * result[s][method][key] for s in scenes],
                   width, label=method)
        ax.set_xticks(x, scenes)
        ax.set_ylabel(label)
        ax.set_ylim(0, 105)
    axes[0].legend(fontsize=8)
    fig.suptitle("follow-sim eval --scenario")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(result: dict, out: Path, meta: dict, name: str = "scenes") -> dict[str, str]:
    """`out/NAME.json`, `.md` and `.png`."""
    text = markdown(result, meta["planner"])
    return ev.save_outputs(name, result, out, meta, text, lambda path: plot(result, path))
