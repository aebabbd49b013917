"""`follow-sim bench-compare --base REV` (`make bench-compare BASE=REV`): speed as ratios against a base
commit, side by side in one run.

The base is checked out into a temporary git worktree. The same benchmark commands then run there and here,
`--rounds` times each, with this venv's Python (each checkout's own packages come first on its path):
`follow-onboard bench`, `follow-fleet bench --sizes 10 100`, `follow-sim bench`, and here also
`follow-onboard bench --replay shipped` right after its synthetic run. Each command runs on both sides back
to back, the side that goes first alternating by round: the machine's speed drifts over minutes, so the two
sides of a ratio are measured as close together as they can be. The last line is the JSON of the ratios of
the medians over rounds: a speedup is base time / head time, a gain head rate / base rate, and
`replay_over_synthetic_p50` is the crowd replay's cycle p50 over the synthetic bench's cycle p50 at head
(both with the heading correction).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path
from statistics import median

ROOT = Path(__file__).resolve().parent.parent

COMMANDS = {
    "onboard": ["-m", "onboard.cli", "bench", "--iterations", "1000"],
    "fleet": ["-m", "fleet.cli", "bench", "--sizes", "10", "100", "--repeats", "30"],
    "sim": ["-m", "sim_hil.cli", "bench"],
}
REPLAY = ["-m", "onboard.cli", "bench", "--replay", "shipped", "--iterations", "1000"]


def _run(cwd: Path, argv: list[str], log) -> dict:
    out = subprocess.run([sys.executable, *argv], cwd=cwd, capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} in {cwd} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    result = json.loads(out.stdout.strip().splitlines()[-1])
    log(f"  {cwd.name}: {' '.join(argv[1:3])} done")
    return result


def _figures(onboard: dict, fleet: dict, sim: dict) -> dict[str, float]:
    return {"onboard_p50": onboard["total_ms_p50"], "onboard_p99": onboard["total_ms_p99"],
            "plan_n10": fleet["plan_ms_p50"]["10"], "plan_n100": fleet["plan_ms_p50"]["100"],
            "realtime_factor": sim["fleet_realtime_factor"], "world_steps": sim["world_robot_steps_per_s"]}


def compare(base: str, rounds: int = 3, log=lambda text: print(text, file=sys.stderr, flush=True)) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-base-") as tmp:
        tree = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), base], check=True,
                       capture_output=True, text=True)
        try:
            runs: dict[str, list[dict[str, float]]] = {"base": [], "head": []}
            replay: list[float] = []
            synthetic: list[float] = []
            for k in range(rounds):
                log(f"round {k + 1}/{rounds}")
                sides = (("base", tree), ("head", ROOT))[:: 1 if k % 2 == 0 else -1]
                results: dict[str, dict[str, dict]] = {"base": {}, "head": {}}
                for key, argv in COMMANDS.items():
                    for name, cwd in sides:
                        results[name][key] = _run(cwd, argv, log)
                        if name == "head" and key == "onboard":
                            synthetic.append(results[name][key]["cycle_ms_p50"])
                            replay.append(_run(cwd, REPLAY, log)["cycle_ms_p50"])
                for name, r in results.items():
                    runs[name].append(_figures(r["onboard"], r["fleet"], r["sim"]))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                           capture_output=True)
    med = {name: {key: median(r[key] for r in rs) for key in rs[0]} for name, rs in runs.items()}
    b, h = med["base"], med["head"]
    ratios = {
        "onboard_p50_speedup": b["onboard_p50"] / h["onboard_p50"],
        "onboard_p99_speedup": b["onboard_p99"] / h["onboard_p99"],
        "plan_n10_speedup": b["plan_n10"] / h["plan_n10"],
        "plan_n100_speedup": b["plan_n100"] / h["plan_n100"],
        "realtime_factor_gain": h["realtime_factor"] / b["realtime_factor"],
        "world_steps_gain": h["world_steps"] / b["world_steps"],
        "replay_over_synthetic_p50": median(replay) / median(synthetic),
    }
    log(json.dumps({"base": base, "rounds": rounds, "medians": med}))
    return {k: round(v, 3) for k, v in ratios.items()}
