"""`follow-fleet`: the coordinator's command line. Each subcommand registers itself in `build_parser`.

    follow-fleet run --config fleet.toml [--mode potential|fixed|single] [--record FILE.mcap] [--foxglove]
    follow-fleet status [--watch]            (--connect tcp/HOST:PORT or --config fleet.toml)
    follow-fleet estop [--robot ID] | release [--robot ID] | target --at X Y
    follow-fleet console                     (live status; e: e-stop all, r: release all, q: quit)
    follow-fleet bench | config-docs [--update docs/configuration.md]
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

# Nothing from msgs at import time: numpy costs 0.1-0.2 s on a loaded computer, and an e-stop's first copy
# goes out before it is imported (see "the first publish" below).


def _bench(args: argparse.Namespace) -> int:
    from fleet import bench

    return bench.main(tuple(args.sizes), args.repeats, args.seed)


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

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


def _operator_link(args: argparse.Namespace):
    """(zenoh settings, fleet name) for the operator commands: linked to the coordinator's endpoint. Neither
    path imports the planner: an e-stop starts in a fraction of a second."""
    from msgs import keys
    from msgs.errors import ConfigError
    from msgs.zenoh_session import ZenohSettings

    own = args.zenoh_config or ""
    if args.config:
        from fleet.operator import link_from_config

        settings, fleet = link_from_config(args.config, args.fleet)
        settings = ZenohSettings(mode=settings.mode, connect=tuple(args.connect or settings.connect),
                                 config_file=own or settings.config_file)
    elif args.connect:
        settings, fleet = ZenohSettings(connect=tuple(args.connect), config_file=own), args.fleet or "default"
    else:
        raise ConfigError("say where the coordinator is: --connect tcp/HOST:PORT or --config fleet.toml")
    try:
        keys.check_token(fleet, "fleet")
    except ValueError as exc:
        raise ConfigError(f"--fleet: {exc}") from exc
    return settings, fleet


def _status(args: argparse.Namespace) -> int:
    from fleet.operator import StatusReader
    from fleet.status_schema import StatusError
    from fleet.status_screen import render_status
    from msgs.zenoh_session import QueryError, open_session

    settings, fleet = _operator_link(args)
    session = open_session(settings)
    try:
        with StatusReader(session, fleet) as reader:
            if not args.watch:
                try:
                    print(render_status(reader.read(args.timeout, started=args.started)))
                except (QueryError, StatusError) as exc:
                    print(f"follow-fleet status: no status from the coordinator: {exc}", file=sys.stderr)
                    return 1
                return 0
            return _watch(reader, args)
    finally:
        session.close()


def _watch(reader, args: argparse.Namespace) -> int:
    """`status --watch`: one refresh every `--interval` s until Ctrl-C; in place on a terminal."""
    import shutil

    from fleet.console import HIDE_CURSOR, SHOW_CURSOR, screen_in_place
    from fleet.status_schema import StatusError
    from fleet.status_screen import render_status
    from msgs.zenoh_session import QueryError

    tty = sys.stdout.isatty()
    started = args.started
    if tty:
        sys.stdout.write(HIDE_CURSOR)
    try:
        while True:
            try:
                screen = render_status(reader.read(args.timeout, started=started))
            except (QueryError, StatusError) as exc:
                screen = f"no status: {exc}"
            started = None  # only the first read counts the session's opening
            footer = f"{time.strftime('%H:%M:%S')}, every {args.interval:.1f} s; Ctrl-C ends"
            if tty:
                size = shutil.get_terminal_size()
                sys.stdout.write(screen_in_place(f"{screen}\n{footer}", size.columns, size.lines))
            else:
                sys.stdout.write(f"{screen}\n{footer}\n\n")
            sys.stdout.flush()
            time.sleep(args.interval)
    except KeyboardInterrupt:  # Ctrl-C is how --watch ends
        return 0
    finally:
        if tty:
            sys.stdout.write(SHOW_CURSOR + "\n")
            sys.stdout.flush()


# -- the first publish of an operator command, before numpy is imported --------------------------------------
#
# Most of an e-stop's latency from the command line is this process's start. The command goes out first
# from here, through the numpy-free parts of msgs (framing, zenoh_config, keys); the confirmation
# (fleet.operator, which imports numpy) follows. Only for --connect without --config.

KINDS = {"estop": 1, "release": 2, "target": 3}  # msgs.messages.CommandKind (tests/fleet/test_operator.py)


class FirstPublish:
    """`payload` on sf/<fleet>/cmd of `session` at e-stop priority to other sessions (as
    fleet.command_relay.UrgentRemotePublisher) as soon as a subscriber matches, by `deadline` (monotonic)
    at the latest; `sent` says whether it went out. `echoed()`: the same bytes came back (the coordinator's
    relay). Close it when the confirmation has taken over."""

    def __init__(self, session, fleet: str, payload: bytes, deadline: float) -> None:
        import zenoh

        key = f"sf/{fleet}/cmd"
        self._echo = threading.Event()
        self._sub = session.declare_subscriber(
            key, lambda sample: sample.payload.to_bytes() == payload and self._echo.set())
        self._pub = session.declare_publisher(key, priority=zenoh.Priority.INTERACTIVE_HIGH, express=True,
                                              congestion_control=zenoh.CongestionControl.BLOCK,
                                              allowed_destination=zenoh.Locality.REMOTE)
        matched = threading.Event()
        listener = self._pub.declare_matching_listener(lambda status: status.matching and matched.set())
        try:
            self.sent = (self._pub.matching_status.matching
                         or matched.wait(max(0.0, deadline - time.monotonic())))
            if self.sent:
                self._pub.put(payload)
        finally:
            listener.undeclare()

    def echoed(self) -> bool:
        return self._echo.is_set()

    def close(self) -> None:
        self._pub.undeclare()
        self._sub.undeclare()


def _valid_ids(fleet: str, robot: str) -> bool:
    from msgs import keys

    try:
        keys.check_token(fleet, "fleet")
        if robot:
            keys.check_token(robot)
    except ValueError:  # the path through _operator_link reports it
        return False
    return True


def _command(args: argparse.Namespace) -> int:
    stamp = time.time()
    kind = KINDS[args.command]
    robot = getattr(args, "robot", None) or ""
    x, y = (float(v) for v in (getattr(args, "at", None) or (0.0, 0.0)))
    fleet = args.fleet or "default"
    session = payload = first = None
    sent_after = None
    if args.connect and not args.config and _valid_ids(fleet, robot):
        import zenoh

        from msgs.framing import encode_command
        from msgs.zenoh_config import ZenohSettings, zenoh_config

        payload = encode_command(stamp, kind, robot, x, y)
        try:
            own = ZenohSettings(connect=tuple(args.connect), config_file=args.zenoh_config or "")
            cfg = zenoh_config(own)
            # Return once linked to the endpoints given (the coordinator, which relays the command to every
            # robot), not after the links to the robots learnt by gossip too: those come up meanwhile, and
            # on a loaded computer waiting for them took up to 0.5 s.
            cfg.insert_json5("open/return_conditions/connect_scouted", "false")
            session = zenoh.open(cfg)
        except (ValueError, zenoh.ZError):  # a malformed endpoint or file: the path below says which
            session = None
        first = None if session is None else FirstPublish(session, fleet, payload, args.started + args.wait)
        if first is not None and first.sent:
            sent_after = time.monotonic() - args.started
            print(f"{args.command} sent after {sent_after:.3f} s; confirming", file=sys.stderr, flush=True)

    from fleet.operator import send_and_confirm
    from msgs.messages import CommandKind, FleetCommand
    from msgs.zenoh_session import open_session

    command = FleetCommand(stamp, CommandKind(kind), robot, x, y)
    if session is None:
        settings, fleet = _operator_link(args)
        session = open_session(settings)

    def sent(outcome) -> None:
        print(f"{args.command} sent after {outcome.sent_after:.3f} s; confirming", file=sys.stderr,
              flush=True)

    try:
        outcome = send_and_confirm(session, fleet, command, args.wait, started=args.started, on_sent=sent,
                                   sent_after=sent_after, relayed=first is not None and first.echoed())
    finally:
        if first is not None:
            first.close()
        session.close()
    print(outcome.summary())
    return 0 if outcome.ok else 1


def _console(args: argparse.Namespace) -> int:
    from fleet import console
    from msgs.zenoh_session import open_session

    settings, fleet = _operator_link(args)
    with open_session(settings) as session:
        return console.main(session, fleet, interval=args.interval, timeout=args.timeout)


def _add_link(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="the coordinator's zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--config", help="the coordinator's fleet.toml: fleet name and endpoints from it")
    p.add_argument("--fleet", help="fleet name (default: the config's, else 'default')")
    p.add_argument("--zenoh-config", metavar="FILE.json5",
                   help="zenoh config of this command's own session: with TLS, the operator's "
                        "systemd/tls/zenoh-operator-tls.json5 (docs/security.md)")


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
    status.add_argument("--timeout", type=float, default=3.0,
                        help="seconds to wait for the coordinator's status, from the command's start")
    status.add_argument("--watch", action="store_true", help="refresh in place until Ctrl-C")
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
                       help="seconds, from the command's start, to wait for a link to send it over and then "
                            "for every alive robot to show it in the coordinator's status")
        p.set_defaults(func=_command)

    console = sub.add_parser("console", help="live status; keys: e e-stop all, r release all (asks), q quit")
    _add_link(console)
    console.add_argument("--interval", type=float, default=0.5, help="seconds between status refreshes")
    console.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for each status")
    console.set_defaults(func=_console)

    docs = sub.add_parser("config-docs", help="docs/configuration.md key tables from the config classes")
    docs.add_argument("--update", metavar="FILE.md", help="rewrite the generated part of this page")
    docs.set_defaults(func=_config_docs)
    return parser


def main(argv: list[str] | None = None) -> int:
    started = time.monotonic()  # the operator commands' time limits count from here
    args = build_parser().parse_args(argv)
    args.started = started
    if args.command == "run":
        import logging

        # No timestamps of our own: journald stamps every line.
        logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s %(message)s")
    try:
        return args.func(args)
    except ValueError as exc:
        from msgs.errors import ConfigError

        if not isinstance(exc, ConfigError):
            raise
        print(f"follow-fleet {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
