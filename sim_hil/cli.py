"""`follow-sim`: the simulator's command line. One subcommand per module (`bench`, `demo`, `eval`); each
subcommand registers itself with an `add_*` function in `build_parser`, so later ones (`run`) slot in the same
way."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path


def _bench(args: argparse.Namespace) -> int:
    from sim_hil.bench import BenchConfig, run_bench

    cfg = BenchConfig(
        worlds=args.worlds,
        robots=args.robots,
        beams=args.beams,
        pedestrians=args.pedestrians,
        shapes=args.shapes,
        steps=args.steps,
        seed=args.seed,
        fleet_seconds=args.fleet_seconds,
        plan_rate_hz=args.plan_rate,
    )
    print(json.dumps(run_bench(cfg)))
    return 0


def add_bench(sub) -> None:
    p = sub.add_parser("bench", help="time the batch world and the fast fleet; JSON on the last line")
    p.add_argument("--worlds", type=int, default=64)
    p.add_argument("--robots", type=int, default=3)
    p.add_argument("--beams", type=int, default=360)
    p.add_argument("--pedestrians", type=int, default=10)
    p.add_argument("--shapes", type=int, default=20, help="static obstacles per world, besides the walls")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fleet-seconds", type=float, default=20.0,
                   help="simulated seconds of the fast fleet for fleet_realtime_factor (0: skip)")
    p.add_argument("--plan-rate", type=float, default=5.0, help="the fast fleet's coordinator rate, Hz")
    p.set_defaults(func=_bench)


def _demo(args: argparse.Namespace) -> int:
    from sim_hil.demo import run_demo

    print(json.dumps(run_demo(args.scenario, args.seed, args.robots, Path(args.out), args.duration)))
    return 0


def add_demo(sub) -> None:
    p = sub.add_parser("demo", help="a scenario with scripted followers: metrics as JSON and a top-down PNG")
    p.add_argument("--scenario", default="crowd", help="a shipped name or a path to a .toml file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--robots", type=int, default=None, help="override the scenario's robot count")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: the scenario's)")
    p.add_argument("--out", default="out/demo.png")
    p.set_defaults(func=_demo)


def _eval(args: argparse.Namespace) -> int:
    from msgs.errors import ConfigError
    from sim_hil import evaluation as ev

    model = ev.resolve_model(args.planner, args.model)
    planner = f"ONNX policy {model}" if model else "dynamic-window (classical) planner"
    out = Path(args.out)
    if args.workers is None:
        args.workers = ev.default_workers()
    meta = {"episodes": args.episodes, "seed": args.seed, "planner": planner, "plan_rate_hz": args.plan_rate}
    if (args.table is None) == (not args.scenario):
        print("follow-sim eval: give --table or --scenario (one or more), not both", file=sys.stderr)
        return 2
    if args.scenario or args.table == "hard":
        run = _eval_scenes
    else:
        run = _eval_occlusion if args.table == "occlusion" else _eval_paper
    try:
        files, text, last = run(args, model, out, meta)
    except ConfigError as exc:  # a bad scene file (ScenarioError names the key) or --methods
        print(f"follow-sim eval: {exc}", file=sys.stderr)
        return 2
    written = " ".join(f"{k}={v}" for k, v in files.items())
    logging.getLogger(__name__).info("eval table=%s %s", args.table, written)
    print(text, file=sys.stderr)
    print(json.dumps(last))
    return 0


def _eval_paper(args: argparse.Namespace, model: str, out: Path, meta: dict) -> tuple[dict, str, dict]:
    """One of the paper's tables: (files written, markdown, the output contract's JSON)."""
    from tqdm import tqdm

    from sim_hil import evaluation as ev

    if args.table == "local":
        from sim_hil.local_eval import LOCAL_SCENES
        from sim_hil.scenarios import load_scenario

        total = sum(load_scenario(s).steps for s in LOCAL_SCENES)  # episodes of a scene step together
        with tqdm(total=total, desc="eval local", unit="step", file=sys.stderr) as bar:
            result = ev.local_table(args.episodes, args.seed, model, progress=bar.update)
    else:
        cells = ev.formation_cells() if args.table == "formation" else ev.overall_cells(args.duration)
        with tqdm(total=len(cells) * args.episodes, desc=f"eval {args.table}", unit="episode",
                  file=sys.stderr) as bar:
            run = ev.formation_table if args.table == "formation" else ev.overall_table
            kw = {"duration": args.duration} if args.table == "overall" else {}
            result = run(args.episodes, args.seed, model_path=model, plan_rate_hz=args.plan_rate,
                         workers=args.workers, out=out, progress=bar.update, **kw)
    files = ev.write_outputs(args.table, result, out, meta)
    return files, ev.markdown(args.table, result, meta["planner"]), ev.contract_view(result, args.table)


def _eval_scenes(args: argparse.Namespace, model: str, out: Path, meta: dict) -> tuple[dict, str, dict]:
    """Any scenes, any of Table III's methods (sim_hil.scene_eval): (files written, markdown, the JSON)."""
    from tqdm import tqdm

    from sim_hil import scene_eval as se

    methods = se.parse_methods(args.methods)
    name = args.table or "scenes"
    scenes = se.hard_scenes() if args.table == "hard" else se.load_scenes(args.scenario)
    with tqdm(total=len(scenes) * len(methods) * args.episodes, desc=f"eval {name}", unit="episode",
              file=sys.stderr) as bar:
        result = se.scenes_table(scenes, methods, args.episodes, args.seed, args.duration, model_path=model,
                                 plan_rate_hz=args.plan_rate, workers=args.workers, out=out,
                                 progress=bar.update)
    files = se.write_outputs(result, out, {**meta, "scenes": scenes, "methods": list(methods)}, name)
    return files, se.markdown(result, meta["planner"]), se.contract_view(result)


def _eval_occlusion(args: argparse.Namespace, model: str, out: Path, meta: dict) -> tuple[dict, str, dict]:
    """The occlusion table (sim_hil.occlusion_eval): (files written, markdown, its summary)."""
    from tqdm import tqdm

    from sim_hil import occlusion_eval as oe

    with tqdm(total=args.episodes, desc="eval occlusion", unit="episode", file=sys.stderr) as bar:
        result = oe.occlusion_table(args.episodes, args.seed, model, args.hide_at, args.hide,
                                    workers=args.workers, progress=bar.update)
    files = oe.write_outputs(result, out, {**meta, "hide_at_s": args.hide_at, "hide_s": args.hide})
    return files, oe.markdown(result, meta["planner"]), result["summary"]


def add_eval(sub) -> None:
    p = sub.add_parser("eval", help="the paper's tables in the fast simulator: JSON, markdown and plots")
    p.add_argument("--table", choices=("formation", "local", "overall", "occlusion", "hard"), default=None,
                   help="formation: Table I; local: Table II; overall: Table III; occlusion: the target "
                        "behind a wall from every lidar (sim_hil.occlusion_eval); hard: Table III's methods "
                        "on the hard suite, sim_hil/scenarios/hard (as --scenario)")
    p.add_argument("--scenario", action="append", default=[], metavar="FILE_OR_NAME",
                   help="instead of --table: this scene (a shipped name or a TOML file; repeatable) with "
                        "--methods, Table III's metrics per scene (sim_hil.scene_eval)")
    p.add_argument("--methods", default="single,fixed,ours",
                   help="--scenario and --table hard: which of Table III's")
    p.add_argument("--episodes", type=int, default=50, help="episodes per cell")
    p.add_argument("--seed", type=int, default=0, help="episode k of every cell runs with seed S + k")
    p.add_argument("--planner", choices=("auto", "policy", "classical"), default="auto",
                   help="local planner: the ONNX policy, the dynamic-window planner, or the policy when "
                        "models/shipped/policy.onnx exists")
    p.add_argument("--model", default=None, help="ONNX policy (default: models/shipped/policy.onnx)")
    p.add_argument("--plan-rate", type=float, default=5.0, help="coordinator planning rate, Hz")
    p.add_argument("--duration", type=float, default=None,
                   help="overall and --scenario: episode length, s (default: the scene's own)")
    p.add_argument("--hide-at", type=float, default=3.0, help="occlusion only: the hide begins, s")
    p.add_argument("--hide", type=float, default=5.0, help="occlusion only: how long the target is hidden, s")
    p.add_argument("--workers", type=int, default=None,
                   help="episodes run in a pool of this many processes (default: one per usable core)")
    p.add_argument("--out", default="out/eval", help="folder for JSON, markdown and PNG")
    p.set_defaults(func=_eval)


def _record_replay(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim_hil.replay_record import record
    from sim_hil.sil.run import resolve_model

    with tqdm(total=args.cycles, desc="record-replay", unit="cycle", file=sys.stderr) as bar:
        model = resolve_model(args.model)
        result = record(args.out, args.scenario, args.seed, args.robot, args.cycles, model,
                        progress=bar.update)
    print(json.dumps(result))
    return 0


def _diagnose(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from msgs.errors import ConfigError
    from sim_hil import evaluation as ev
    from sim_hil.diagnose import diagnose
    from sim_hil.scene_eval import hard_scenes, load_scenes

    if args.method not in ev.OVERALL_METHODS:
        print(f"follow-sim diagnose: --method is one of {', '.join(ev.OVERALL_METHODS)}", file=sys.stderr)
        return 2
    if bool(args.scenario) == args.hard:
        print("follow-sim diagnose: give --scenario (one or more) or --hard", file=sys.stderr)
        return 2
    try:
        scenes = hard_scenes() if args.hard else load_scenes(args.scenario)
    except ConfigError as exc:  # and ScenarioError: the loader's error names the file and key
        print(f"follow-sim diagnose: {exc}", file=sys.stderr)
        return 2
    model = ev.resolve_model(args.planner, args.model)
    result = {}
    with tqdm(total=args.episodes * len(scenes), desc=f"diagnose {args.method}", unit="episode",
              file=sys.stderr) as bar:
        for name, ref in scenes.items():
            result[name] = diagnose(ref, args.method, args.episodes, args.seed, model, args.wrong,
                                    progress=bar.update)
    print(json.dumps(result))
    return 0


def add_diagnose(sub) -> None:
    p = sub.add_parser("diagnose", help="why the team stopped following: each lost step's cause over "
                                        "fast-fleet episodes (sim_hil.diagnose); JSON on the last line")
    p.add_argument("--scenario", action="append", default=[],
                   help="a shipped scenario name or a scenario TOML (repeatable)")
    p.add_argument("--hard", action="store_true", help="the hard suite (sim_hil/scenarios/hard)")
    p.add_argument("--method", default="ours", help="single, fixed or ours")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0, help="episode k runs with seed + k, as in eval")
    p.add_argument("--wrong", type=float, default=1.0,
                   help="an estimate this far from the true target is someone else's, m")
    p.add_argument("--planner", choices=("auto", "policy", "classical"), default="auto")
    p.add_argument("--model", default=None, help="ONNX policy (default: models/shipped/policy.onnx)")
    p.set_defaults(func=_diagnose)


def add_record_replay(sub) -> None:
    p = sub.add_parser("record-replay", help="one robot's inputs from a fast-fleet run, for follow-onboard "
                                             "bench --replay (onboard.replay)")
    p.add_argument("--scenario", default="crowd")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--robot", type=int, default=0, help="index of the robot whose inputs are recorded")
    p.add_argument("--cycles", type=int, default=600)
    p.add_argument("--model", default="auto", help="ONNX policy; auto: the shipped one")
    p.add_argument("--out", required=True, help="the replay file to write")
    p.set_defaults(func=_record_replay)


def _bench_compare(args: argparse.Namespace) -> int:
    from sim_hil.bench_compare import compare

    print(json.dumps(compare(args.base, args.rounds)))
    return 0


def add_bench_compare(sub) -> None:
    p = sub.add_parser("bench-compare", help="the benchmarks here and at a base commit, alternately; the "
                                             "JSON of the ratios of the medians on the last line")
    p.add_argument("--base", required=True, help="the base commit (checked out into a temporary worktree)")
    p.add_argument("--rounds", type=int, default=3, help="runs of every benchmark on each side")
    p.set_defaults(func=_bench_compare)


def _bench_estop(args: argparse.Namespace) -> int:
    from sim_hil.sil import estop_bench

    return estop_bench.run(args)


def add_bench_estop(sub) -> None:
    p = sub.add_parser("bench-estop", help="follow-fleet estop and the console's key: time to zero wheel "
                                           "commands on every emulated controller (sim_hil.sil.estop_bench)")
    p.add_argument("--tries", type=int, default=20, help="e-stops measured per way (CLI, console)")
    p.add_argument("--robots", type=int, default=3, help="robots in the fleet")
    p.add_argument("--scenario", default="crowd", help="a shipped scenario name or a scenario TOML")
    p.add_argument("--model", default="auto",
                   help="the robots' policy: 'auto' the shipped one, '' the dynamic-window planner")
    p.add_argument("--out", default="out/estop-bench", help="run folder parent (configs, logs)")
    p.add_argument("--seed", type=int, default=0, help="world seed")
    p.set_defaults(func=_bench_estop)


def _report(args: argparse.Namespace) -> int:
    from sim_hil import report

    return report.main(args.rerun, Path(args.page), Path(args.results))


def add_report(sub) -> None:
    from sim_hil.report import MEASUREMENTS, PAGE, RESULTS

    names = ", ".join(f"{m.name} (~{m.minutes:g} min)" for m in MEASUREMENTS)
    p = sub.add_parser("report", help="rewrite docs/results.md from the stored measurements (docs/results/), "
                                      "rerunning the named ones first")
    p.add_argument("--rerun", nargs="*", default=[], metavar="NAME",
                   help=f"measure these again first ('all' for every one): {names}")
    p.add_argument("--page", default=str(PAGE), help="the page to write")
    p.add_argument("--results", default=str(RESULTS), help="the folder of stored measurements")
    p.set_defaults(func=_report)


def _wheel_bias(text: str) -> tuple[str, float]:
    robot, sep, value = text.partition("=")
    try:
        if not sep:
            raise ValueError
        return robot, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ROBOT=FRACTION, e.g. r0=0.05") from None


def _run(args: argparse.Namespace) -> int:
    from msgs.errors import ConfigError
    from sim_hil.sil.run import SilConfig, StartupError, format_result, run_sil

    cfg = SilConfig(scenario=args.scenario, robots=args.robots, seed=args.seed, out=Path(args.out),
                    model="auto" if args.model is None else args.model, world_hz=args.world_hz,
                    fleet_mode=args.mode, record_mcap=not args.no_record, faults=tuple(args.fault),
                    wheel_bias=dict(args.wheel_bias), soak_warmup=args.soak_warmup,
                    redesignate_after=args.redesignate_after, startup_timeout=args.ready_timeout,
                    ros2=args.ros2)

    def progress(text: str) -> None:
        print(f"[follow-sim run] {text}", file=sys.stderr, flush=True)

    try:
        result = run_sil(cfg, args.duration, progress)
    except ConfigError as exc:  # and ScenarioError: a bad scenario, fault or robot name
        print(f"follow-sim run: {exc}", file=sys.stderr)
        return 2
    except StartupError as exc:  # the fleet did not come up; its processes are stopped already
        print(f"follow-sim run: the fleet did not start: {exc}", file=sys.stderr)
        print(json.dumps(exc.details))
        return 3
    progress(format_result(result))
    print(json.dumps(result))
    return 0 if result["clean_exit"] else 1


RUN_EXIT_CODES = """exit codes:
  0  the run finished and every process exited cleanly; the metrics JSON is the last stdout line
  1  the run finished but some process did not exit cleanly (the metrics JSON says which)
  2  a bad scenario, fault or robot name
  3  the fleet did not start: a process exited during start-up, or not every process was ready within
     --ready-timeout (too many robots for this machine?). The last stdout line is then
     {"error": ..., "not_ready": {NAME: {"running", "returncode", "status", "log_tail"}}, "ready": [...],
      "run_dir": ...}; every process is stopped."""


def add_run(sub) -> None:
    p = sub.add_parser("run", help="the process-level SIL: real follow-onboard and follow-fleet processes "
                                   "against emulated devices, the world in real time; metrics JSON last",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=RUN_EXIT_CODES)
    p.add_argument("--scenario", default="crowd", help="a shipped name or a path to a scenario .toml")
    p.add_argument("--robots", type=int, default=None, help="override the scenario's robot count")
    p.add_argument("--duration", type=float, default=30.0, help="measured run, wall seconds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/sil", help="parent folder of the run folder")
    p.add_argument("--model", default=None,
                   help="ONNX policy for every robot; '' = dynamic-window planner (default: "
                        "models/shipped/policy.onnx when it exists)")
    p.add_argument("--mode", default="potential", choices=("potential", "fixed", "single"),
                   help="the coordinator's formation mode")
    p.add_argument("--world-hz", type=float, default=20.0, help="world steps per second (>= 10)")
    p.add_argument("--ready-timeout", type=float, default=60.0, metavar="S",
                   help="every process up and every robot holding a plan within S s, or exit code 3")
    p.add_argument("--no-record", action="store_true", help="no MCAP recording by the coordinator")
    p.add_argument("--ros2", action="store_true",
                   help="[ros2] enabled in every process: the ROS 2 face's topics too (docs/ros2.md)")
    p.add_argument("--fault", type=_fault, action="append", default=[], metavar="KIND@T[:ROBOT][:DURATION]",
                   help="inject a fault T s into the run (repeatable; kinds and figures: docs/faults.md)")
    p.add_argument("--wheel-bias", type=_wheel_bias, action="append", default=[], metavar="ROBOT=FRACTION",
                   help="that robot's true wheel radius is (1 + FRACTION) x the nominal: odometry drift")
    p.add_argument("--soak-warmup", type=float, default=None, metavar="S",
                   help="soak figures: each process's memory after S s and at the end; tracebacks in logs")
    p.add_argument("--redesignate-after", type=float, default=None, metavar="S",
                   help="soak: when no robot has tracked the target for S s, the operator designates it "
                   "again at its true position (counted in the soak figures)")
    p.set_defaults(func=_run)


def _fault(text: str):
    from sim_hil.sil.faults import parse_fault

    try:
        return parse_fault(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="follow-sim", description=__doc__.split("\n")[0])
    parser.add_argument("--log-level", default="INFO")
    sub = parser.add_subparsers(dest="command", required=True)
    add_bench(sub)
    add_demo(sub)
    add_eval(sub)
    add_run(sub)
    add_record_replay(sub)
    add_diagnose(sub)
    add_bench_compare(sub)
    add_bench_estop(sub)
    add_report(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
