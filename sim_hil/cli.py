"""`follow-sim`: the simulator's command line. One subcommand per module: `bench` and `demo` now; each
subcommand registers itself with an `add_*` function, so later ones (`run`, `eval`) slot in the same way."""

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
    )
    print(json.dumps(run_bench(cfg)))
    return 0


def add_bench(sub) -> None:
    p = sub.add_parser("bench", help="time the batch world (steps + lidar scans); JSON on the last line")
    p.add_argument("--worlds", type=int, default=64)
    p.add_argument("--robots", type=int, default=3)
    p.add_argument("--beams", type=int, default=360)
    p.add_argument("--pedestrians", type=int, default=10)
    p.add_argument("--shapes", type=int, default=20, help="static obstacles per world, besides the walls")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="follow-sim", description=__doc__.split("\n")[0])
    parser.add_argument("--log-level", default="INFO")
    sub = parser.add_subparsers(dest="command", required=True)
    add_bench(sub)
    add_demo(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
