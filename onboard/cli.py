"""`follow-onboard`: the robot's command line. Subcommands: `bench` (more are added beside it)."""

from __future__ import annotations

import argparse
import logging
import sys


def _bench(args: argparse.Namespace) -> int:
    from onboard.bench import main as bench_main

    return bench_main(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="follow-onboard", description=__doc__)
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser(
        "bench", help="scan-to-command latency of the full pipeline, JSON on the last line"
    )
    bench.add_argument("--iterations", type=int, default=2000, help="timed cycles")
    bench.add_argument("--warmup", type=int, default=100, help="untimed cycles first")
    bench.set_defaults(func=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(name)s %(levelname)s %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
