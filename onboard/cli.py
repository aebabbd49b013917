"""`follow-onboard`: the robot's command line. Subcommands: `run` (the daemon), `check` (the technician's
device probe), `bench` (pipeline latency)."""

from __future__ import annotations

import argparse
import logging
import sys


def _bench(args: argparse.Namespace) -> int:
    from onboard.bench import main as bench_main

    return bench_main(args)


def _check(args: argparse.Namespace) -> int:
    from onboard.check import run

    return run(args)


def _run(args: argparse.Namespace) -> int:
    from msgs.errors import ConfigError
    from msgs.transport_security import require_secure
    from onboard.drivers.errors import DriverError
    from onboard.robot_config import load_robot_config

    log = logging.getLogger("onboard.cli")
    overrides = {"fleet": args.fleet, "robot_id": args.robot_id, "model": args.model,
                 "lidar_port": args.lidar_port, "motors_channel": args.motors_channel,
                 "listen": args.listen, "connect": args.connect, "zenoh_mode": args.zenoh_mode,
                 "zenoh_config": args.zenoh_config}
    try:
        cfg = load_robot_config(args.config, overrides)
        require_secure(cfg.zenoh, "follow-onboard run", "robot")
    except ConfigError as exc:
        log.error("config error: %s", exc)
        return 2
    from onboard.daemon import run_daemon

    try:
        return run_daemon(cfg)
    except DriverError as exc:
        log.error("onboard event=device_error error=%s", exc)
        return 1


def add_run(sub) -> None:
    p = sub.add_parser("run", help="the onboard daemon: drivers, core, zenoh, systemd notify")
    p.add_argument("--config", default=None, help="robot TOML (systemd/robot.example.toml shows every table)")
    p.add_argument("--fleet", default=None, help="override: fleet name")
    p.add_argument("--robot-id", default=None, help="override: [core] robot_id")
    p.add_argument("--model", default=None, help="override: [core] model_path ('' = dynamic-window planner)")
    p.add_argument("--lidar-port", default=None, help="override: [lidar] port")
    p.add_argument("--motors-channel", default=None, help="override: [motors] channel")
    p.add_argument("--listen", nargs="*", default=None, help="override: [zenoh] listen endpoints")
    p.add_argument("--connect", nargs="*", default=None, help="override: [zenoh] connect endpoints")
    p.add_argument("--zenoh-mode", default=None, choices=("peer", "client"), help="override: [zenoh] mode")
    p.add_argument("--zenoh-config", default=None, help="override: [zenoh] config_file")
    p.set_defaults(func=_run)


def add_check(sub) -> None:
    from onboard.check import add_arguments

    p = sub.add_parser("check", help="probe the lidar and the motor controllers; PASS/FAIL per probe")
    add_arguments(p)
    p.set_defaults(func=_check)


def add_bench(sub) -> None:
    bench = sub.add_parser(
        "bench", help="scan-to-command latency of the full pipeline, JSON on the last line"
    )
    bench.add_argument("--iterations", type=int, default=2000, help="timed cycles")
    bench.add_argument("--warmup", type=int, default=100, help="untimed cycles first")
    bench.add_argument("--replay", metavar="FILE", default=None,
                       help="time the core over a recording of a robot's inputs (follow-sim record-replay); "
                            "'shipped': onboard/replays/crowd-r0.sfreplay")
    bench.set_defaults(func=_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="follow-onboard", description=__doc__)
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    sub = parser.add_subparsers(dest="command", required=True)
    add_run(sub)
    add_check(sub)
    add_bench(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(name)s %(levelname)s %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
