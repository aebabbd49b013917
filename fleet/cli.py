"""`follow-fleet`: the coordinator's command line. Each subcommand registers itself in `build_parser`.

    follow-fleet run --config fleet.toml [--mode potential|fixed|single] [--record FILE.mcap] [--foxglove]
    follow-fleet status [--watch]            (--connect tcp/HOST:PORT or --config fleet.toml)
    follow-fleet estop [--robot ID] | release [--robot ID] | target --at X Y
    follow-fleet bench | config-docs [--update docs/configuration.md]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from msgs.errors import ConfigError


def _bench(args: argparse.Namespace) -> int:
    from fleet import bench

    return bench.main(tuple(args.sizes), args.repeats, args.seed)


def _run(args: argparse.Namespace) -> int:
    from fleet import daemon, fleet_config

    cfg = fleet_config.load(args.config, mode=args.mode, fleet=args.fleet, plan_rate=args.plan_rate,
                            listen=args.listen, connect=args.connect)
    if args.record and Path(args.record).exists():
        print(f"follow-fleet run: {args.record} exists; a recording never overwrites one", file=sys.stderr)
        return 2
    port = args.foxglove_port if args.foxglove else None
    return daemon.main(cfg, record=args.record, foxglove_port=port, foxglove_host=args.foxglove_host)


def _config_docs(args: argparse.Namespace) -> int:
    from fleet import config_docs

    if args.update:
        changed = config_docs.update(args.update)
        print(f"{args.update}: {'updated' if changed else 'already current'}")
    else:
        print(config_docs.generated())
    return 0


def _operator_session(args: argparse.Namespace):
    """(session, fleet name) for the operator commands: linked to the coordinator's endpoint."""
    from msgs.zenoh_session import ZenohSettings, open_session

    if args.connect and (args.fleet or not args.config):
        # Without a config file the command imports no planner: it starts in a fraction of a second.
        settings, fleet = ZenohSettings(connect=tuple(args.connect)), args.fleet or "default"
    elif args.config:
        from fleet.fleet_config import load, operator_settings

        cfg = load(args.config, fleet=args.fleet)
        settings = ZenohSettings(connect=tuple(args.connect)) if args.connect else operator_settings(cfg)
        fleet = cfg.fleet
    else:
        raise ConfigError("say where the coordinator is: --connect tcp/HOST:PORT or --config fleet.toml")
    return open_session(settings), fleet


def _fetch(session, fleet: str, timeout: float):
    """The coordinator's status, retried until `timeout` s: the link may still be coming up."""
    from fleet.operator import fetch_status
    from msgs.zenoh_session import QueryError

    deadline = time.monotonic() + timeout
    # A query sent before the link is up waits out its whole timeout for nothing: wait for a link first
    # (to a peer, or to the router in client mode).
    while not (list(session.info.peers_zid()) or list(session.info.routers_zid())) \
            and time.monotonic() < deadline:
        time.sleep(0.005)
    while True:
        remaining = deadline - time.monotonic()
        try:
            return fetch_status(session, fleet, timeout=max(0.05, min(0.3, remaining)))
        except QueryError as exc:
            if deadline - time.monotonic() <= 0:
                raise QueryError(f"{exc} (asked for {timeout:.1f} s)") from exc
            time.sleep(0.02)


def _status(args: argparse.Namespace) -> int:
    from fleet.operator import StatusError, render_status
    from msgs.zenoh_session import QueryError

    session, fleet = _operator_session(args)
    with session:
        try:
            while True:
                try:
                    screen = render_status(_fetch(session, fleet, args.timeout))
                    ok = True
                except (QueryError, StatusError) as exc:
                    screen, ok = f"no status from the coordinator of fleet {fleet}: {exc}", False
                if not args.watch:
                    print(screen, file=sys.stdout if ok else sys.stderr)
                    return 0 if ok else 1
                clear = "\x1b[H\x1b[2J" if sys.stdout.isatty() else ""
                print(f"{clear}{screen}\n(every {args.interval:.1f} s; Ctrl-C ends)", flush=True)
                time.sleep(args.interval)
        except KeyboardInterrupt:  # Ctrl-C is how --watch ends
            return 0


def _command(args: argparse.Namespace) -> int:
    from fleet.operator import StatusError, send_command
    from msgs.messages import CommandKind, FleetCommand
    from msgs.zenoh_session import QueryError

    kind = {"estop": CommandKind.ESTOP, "release": CommandKind.RELEASE,
            "target": CommandKind.DESIGNATE_TARGET}[args.command]
    robot = getattr(args, "robot", None) or ""
    x, y = getattr(args, "at", None) or (0.0, 0.0)
    session, fleet = _operator_session(args)
    with session:
        if robot:
            expect = {robot}
        else:
            # Every robot the coordinator sees alive must get it; without a coordinator, whoever is linked.
            try:
                expect = {r["id"] for r in _fetch(session, fleet, args.timeout)["robots"] if r["alive"]}
            except (QueryError, StatusError) as exc:
                print(f"warning: no coordinator status ({exc}); sending to the robots linked within "
                      f"{args.wait:.1f} s", file=sys.stderr)
                expect = set()
        reached = send_command(session, fleet, FleetCommand(time.time(), kind, robot, float(x), float(y)),
                               sorted(expect), wait=args.wait)
    if robot:
        reached &= {robot}
    missing = sorted(expect - reached)
    where = f"robot {robot}" if robot else "all robots"
    print(f"{kind.name} sent to {where}: reached {', '.join(sorted(reached)) or 'none'}"
          + (f"; NOT reached: {', '.join(missing)}" if missing else ""))
    return 1 if missing or not reached else 0


def _add_link(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="the coordinator's zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--config", help="the coordinator's fleet.toml: fleet name and endpoints from it")
    p.add_argument("--fleet", help="fleet name (default: the config's, else 'default')")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for the coordinator's status")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="follow-fleet", description="fleet coordinator: formation planning")
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser("bench", help="time one formation plan for N robots (JSON on the last line)")
    bench.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 10, 30, 100], help="robot counts N")
    bench.add_argument("--repeats", type=int, default=100, help="timed plans per N")
    bench.add_argument("--seed", type=int, default=0, help="scene seed")
    bench.set_defaults(func=_bench)

    run = sub.add_parser("run", help="the coordinator: membership, formation plans, status, recording")
    run.add_argument("--config", help="fleet.toml (docs/configuration.md); flags below override it")
    run.add_argument("--mode", choices=("potential", "fixed", "single"), help="formation planner (core.mode)")
    run.add_argument("--fleet", help="fleet name")
    run.add_argument("--plan-rate", type=float, help="plans per second (5-10 Hz)")
    run.add_argument("--listen", action="append", metavar="ENDPOINT",
                     help="zenoh listen endpoint (repeatable)")
    run.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to connect to")
    run.add_argument("--record", metavar="FILE.mcap", help="record everything seen and decided to MCAP")
    run.add_argument("--foxglove", action="store_true", help="serve the same channels live to Foxglove")
    run.add_argument("--foxglove-port", type=int, default=8765, help="port of the live view (0: any)")
    run.add_argument("--foxglove-host", default="127.0.0.1", help="address of the live view")
    run.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING, ...")
    run.set_defaults(func=_run)

    status = sub.add_parser("status", help="the robots seen, their mode, health, report age, the target")
    _add_link(status)
    status.add_argument("--watch", action="store_true", help="refresh until Ctrl-C")
    status.add_argument("--interval", type=float, default=1.0, help="seconds between refreshes with --watch")
    status.set_defaults(func=_status)

    for name, text in (("estop", "latch the e-stop of every robot (or one)"),
                       ("release", "release the latched e-stop of every robot (or one)"),
                       ("target", "designate the target nearest to a point")):
        p = sub.add_parser(name, help=text)
        _add_link(p)
        if name == "target":
            p.add_argument("--at", type=float, nargs=2, metavar=("X", "Y"), required=True,
                           help="fleet-frame point, m")
        else:
            p.add_argument("--robot", help="only this robot id")
        p.add_argument("--wait", type=float, default=3.0,
                       help="seconds to wait for every expected robot to be linked before sending")
        p.set_defaults(func=_command)

    docs = sub.add_parser("config-docs", help="docs/configuration.md key tables from the config classes")
    docs.add_argument("--update", metavar="FILE.md", help="rewrite the generated part of this page")
    docs.set_defaults(func=_config_docs)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "run":
        # No timestamps of our own: journald stamps every line.
        logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s %(message)s")
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"follow-fleet {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
