"""The operator's side: the status a coordinator serves and how it reads on one screen, the status read
from a (slow, silent or absent) coordinator with errors that say what timed out, and commands that go out
at once and are confirmed from the coordinator's status."""

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from fleet import cli
from fleet.command_relay import UrgentRemotePublisher
from fleet.operator import CommandSender, StatusReader, fetch_status, link_from_config, send_and_confirm
from fleet.status_schema import StatusError, check_status, status_snapshot
from fleet.status_screen import WIDTH, render_status
from msgs import keys, wire
from msgs.errors import ConfigError
from msgs.framing import encode_command
from msgs.geometry import Pose2D
from msgs.messages import (
    CommandKind,
    FleetCommand,
    FormationPlan,
    RobotMode,
    RobotReport,
    TargetEstimate,
    TargetStatus,
)
from msgs.zenoh_session import (
    QueryError,
    RobotPresence,
    TypedSubscriber,
    ZenohSettings,
    declare_alive,
    open_session,
    serve_json,
)
from tests.loopback import free_endpoint, wait_for

FLEET = "ops"
NOW = 1_700_000_100.0


def report(robot_id, age, mode=RobotMode.FOLLOW_PLAN, safety_reason="", faults=(), rearms=0, estopped=False,
           now=NOW):
    return RobotReport(robot_id, now - age, Pose2D(1.0, 2.0, 0.5), 0.3, 0.0, mode, None,
                       np.zeros((0, 2), np.float32), safety_reason, faults, rearms, estopped)


def fleet_state():
    target = TargetEstimate(NOW - 0.1, 4.0, 3.0, 0.6, 0.8, np.eye(4), TargetStatus.TRACKING)
    plan = FormationPlan(NOW - 0.2, 17, "potential", target, ("r1", "r2"), np.array([[3.0, 2.0], [3.0, 4.0]]))
    reports = {"r1": report("r1", 0.05, rearms=2),
               "r2": report("r2", 0.8, RobotMode.STOPPED, "obstacle 0.21 m"),
               "r3": report("r3", 4.0, RobotMode.FAULT, faults=("can_bus_off",))}
    return status_snapshot(FLEET, NOW, "potential", alive={"r1", "r2", "r4"}, reports=reports, plan=plan,
                           target=target, epoch=0xEB5C98B205C63B16,
                           rejected={"by_reason": {"stamp_stale": 7, "out_of_range:pose.x": 2},
                                     "by_key": {"sf/ops/robot/r2/report": 9}})


def rows_of(status):
    return {r["id"]: r for r in status["robots"]}


# -- the schema and the screen ------------------------------------------------------------------------------

def test_snapshot_lists_every_robot_seen_with_its_age_health_and_goal():
    status = check_status(fleet_state())
    robots = rows_of(status)
    assert sorted(robots) == ["r1", "r2", "r3", "r4"]
    assert robots["r1"]["health"] == "ok" and robots["r1"]["report_age"] == pytest.approx(0.05)
    assert robots["r1"]["goal"] == [3.0, 2.0] and robots["r1"]["invalid"] is None
    assert robots["r1"]["rearms"] == 2 and robots["r2"]["rearms"] == 0 and robots["r4"]["rearms"] is None
    assert robots["r2"]["health"] == "obstacle 0.21 m" and robots["r2"]["mode"] == "STOPPED"
    assert not robots["r3"]["alive"] and robots["r3"]["goal"] is None  # left the fleet: no token, no goal
    assert robots["r4"]["health"] == "no report yet" and robots["r4"]["report_age"] is None
    assert status["target"]["status"] == "TRACKING" and status["target"]["age"] == pytest.approx(0.1)
    assert status["plan_seq"] == 17 and status["plan_age"] == pytest.approx(0.2)
    assert status["epoch"] == "eb5c98b205c63b16"


def test_a_faulted_robot_the_fleet_estopped_shows_both_latches():
    reports = {"r1": report("r1", 0.1, RobotMode.FAULT, faults=("axis0: MOTOR_FAILED",), estopped=True)}
    status = check_status(status_snapshot(FLEET, NOW, "potential", {"r1"}, reports, None, None))
    row = rows_of(status)["r1"]
    assert row["mode"] == "ESTOP+FAULT"
    assert row["health"].startswith("estop, fault, axis0: MOTOR_FAILED")
    line = next(line for line in render_status(status).splitlines() if line.startswith("  r1"))
    assert line.split()[:3] == ["r1", "yes", "ESTOP+FAULT"]


def test_live_robots_come_first_and_ghosts_after_them():
    ghosts = {f"a{i:02d}": report(f"a{i:02d}", 30.0) for i in range(40)}  # ids that sort before the robots
    reports = {**ghosts, "r1": report("r1", 0.1), "r2": report("r2", 0.1)}
    status = check_status(status_snapshot(FLEET, NOW, "potential", {"r2", "r1"}, reports, None, None,
                                          invalid={"zz": "robot_id does not match the key"}))
    ids = [r["id"] for r in status["robots"]]
    assert ids[:2] == ["r1", "r2"]
    assert ids[2:] == sorted(ghosts) + ["zz"]
    assert rows_of(status)["zz"]["health"] == "invalid report: robot_id does not match the key, gone " \
                                              "(no liveliness token)"
    rows = [line.split()[0] for line in render_status(status).splitlines()[5:]]
    assert rows[:2] == ["r1", "r2"]


def test_an_invalid_report_is_named_first_in_the_health():
    reports = {"r1": report("r1", 0.1, safety_reason="obstacle 0.3 m")}
    status = status_snapshot(FLEET, NOW, "potential", {"r1"}, reports, None, None,
                             invalid={"r1": "stamp 3600.0 s in the future"})
    row = rows_of(check_status(status))["r1"]
    assert row["invalid"] == "stamp 3600.0 s in the future"
    assert row["health"] == "invalid report: stamp 3600.0 s in the future, obstacle 0.3 m"


def test_a_long_health_goes_on_its_own_line_cut_at_100_columns():
    faults = tuple(f"axis{i % 2}: ENCODER_SPI_COMMUNICATION_FAILURE_{i}" for i in range(6))
    reports = {"r1": report("r1", 0.1, RobotMode.FAULT, faults=faults), "r2": report("r2", 0.1)}
    status = check_status(status_snapshot(FLEET, NOW, "potential", {"r1", "r2"}, reports, None, None))
    assert len(rows_of(status)["r1"]["health"]) >= 260
    lines = render_status(status).splitlines()
    assert all(len(line) <= WIDTH for line in lines), [len(line) for line in lines]
    i = next(i for i, line in enumerate(lines) if line.startswith("  r1"))
    assert lines[i].split()[:3] == ["r1", "yes", "FAULT"] and "ENCODER" not in lines[i]
    assert lines[i + 1].startswith("      health: fault, axis0: ENCODER") and lines[i + 1].endswith("…")
    assert len(lines[i + 1]) == WIDTH
    r2 = lines[i + 2]
    assert r2.startswith("  r2") and r2.endswith("  ok")  # a short health stays beside its row


def test_a_robot_cannot_write_escape_sequences_or_newlines_onto_the_screen():
    reports = {"r1": report("r1", 0.1, safety_reason="\x1b[2J\nowned")}
    text = render_status(status_snapshot(FLEET, NOW, "potential", {"r1"}, reports, None, None))
    assert "\x1b" not in text and "?[2J?owned" in text


def test_render_shows_the_plan_the_target_the_rejected_reports_and_one_row_per_robot():
    lines = render_status(check_status(fleet_state())).splitlines()
    assert "plan #17" in lines[0] and "potential" in lines[0] and "epoch eb5c98b205c63b16" in lines[0]
    assert "TRACKING at (4.00, 3.00) m, 1.00 m/s" in lines[1]  # speed = |(0.6, 0.8)|
    assert "3 alive of 4 seen" in lines[2]
    assert lines[3] == "rejected: 9 (stamp_stale 7, out_of_range:pose.x 2; from sf/ops/robot/r2/report 9)"
    assert "re-arms" in lines[4]
    rows = [line for line in lines[5:] if not line.startswith("      health: ")]
    assert [row.split()[0] for row in rows] == ["r1", "r2", "r4", "r3"]  # alive first
    r1 = next(line for line in lines if line.strip().startswith("r1"))
    assert r1.split()[-2:] == ["2", "ok"]  # two watchdog trips recovered, healthy now: beside its row
    i = lines.index(next(line for line in lines if line.strip().startswith("r2")))
    assert "STOPPED" in lines[i] and "0.80 s" in lines[i]
    assert lines[i + 1] == "      health: obstacle 0.21 m"  # too long for the row: on a line of its own
    i = lines.index(next(line for line in lines if line.strip().startswith("r3")))
    assert " no " in lines[i] and "gone" in lines[i + 1]
    assert all(len(line) <= WIDTH for line in lines)


def test_many_rejection_reasons_stay_on_one_cut_line():
    rejected = {"by_reason": {f"out_of_range:field_{i}": 100 - i for i in range(30)}, "by_key": {}}
    status = status_snapshot(FLEET, NOW, "potential", (), {}, None, None, rejected=rejected)
    line = render_status(check_status(status)).splitlines()[3]
    total = sum(range(71, 101))
    assert line.startswith(f"rejected: {total} (out_of_range:field_0 100, out_of_range:field_1 99")
    assert len(line) == WIDTH and line.endswith("…")


def test_render_an_idle_fleet():
    status = status_snapshot(FLEET, NOW, "single", alive=(), reports={}, plan=None, target=None)
    text = render_status(check_status(status))
    assert "no plan yet" in text and "target: none designated" in text and "0 alive of 0 seen" in text
    assert "rejected: none" in text and "epoch" not in text


def test_a_status_from_an_older_coordinator_reads_with_the_new_keys_empty():
    old = fleet_state()
    del old["epoch"], old["rejected"]
    for robot in old["robots"]:
        del robot["invalid"]
    status = check_status(json.loads(json.dumps(old)))
    assert status["epoch"] is None and status["rejected"] == {"by_reason": {}, "by_key": {}}
    assert all(r["invalid"] is None for r in status["robots"])
    assert "rejected: none" in render_status(status)


@pytest.mark.parametrize("field, value, message", [
    ("stamp", "yesterday", "status.stamp"),
    ("robots", {"r1": {}}, "status.robots"),
    ("plan_seq", 1.5, "status.plan_seq"),
    ("epoch", "12ab", "status.epoch"),
    ("epoch", 17, "status.epoch"),
    ("rejected", {"by_reason": {"stale": "many"}}, r"status.rejected.by_reason\['stale'\]"),
    ("rejected", {"by_key": []}, "status.rejected.by_key"),
])
def test_malformed_status_names_the_field(field, value, message):
    status = fleet_state()
    status[field] = value
    with pytest.raises(StatusError, match=message):
        check_status(status)


def test_malformed_robot_entries_are_rejected():
    status = fleet_state()
    status["robots"][1]["alive"] = 1  # an int is not a bool here
    with pytest.raises(StatusError, match=r"robots\[1\]\.alive"):
        check_status(status)
    status = fleet_state()
    status["robots"][0]["pose"] = [1.0, 2.0]
    with pytest.raises(StatusError, match=r"robots\[0\]\.pose"):
        check_status(status)
    status = fleet_state()
    status["robots"][2]["invalid"] = 3
    with pytest.raises(StatusError, match=r"robots\[2\]\.invalid"):
        check_status(status)


def test_the_operator_reads_only_fleet_and_zenoh_from_the_coordinators_config(tmp_path):
    path = tmp_path / "fleet.toml"
    path.write_text('fleet = "hall"\nplan_rate = 5.0\n[core]\nmode = "fixed"\n'
                    '[zenoh]\nlisten = ["tcp/0.0.0.0:7447"]\n')
    settings, fleet = link_from_config(str(path))
    assert fleet == "hall" and settings.connect == ("tcp/127.0.0.1:7447",) and settings.listen == ()
    assert link_from_config(str(path), "other")[1] == "other"
    path.write_text('[zenoh]\nlisten = ["nonsense"]\n')
    with pytest.raises(ConfigError, match="zenoh.listen"):
        link_from_config(str(path))
    with pytest.raises(ConfigError, match="not found"):
        link_from_config(str(tmp_path / "missing.toml"))


# -- reading the status over zenoh --------------------------------------------------------------------------

@pytest.fixture
def coordinator():
    endpoint = free_endpoint()
    session = open_session(ZenohSettings(listen=(endpoint,)))
    yield endpoint, session
    session.close()


@pytest.fixture
def operator(coordinator):
    endpoint, _ = coordinator
    session = open_session(ZenohSettings(connect=(endpoint,)))
    yield session
    session.close()


def test_fetch_status_from_a_coordinator_queryable(coordinator, operator):
    _endpoint, coord = coordinator
    queryable = serve_json(coord, keys.coordinator_status(FLEET), fleet_state)
    try:
        got = fetch_status(operator, FLEET, timeout=5.0)
        assert got == check_status(fleet_state())
        assert "r4" in render_status(got)
    finally:
        queryable.undeclare()


def test_a_coordinator_slower_than_a_short_try_still_answers_within_the_time_asked(coordinator, operator):
    """The old CLI asked in tries of at most 0.3 s: a coordinator that took 0.5 s was never heard, and the
    error came after the whole timeout. One query may now use all the time left."""
    _endpoint, coord = coordinator

    def slow():
        time.sleep(0.5)  # a coordinator whose zenoh thread waits for the GIL behind a plan
        return fleet_state()

    queryable = serve_json(coord, keys.coordinator_status(FLEET), slow)
    try:
        t0 = time.monotonic()
        assert fetch_status(operator, FLEET, timeout=3.0)["plan_seq"] == 17
        assert 0.5 <= time.monotonic() - t0 < 3.0
    finally:
        queryable.undeclare()


def test_a_silent_coordinator_is_reported_as_linked_with_its_queries_unanswered(coordinator, operator):
    _endpoint, coord = coordinator
    queryable = serve_json(coord, keys.coordinator_status(FLEET), lambda: time.sleep(2.0) or fleet_state())
    try:
        t0 = time.monotonic()
        with pytest.raises(QueryError) as err:
            fetch_status(operator, FLEET, timeout=0.6)
        assert time.monotonic() - t0 < 1.5
        text = str(err.value)
        assert text.startswith(f"coordinator of fleet {FLEET} did not answer within 0.60 s: linked to 1 peer")
        assert "1 query unanswered" in text, text
    finally:
        queryable.undeclare()


def test_a_peer_without_a_coordinator_is_reported_as_such(operator):
    with pytest.raises(QueryError, match=r"linked to 1 peer after .*none of them serves sf/ops/status"):
        fetch_status(operator, FLEET, timeout=0.3)


def test_no_link_at_all_is_reported_with_the_time_waited():
    session = open_session(ZenohSettings(connect=(free_endpoint(),)))
    try:
        t0 = time.monotonic()
        with pytest.raises(QueryError, match=r"did not answer within 0.30 s: no link to any peer after 0.3"):
            fetch_status(session, FLEET, timeout=0.3)
        assert time.monotonic() - t0 < 1.0
    finally:
        session.close()


def test_the_time_already_spent_counts_against_the_timeout(coordinator, operator):
    _endpoint, coord = coordinator
    queryable = serve_json(coord, keys.coordinator_status(FLEET), lambda: time.sleep(2.0) or fleet_state())
    try:
        with StatusReader(operator, FLEET) as reader:
            t0 = time.monotonic()
            with pytest.raises(QueryError):
                reader.read(1.0, started=time.monotonic() - 0.7)
            assert time.monotonic() - t0 < 0.7
    finally:
        queryable.undeclare()


def test_fetch_status_rejects_a_coordinator_that_breaks_the_schema(coordinator, operator):
    _endpoint, coord = coordinator
    queryable = serve_json(coord, keys.coordinator_status(FLEET), lambda: {"fleet": FLEET, "robots": "r1"})
    try:
        with pytest.raises(StatusError, match="status.stamp"):
            fetch_status(operator, FLEET, timeout=5.0)
    finally:
        queryable.undeclare()


def test_status_cli_says_what_timed_out_and_after_how_long(capsys):
    t0 = time.monotonic()
    code = cli.main(["status", "--connect", free_endpoint(), "--fleet", FLEET, "--timeout", "0.5"])
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 1
    assert "no status from the coordinator" in err and "did not answer within 0.50 s" in err, err
    assert "no link to any peer after 0.5" in err, err
    assert elapsed < 1.5, elapsed  # the session's opening is inside the 0.5 s, not added to it


# -- commands -----------------------------------------------------------------------------------------------

class Robot:
    """A robot's zenoh side: listens (so the operator's session links to it by gossip), links to the
    coordinator, holds a token, records the fleet commands it receives and latches ESTOP like a robot."""

    def __init__(self, robot_id, coordinator_endpoint, obeys=True):
        self.robot_id = robot_id
        self.obeys = obeys
        self.session = open_session(ZenohSettings(listen=(free_endpoint(),), connect=(coordinator_endpoint,)))
        self.commands = []
        self.estopped = False
        self.lock = threading.Lock()
        self.sub = TypedSubscriber(self.session, keys.command(FLEET), FleetCommand, self._on)
        self.token = declare_alive(self.session, keys.robot_alive(FLEET, robot_id))

    def _on(self, _key, command):
        with self.lock:
            self.commands.append(command)
            if self.obeys and command.robot_id in ("", self.robot_id):
                if command.kind is CommandKind.ESTOP:
                    self.estopped = True
                elif command.kind is CommandKind.RELEASE:
                    self.estopped = False

    def received(self):
        with self.lock:
            return list(self.commands)

    def report(self):
        with self.lock:
            mode = RobotMode.ESTOP if self.estopped else RobotMode.FOLLOW_PLAN
        return report(self.robot_id, 0.05, mode, now=time.time())

    def close(self):
        self.session.close()


class FakeCoordinator:
    """The coordinator's status, from the robots' own state (as their reports would carry it)."""

    def __init__(self, session, robots):
        self.robots = {r.robot_id: r for r in robots}
        self.presence = RobotPresence(session, FLEET)
        self.queryable = serve_json(session, keys.coordinator_status(FLEET), self.status)

    def status(self):
        alive = self.presence.alive()
        reports = {rid: r.report() for rid, r in self.robots.items() if rid in alive}
        return status_snapshot(FLEET, time.time(), "potential", alive, reports, None, None)

    def close(self):
        self.queryable.undeclare()
        self.presence.close()


@pytest.fixture
def fleet(coordinator):
    endpoint, session = coordinator
    made = []

    def make(*robots):
        made.extend(robots)
        fake = FakeCoordinator(session, robots)
        made.append(fake)
        assert wait_for(lambda: fake.presence.alive() == {r.robot_id for r in robots})
        return fake

    yield endpoint, make
    for thing in made:
        thing.close()


def test_estop_goes_out_at_once_and_is_confirmed_by_every_robot(fleet, operator):
    endpoint, make = fleet
    robots = [Robot("r1", endpoint), Robot("r2", endpoint)]
    make(*robots)
    estop = FleetCommand(time.time(), CommandKind.ESTOP)
    outcome = send_and_confirm(operator, FLEET, estop, wait=5.0)
    assert outcome.ok, outcome.summary()
    assert sorted(outcome.confirmed) == ["r1", "r2"] and outcome.sent_after < 1.0
    assert outcome.summary().startswith("ESTOP sent to all robots: reached r1, r2; sent after")
    for robot in robots:
        assert wait_for(lambda r=robot: estop in r.received())
    release = FleetCommand(time.time(), CommandKind.RELEASE, "r1")
    outcome = send_and_confirm(operator, FLEET, release, wait=5.0)
    assert outcome.ok and sorted(outcome.confirmed) == ["r1"], outcome.summary()
    assert not robots[0].estopped and robots[1].estopped


def test_a_robot_that_does_not_show_the_estop_is_named_and_fails_the_command(fleet, operator):
    endpoint, make = fleet
    make(Robot("r1", endpoint), Robot("r2", endpoint, obeys=False))
    outcome = send_and_confirm(operator, FLEET, FleetCommand(time.time(), CommandKind.ESTOP), wait=1.0)
    assert not outcome.ok and sorted(outcome.confirmed) == ["r1"]
    assert outcome.missing["r2"].startswith("mode FOLLOW_PLAN")
    assert "NOT reached: r2 (mode FOLLOW_PLAN" in outcome.summary()


def test_a_command_for_a_robot_nobody_sees_names_it(fleet, operator):
    endpoint, make = fleet
    make(Robot("r1", endpoint))
    outcome = send_and_confirm(operator, FLEET, FleetCommand(time.time(), CommandKind.ESTOP, "r9"), wait=0.5)
    assert not outcome.ok and outcome.missing == {"r9": "not alive in the coordinator's status"}


def test_without_a_coordinator_a_command_reaches_the_linked_robots_but_is_not_confirmed(coordinator,
                                                                                         operator):
    endpoint, _ = coordinator
    robot = Robot("r1", endpoint)
    try:
        estop = FleetCommand(time.time(), CommandKind.ESTOP)
        outcome = send_and_confirm(operator, FLEET, estop, wait=0.5)
        assert not outcome.ok and "none of them serves" in outcome.status_error
        assert wait_for(lambda: estop in robot.received())
    finally:
        robot.close()


def test_estop_cli_reaches_and_confirms_every_robot(fleet, capsys):
    endpoint, make = fleet
    robots = [Robot("r1", endpoint), Robot("r2", endpoint)]
    make(*robots)
    code = cli.main(["estop", "--connect", endpoint, "--fleet", FLEET])
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.startswith("ESTOP sent to all robots: reached r1, r2"), out
    assert all(r.estopped for r in robots)


def test_a_robot_that_links_after_the_estop_went_out_gets_it_too(coordinator, operator):
    """A coordinator without a relay: the operator's own link to the robot is what carries the e-stop."""
    _endpoint, coord = coordinator
    listener = TypedSubscriber(coord, keys.command(FLEET), FleetCommand, lambda _k, _m: None)
    robot = None
    try:
        with CommandSender(operator, FLEET) as sender:
            estop = FleetCommand(time.time(), CommandKind.ESTOP)
            assert sender.send(estop, wait=5.0)
            robot = Robot("r1", _endpoint)
            assert wait_for(lambda: estop in robot.received())
    finally:
        listener.close()
        if robot is not None:
            robot.close()


def test_a_release_is_not_sent_again_once_someone_else_has_sent_a_command(coordinator, operator):
    _endpoint, coord = coordinator
    listener = TypedSubscriber(coord, keys.command(FLEET), FleetCommand, lambda _k, _m: None)
    other = UrgentRemotePublisher(coord, keys.command(FLEET))
    robot = None
    try:
        with CommandSender(operator, FLEET) as sender:
            release = FleetCommand(time.time(), CommandKind.RELEASE)
            assert sender.send(release, wait=5.0)
            assert wait_for(lambda: other.matched)
            other.publish(FleetCommand(time.time(), CommandKind.ESTOP))  # another operator's, relayed
            assert wait_for(lambda: sender.superseded)
            robot = Robot("r1", _endpoint)
            assert wait_for(lambda: "r1" in sender.presence.alive())
            time.sleep(0.5)  # well past the republish delay
            assert release not in robot.received()
    finally:
        other.close()
        listener.close()
        if robot is not None:
            robot.close()


# -- the CLI's first publish, before msgs is imported -------------------------------------------------------

@pytest.mark.parametrize("command", [
    FleetCommand(1_700_000_123.456, CommandKind.ESTOP),
    FleetCommand(1_700_000_123.5, CommandKind.RELEASE, "robot-07"),
    FleetCommand(1_700_000_124.0, CommandKind.DESIGNATE_TARGET, "", 1.5, -2.25),
])
def test_the_clis_first_publish_is_byte_for_byte_what_msgs_wire_sends(command):
    kind = {v: k for k, v in cli.KINDS.items()}[int(command.kind)]
    assert CommandKind(cli.KINDS[kind]) is command.kind
    assert encode_command(command.stamp, int(command.kind), command.robot_id, command.x, command.y) \
        == wire.encode(command)


def test_the_first_publish_needs_no_numpy():
    code = ("import sys, msgs.framing, msgs.zenoh_config, msgs.keys; "
            "print('numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_cli_starts_without_msgs_and_numpy():
    code = ("import sys, fleet.cli; "
            "print(sorted(m for m in sys.modules if m == 'numpy' or m.startswith('msgs')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr
