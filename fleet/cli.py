"""`follow-fleet`: the coordinator's command line. Each subcommand registers itself in `build_parser`."""

from __future__ import annotations

import argparse
import sys


def _bench(args: argparse.Namespace) -> int:
    from fleet import bench

    return bench.main(tuple(args.sizes), args.repeats, args.seed)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="follow-fleet", description="fleet coordinator: formation planning")
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser("bench", help="time one formation plan for N robots (JSON on the last line)")
    bench.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 10, 30, 100], help="robot counts N")
    bench.add_argument("--repeats", type=int, default=100, help="timed plans per N")
    bench.add_argument("--seed", type=int, default=0, help="scene seed")
    bench.set_defaults(func=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
