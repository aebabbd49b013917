"""`follow-sim report`: docs/results.md, every figure the docs cite, from the project's own commands.

Each `Measurement` is one project command whose last stdout line is JSON. `--rerun NAME ...` (or `all`) runs
them and stores each result as docs/results/NAME.json with the command, commit, date, machine and wall time;
a command that fails or prints no JSON leaves the stored file as it was. The page is then rendered from the
stored files alone, so rendering twice changes only its "Generated" line.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import re
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "results.md"
POLICY = "ONNX policy models/shipped/policy.onnx"


def _flat(d: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in d.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, path + "."))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            # rows such as the SIL's faults: keyed by their own name where they have one
            rows = {str(v.get("fault", i)): {k: x for k, x in v.items() if k != "fault"}
                    for i, v in enumerate(value)}
            out.update(_flat(rows, path + "."))
        elif isinstance(value, (int, float, str, bool)) or value is None:
            out[path] = value
        else:
            out[path] = json.dumps(value)
    return out


def _value(v: object) -> str:
    return format(v, ".5g") if isinstance(v, float) else str(v)


def figures(keys: Iterable[str] | None = None,
            omit: Iterable[str] = ("kind", "robot")) -> Callable[[dict], list[str]]:
    """The result's values restricted to those under `keys`, one bullet per group of siblings: `a.b` x, `a.c`
    y become "- `a`: b x, c y". Fields named in `omit` (a fault row's kind and robot: in its name) are left
    out."""
    wanted = tuple(keys) if keys is not None else None
    dropped = set(omit)

    def render(result: dict) -> list[str]:
        rows = _flat(result)
        if wanted is not None:
            rows = {k: v for k, v in rows.items() if any(k == w or k.startswith(w + ".") for w in wanted)}
        groups: dict[str, list[str]] = {}
        for key, value in rows.items():
            group, _, field = key.rpartition(".")
            if field in dropped:
                continue
            groups.setdefault(group, []).append(f"{field if group else f'`{field}`'} {_value(value)}")
        top = groups.pop("", [])
        return [f"- {', '.join(top)}"] * bool(top) + [f"- `{g}`: {', '.join(f)}" for g, f in groups.items()]

    return render


def table(name: str) -> Callable[[dict], list[str]]:
    """A table as `follow-sim eval --table NAME` prints it (the paper's beside the paper's figures; `hard` per
    scene and method), without its planner line."""
    def render(result: dict) -> list[str]:
        from sim_hil import evaluation, scene_eval  # numpy and the world: only when a table is rendered

        if name == "hard":
            text = scene_eval.markdown(result, POLICY)
        else:
            text = evaluation.markdown(name, result, POLICY)
        return text.rstrip("\n").splitlines()[2:]

    return render


@dataclass(frozen=True)
class Measurement:
    name: str
    title: str
    argv: tuple[str, ...]  # run as sys.executable -m ...
    render: Callable[[dict], list[str]]
    minutes: float  # about, on the 2-core development machine


SIM = ("-m", "sim_hil.cli")
FAULTS = ("faults", "motor_faults", "rearms")
FAULT_RUNS = (  # as tests/sil/test_faults.py runs them
    ("lidar", "lidar unplugged, stalled, spewing garbage", "3", "7",
     ("--fault", "lidar-unplug@3:r0:1.5", "--fault", "lidar-stall@3:r1:1.5",
      "--fault", "lidar-garbage@3:r2:1.5"), FAULTS),
    ("motors", "heartbeat loss, bus-off, axis error, release", "3", "9",
     ("--fault", "can-heartbeat@3:r0:1", "--fault", "can-busoff@3:r1:1", "--fault", "axis-error@3:r2",
      "--fault", "release@6"), FAULTS),
    ("coordinator", "the coordinator killed and restarted", "2", "9", ("--fault", "coordinator-kill@2:3"),
     FAULTS),
    ("membership", "a robot killed, a robot joining", "3", "9",
     ("--fault", "robot-kill@2:r2", "--fault", "robot-join@4:r3"), FAULTS),
    ("link", "a robot's zenoh link cut", "2", "9", ("--fault", "link-cut@2:r1:3"), FAULTS),
    ("occlusion", "the target behind a wall for 5 s", "3", "10", ("--fault", "target-occlude@3:5"),
     (*FAULTS, "target_hidden_longest_s")),
    ("odometry", "r0's wheels 10 % larger than its config says", "2", "25", ("--wheel-bias", "r0=0.10"),
     ("odometry", "following_score_per_robot")),
)
MEASUREMENTS = (
    Measurement("table-formation", "Table I: formation (corridor, circle)",
                (*SIM, "eval", "--table", "formation", "--episodes", "50", "--seed", "0", "--workers", "2",
                 "--out", "out/report/formation"), table("formation"), 8),
    Measurement("table-local", "Table II: the local planner (passing, crossing, random)",
                (*SIM, "eval", "--table", "local", "--episodes", "50", "--seed", "20000",
                 "--out", "out/report/local"), table("local"), 3),
    Measurement("table-overall", "Table III: following in the crowd",
                (*SIM, "eval", "--table", "overall", "--episodes", "50", "--seed", "0", "--workers", "2",
                 "--out", "out/report/overall"), table("overall"), 9),
    Measurement("table-occlusion", "Occlusion: the target behind a wall from every lidar for 5 s",
                (*SIM, "eval", "--table", "occlusion", "--episodes", "80", "--seed", "200", "--hide-at", "3",
                 "--workers", "2", "--out", "out/report/occlusion"), figures(), 5),
    Measurement("table-hard", "The hard suite: doors, corners, a narrow corridor both ways, a dense plaza",
                (*SIM, "eval", "--table", "hard", "--episodes", "10", "--seed", "0", "--workers", "2",
                 "--out", "out/report/hard"), table("hard"), 12),
    Measurement("diagnose-hard", "The hard suite, ours: why the team stops following",
                (*SIM, "diagnose", "--hard", "--episodes", "10", "--seed", "0"),
                figures(tuple(f"{s}.mean" for s in ("corner", "narrow", "plaza", "rooms"))), 6),
    Measurement("sil-crowd", "The main job: the process-level SIL, crowd, 3 robots, 30 s",
                (*SIM, "run", "--scenario", "crowd", "--robots", "3", "--duration", "30", "--out",
                 "out/report/sil"),
                figures(("following_score", "avg_obstacle_distance_m", "collisions", "cpu_cores",
                         "command_gap_max_s", "motor_faults", "rearms", "late_steps", "max_lateness_s")),
                1.5),
    *(Measurement(f"faults-{name}", f"SIL faults (docs/faults.md): {title}",
                  (*SIM, "run", "--scenario", "crowd", "--robots", robots, "--duration", duration,
                   "--no-record", "--out", "out/report/faults", *args), figures(keys), 0.7)
      for name, title, robots, duration, args, keys in FAULT_RUNS),
    Measurement("bench-onboard", "`follow-onboard bench`: the onboard cycle on the shipped crowd replay",
                ("-m", "onboard.cli", "bench", "--replay", "shipped", "--iterations", "1000"),
                figures(omit=("replay", "source")), 0.5),
    Measurement("bench-fleet", "`follow-fleet bench`: one plan of the coordinator",
                ("-m", "fleet.cli", "bench", "--sizes", "10", "100", "--repeats", "30"), figures(), 1),
    Measurement("bench-sim", "`follow-sim bench`: the batch world and the fast fleet",
                (*SIM, "bench"), figures(), 1),
    Measurement("bench-drivers", "`python -m sim_hil.devices.bench`: the drivers on their emulators",
                ("-m", "sim_hil.devices.bench", "--trials", "3"), figures(), 1),
    Measurement("bench-slcan", "`python -m sim_hil.devices.bench_slcan`: the slcan path",
                ("-m", "sim_hil.devices.bench_slcan"), figures(), 1),
    Measurement("bench-compare", "`make bench-compare BASE=3960bc4`: speed as ratios against a base commit",
                (*SIM, "bench-compare", "--base", "3960bc4", "--rounds", "3"), figures(), 3),
)
BY_NAME = {m.name: m for m in MEASUREMENTS}


def _git(*args: str) -> str:
    out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else ""


def commit() -> str:
    """The short commit, `+dirty` when tracked files other than the stored results differ from it."""
    head = _git("rev-parse", "--short", "HEAD") or "unknown"
    measured = ("--", ".", ":!docs/results", ":!docs/results.md")  # what a rerun writes is not the code
    changed = _git("status", "--porcelain", "--untracked-files=no", *measured)
    return head + ("+dirty" if changed else "")


def machine() -> str:
    model = ""
    try:
        model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("model name")), "")
    except OSError:
        pass
    return f"{os.cpu_count()} cores {platform.machine()} {model}, Python {platform.python_version()}".strip()


def rerun(m: Measurement, results: Path = RESULTS, log: Callable[[str], None] = print) -> dict:
    """Run `m` and store its result; raises RuntimeError (and stores nothing) if it fails."""
    log(f"report: {m.name} (about {m.minutes:g} min): {' '.join(m.argv[1:])}")
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, *m.argv], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    lines = out.stdout.strip().splitlines()
    if out.returncode != 0 or not lines:
        raise RuntimeError(f"{m.name}: exit {out.returncode}, last line {lines[-1:]!r}")
    try:
        result = json.loads(lines[-1])
    except json.JSONDecodeError as exc:
        raise RuntimeError(f"{m.name}: the last stdout line is not JSON: {exc}") from exc
    record = {"name": m.name, "command": " ".join(m.argv[1:]), "commit": commit(),
              "date": dt.date.today().isoformat(), "machine": machine(),
              "wall_s": round(time.monotonic() - t0, 1), "result": result}
    results.mkdir(parents=True, exist_ok=True)
    (results / f"{m.name}.json").write_text(json.dumps(record, indent=1, allow_nan=False) + "\n")
    return record


def render(results: Path = RESULTS, today: str | None = None) -> str:
    """The page, from the stored records (a missing one is named, not invented). The machine most records
    were measured on is named once at the top; a record from another machine names its own."""
    paths = {m.name: results / f"{m.name}.json" for m in MEASUREMENTS}
    records = {name: json.loads(p.read_text()) for name, p in paths.items() if p.exists()}
    machines = Counter(r["machine"] for r in records.values())
    usual = min(machines, key=lambda k: (-machines[k], k)) if machines else "-"
    lines = ["# Results", "", f"Generated by `follow-sim report` on {today or dt.date.today().isoformat()}.",
             "Every figure below is the stored output of the command above it (docs/results/NAME.json);",
             "`follow-sim report --rerun NAME` measures one again. Machines differ by 2-3x: compare speed as",
             "ratios on one machine (`make bench-compare`). Every table runs the shipped policy",
             "(models/shipped/policy.onnx); `--out DIR` is left out of the commands shown.",
             f"Machine, unless a record names another: {usual}.", ""]
    for m in MEASUREMENTS:
        lines += [f"## {m.title}", ""]
        rec = records.get(m.name)
        if rec is None:
            lines += [f"Not measured yet: `follow-sim report --rerun {m.name}`.", ""]
            continue
        cmd = rec["command"].replace("sim_hil.cli", "follow-sim").replace("onboard.cli", "follow-onboard")
        cmd = re.sub(r" --out \S+", "", cmd.replace("fleet.cli", "follow-fleet"))
        where = "" if rec["machine"] == usual else f", {rec['machine']}"
        lines += [f"`{cmd}`: commit {rec['commit']}, {rec['date']}{where}, {rec['wall_s']} s.", ""]
        lines += [*m.render(rec["result"]), ""]
    return "\n".join(lines)


def main(names: list[str], page: Path = PAGE, results: Path = RESULTS) -> int:
    """Rerun `names` (`all`: every measurement), then rewrite the page. 1 if any rerun failed."""
    wanted = [m.name for m in MEASUREMENTS] if "all" in names else names
    unknown = [n for n in wanted if n not in BY_NAME]
    if unknown:
        raise SystemExit(f"unknown measurement(s) {unknown}; known: {', '.join(BY_NAME)}, all")
    failed = []
    for name in wanted:
        try:
            rerun(BY_NAME[name], results, log=lambda s: print(s, file=sys.stderr, flush=True))
        except RuntimeError as exc:
            print(f"report: {exc}", file=sys.stderr)
            failed.append(name)
    page.write_text(render(results))
    print(json.dumps({"page": str(page), "rerun": wanted, "failed": failed}))
    return 1 if failed else 0
