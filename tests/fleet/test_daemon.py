"""The coordinator process against fake robots: zenoh peers on 127.0.0.1 (multicast off) that hold a
liveliness token, publish RobotReports at 10 Hz and listen for plans and commands.

Figures (join-to-plan, leave-to-plan, silence-to-plan) are printed, not asserted: run with -s to see them.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from fleet import cli
from fleet.daemon import Coordinator
from fleet.fleet_config import load
from fleet.recording import FleetLog, record
from msgs import keys, wire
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
from msgs.zenoh_session import TypedPublisher, TypedSubscriber, ZenohSettings, declare_alive, open_session
from tests.loopback import WAIT, free_endpoint, wait_for

FLEET = "daemon"
TARGET = (3.0, 0.0)
HALF_WIDTH = 2.5  # the corridor's walls at y = +-2.5 m

ROOT = Path(__file__).resolve().parents[2]




def corridor_points() -> np.ndarray:
    x = np.arange(-5.0, 10.0, 0.1)
    return np.concatenate([np.stack([x, np.full_like(x, s * HALF_WIDTH)], axis=1) for s in (1, -1)]).astype(
        np.float32)


class Inbox:
    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, _key, message):
        with self.lock:
            self.items.append((time.time(), message))

    def snapshot(self):
        with self.lock:
            return list(self.items)


class FakeRobot:
    """A robot at `xy` in the corridor that sees the target standing at TARGET."""

    def __init__(self, robot_id: str, coordinator: str, xy) -> None:
        self.robot_id = robot_id
        self.xy = xy
        self.points = corridor_points()
        self.session = open_session(ZenohSettings(listen=(free_endpoint(),), connect=(coordinator,)))
        self.plans = Inbox()
        self.commands = Inbox()
        self._subs = [TypedSubscriber(self.session, keys.plan(FLEET), FormationPlan, self.plans),
                      TypedSubscriber(self.session, keys.command(FLEET), FleetCommand, self.commands)]
        self._pub = TypedPublisher(self.session, keys.report(FLEET, robot_id))
        self.token = declare_alive(self.session, keys.robot_alive(FLEET, robot_id))
        self.reporting = threading.Event()
        self.reporting.set()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._report_loop, daemon=True)
        self._thread.start()

    def report(self, now: float) -> RobotReport:
        """FOLLOW_PLAN, or ESTOP from an e-stop addressed to it until a release (the operator confirms it)."""
        cov = np.diag([0.01, 0.01, 0.04, 0.04])
        target = TargetEstimate(now, *TARGET, 0.0, 0.0, cov, TargetStatus.TRACKING)
        latched = [c.kind for _, c in self.commands.snapshot() if c.robot_id in ("", self.robot_id)
                   and c.kind in (CommandKind.ESTOP, CommandKind.RELEASE)]
        mode = RobotMode.ESTOP if latched and latched[-1] is CommandKind.ESTOP else RobotMode.FOLLOW_PLAN
        return RobotReport(self.robot_id, now, Pose2D(*self.xy, 0.0), 0.0, 0.0, mode, target, self.points)

    def _report_loop(self) -> None:
        while not self._closed.wait(0.1):
            if self.reporting.is_set():
                self._pub.publish(self.report(time.time()))

    def plans_since(self, t: float) -> list[FormationPlan]:
        return [p for received, p in self.plans.snapshot() if received >= t]

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._thread.join()
        self.session.close()


class RunningCoordinator:
    """fleet.daemon.Coordinator on its own session, planning on a thread."""

    def __init__(self, plan_rate: float = 10.0, fleet_log=None, ros2=None, **kwargs) -> None:
        self.endpoint = free_endpoint()
        self.cfg = load(listen=[self.endpoint], fleet=FLEET, plan_rate=plan_rate)
        if ros2 is not None:
            self.cfg = dataclasses.replace(self.cfg, ros2=ros2)
        self.session = open_session(self.cfg.zenoh)
        self.coordinator = Coordinator(self.cfg, self.session, fleet_log, **kwargs)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.coordinator.run, args=(self._stop,), daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self.coordinator.wake()
        self._thread.join()
        self.coordinator.close()
        self.session.close()


@pytest.fixture
def coordinator():
    c = RunningCoordinator()
    yield c
    c.close()


@pytest.fixture
def robots(coordinator):
    made = []

    def make(robot_id, xy):
        made.append(FakeRobot(robot_id, coordinator.endpoint, xy))
        return made[-1]

    yield make
    for r in made:
        r.close()


def plan_with(robot, ids, since=0.0):
    """The first plan `robot` received after `since` that plans for exactly `ids`, or None."""
    return next((p for p in robot.plans_since(since) if set(p.robot_ids) == set(ids)), None)


def test_the_plan_gives_each_robot_its_own_goal_in_the_comfort_band(coordinator, robots):
    t0 = time.time()
    a, b = robots("r1", (0.0, 1.0)), robots("r2", (0.0, -1.0))
    assert wait_for(lambda: plan_with(a, {"r1", "r2"}) and plan_with(b, {"r1", "r2"})), "no plan for both"
    plan = plan_with(b, {"r1", "r2"})
    print(f"\nfirst plan for both robots {plan.stamp - t0:.3f} s after they started")
    field = coordinator.cfg.core.field
    goals = np.array([plan.goal_for("r1"), plan.goal_for("r2")])
    distances = np.hypot(*(goals - np.array(TARGET)).T)
    assert np.all((distances >= field.comfort_min) & (distances <= field.comfort_max)), distances
    assert np.all(np.abs(goals[:, 1]) < HALF_WIDTH - field.robot_radius), "a goal outside the corridor"
    assert np.hypot(*(goals[0] - goals[1])) >= field.separation
    assert plan.mode == "potential" and plan.target.status is TargetStatus.TRACKING


def test_a_robot_whose_token_is_withdrawn_leaves_the_next_plan(coordinator, robots):
    stay, leave = robots("r1", (0.0, 1.0)), robots("r2", (0.0, -1.0))
    assert wait_for(lambda: plan_with(stay, {"r1", "r2"})), "no plan for both"
    t_leave = time.time()
    leave.token.undeclare()  # it still reports: membership comes from liveliness, not from reports
    assert wait_for(lambda: plan_with(stay, {"r1"}, since=t_leave)), "the robot that left is still planned"
    first = plan_with(stay, {"r1"}, since=t_leave)
    print(f"\ntoken withdrawn -> first plan without it: {1e3 * (first.stamp - t_leave):.1f} ms "
          f"(lease {coordinator.cfg.robot_lease} s)")
    assert wait_for(lambda: any(p.seq > first.seq for p in stay.plans_since(t_leave)))
    later = [p for p in stay.plans_since(t_leave) if p.seq > first.seq]
    assert all("r2" not in p.robot_ids for p in later)
    robots_seen = {r["id"]: r for r in coordinator.coordinator.status()["robots"]}
    assert not robots_seen["r2"]["alive"] and robots_seen["r2"]["health"].startswith("gone")


def test_a_robot_that_falls_silent_leaves_the_plan_though_its_token_stays(coordinator, robots):
    stay, silent = robots("r1", (0.0, 1.0)), robots("r2", (0.0, -1.0))
    assert wait_for(lambda: plan_with(stay, {"r1", "r2"})), "no plan for both"
    t_silent = time.time()
    silent.reporting.clear()
    assert wait_for(lambda: plan_with(stay, {"r1"}, since=t_silent)), "the silent robot is still planned"
    first = plan_with(stay, {"r1"}, since=t_silent)
    print(f"\nreports stop -> first plan without it: {first.stamp - t_silent:.3f} s "
          f"(core.max_report_age {coordinator.cfg.core.max_report_age} s)")
    t_back = time.time()
    silent.reporting.set()
    assert wait_for(lambda: plan_with(stay, {"r1", "r2"}, since=t_back)), "it never rejoined"


FROZEN_ROBOT = textwrap.dedent("""
    import sys, time
    import numpy as np
    from msgs import keys
    from msgs.geometry import Pose2D
    from msgs.messages import RobotMode, RobotReport
    from msgs.zenoh_session import TypedPublisher, ZenohSettings, declare_alive, open_session
    fleet, listen, connect = sys.argv[1:4]
    session = open_session(ZenohSettings(listen=(listen,), connect=(connect,)))
    token = declare_alive(session, keys.robot_alive(fleet, "frozen"))
    pub = TypedPublisher(session, keys.report(fleet, "frozen"))
    print("up", flush=True)
    while True:
        pub.publish(RobotReport("frozen", time.time(), Pose2D(0.0, -1.0, 0.0), 0.0, 0.0,
                                RobotMode.FOLLOW_PLAN, None, np.zeros((0, 2), np.float32)))
        time.sleep(0.1)
""")


def test_a_frozen_robot_process_loses_its_token_after_the_zenoh_lease(coordinator):
    """SIGSTOP: the link stays open but nothing comes through, as after a power loss or a hung host."""
    argv = [sys.executable, "-c", FROZEN_ROBOT, FLEET, free_endpoint(), coordinator.endpoint]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        status = coordinator.coordinator.status

        def alive():
            return {r["id"] for r in status()["robots"] if r["alive"]}

        assert wait_for(lambda: "frozen" in alive()), "the robot never joined"
        t_stop = time.time()
        os.kill(proc.pid, signal.SIGSTOP)
        assert wait_for(lambda: "frozen" not in alive()), "a frozen robot kept its token"
        print(f"\nSIGSTOP -> token withdrawn: {time.time() - t_stop:.3f} s "
              f"(zenoh.lease {coordinator.cfg.zenoh.lease} s)")
    finally:
        proc.kill()
        proc.wait()


def test_status_lists_the_robots_with_their_mode_and_the_target(coordinator, robots, capsys):
    robots("r1", (0.0, 1.0))
    robots("r2", (0.0, -1.0))
    status = coordinator.coordinator.status
    assert wait_for(lambda: status()["plan_seq"] is not None and len(status()["robots"]) == 2
                    and all(r["report_age"] is not None for r in status()["robots"]))
    t0 = time.monotonic()
    code = cli.main(["status", "--connect", coordinator.endpoint, "--fleet", FLEET])
    elapsed = time.monotonic() - t0
    out = capsys.readouterr().out
    print(f"\nstatus (new session, link, query, render) answered in {elapsed:.3f} s")
    assert code == 0, out
    lines = out.splitlines()
    assert lines[0].startswith(f"fleet {FLEET}  mode potential  plan #")
    assert lines[1].startswith("target: TRACKING at (3.00, 0.00) m")
    assert "robots: 2 alive of 2 seen" in out
    rows = {line.split()[0]: line for line in lines if line.startswith("  r")}
    assert sorted(rows) == ["r1", "r2"]
    assert all("yes" in row and "FOLLOW_PLAN" in row and row.endswith(" ok") for row in rows.values()), out


def test_status_without_a_coordinator_says_so(capsys):
    code = cli.main(["status", "--connect", free_endpoint(), "--fleet", FLEET, "--timeout", "0.3"])
    assert code == 1
    assert "no status from the coordinator" in capsys.readouterr().err


def commands_of(robot, kind):
    return [c for _, c in robot.commands.snapshot() if c.kind is kind]


def test_estop_release_and_target_reach_the_robots(coordinator, robots, capsys):
    a, b = robots("r1", (0.0, 1.0)), robots("r2", (0.0, -1.0))
    assert wait_for(lambda: plan_with(a, {"r1", "r2"}))
    link = ["--connect", coordinator.endpoint, "--fleet", FLEET]

    assert cli.main(["estop", *link]) == 0, capsys.readouterr()
    assert "ESTOP sent to all robots: reached r1, r2" in capsys.readouterr().out
    assert wait_for(lambda: commands_of(a, CommandKind.ESTOP) and commands_of(b, CommandKind.ESTOP))
    assert all(c.robot_id == "" for r in (a, b) for c in commands_of(r, CommandKind.ESTOP))

    assert cli.main(["release", "--robot", "r1", *link]) == 0, capsys.readouterr()
    assert wait_for(lambda: commands_of(a, CommandKind.RELEASE) and commands_of(b, CommandKind.RELEASE))
    assert all(c.robot_id == "r1" for r in (a, b) for c in commands_of(r, CommandKind.RELEASE))

    assert cli.main(["target", "--at", "1.5", "-2", *link]) == 0, capsys.readouterr()
    assert wait_for(lambda: commands_of(a, CommandKind.DESIGNATE_TARGET))
    designate = commands_of(a, CommandKind.DESIGNATE_TARGET)[0]
    assert (designate.x, designate.y, designate.robot_id) == (1.5, -2.0, "")


def test_an_estop_for_a_robot_nobody_sees_fails_and_names_it(coordinator, robots, capsys):
    robots("r1", (0.0, 1.0))
    code = cli.main(["estop", "--robot", "r7", "--wait", "0.3", "--connect", coordinator.endpoint,
                     "--fleet", FLEET])
    assert code == 1
    assert "NOT reached: r7" in capsys.readouterr().out


def test_malformed_and_forged_reports_are_counted_per_source_and_planning_goes_on(coordinator, robots):
    a = robots("r1", (0.0, 1.0))
    assert wait_for(lambda: plan_with(a, {"r1"}))
    bad_key = keys.report(FLEET, "r9")
    with open_session(ZenohSettings(connect=(coordinator.endpoint,))) as vandal:
        pub = vandal.declare_publisher(bad_key)
        assert wait_for(lambda: pub.matching_status.matching)
        pub.put(b"not a message")
        pub.put(wire.encode(a.report(time.time())))  # r1's report on r9's key
        assert wait_for(lambda: coordinator.coordinator.malformed.get(bad_key) == 2)
        pub.undeclare()
    t = time.time()
    assert wait_for(lambda: plan_with(a, {"r1"}, since=t)), "planning stopped"


def test_absurd_future_stale_and_ghost_reports_never_enter_the_plan(coordinator, robots):
    """One absurd but finite report once stopped all planning (an infeasible assignment); a future stamp
    outranked a robot's real reports; a token without reports got a goal. Now each is refused by reason,
    the robot it names is marked invalid, and the plans go on for the real robot alone."""
    a = robots("r1", (0.0, 1.0))
    assert wait_for(lambda: plan_with(a, {"r1"}))
    now = time.time()
    forged = [(keys.report(FLEET, "r1"), dataclasses.replace(a.report(now), pose=Pose2D(1e300, -1e300, 0.0))),
              (keys.report(FLEET, "r1"), a.report(now + 3600.0)),
              (keys.report(FLEET, "g2"), dataclasses.replace(a.report(now - 100.0), robot_id="g2"))]
    with open_session(ZenohSettings(connect=(coordinator.endpoint,))) as vandal:
        ghost = declare_alive(vandal, keys.robot_alive(FLEET, "g1"))
        for key, report in forged:
            pub = vandal.declare_publisher(key)
            assert wait_for(lambda p=pub: p.matching_status.matching)
            pub.put(wire.encode(report))
        reasons = lambda: coordinator.coordinator.rejections.snapshot()["by_reason"]  # noqa: E731
        assert wait_for(lambda: {"out_of_range:pose.x", "stamp_future", "stamp_stale"} <= set(reasons()))
        status = coordinator.coordinator.status()
        rows = {r["id"]: r for r in status["robots"]}
        assert "in the future" in rows["r1"]["invalid"] and rows["g1"]["goal"] is None  # the last refusal
        t = time.time()
        assert wait_for(lambda: plan_with(a, {"r1"}, since=t)), "planning stopped"
        ghost.undeclare()
    assert all(set(p.robot_ids) == {"r1"} for p in a.plans_since(now))
    assert coordinator.coordinator.errors == 0
    assert status["rejected"]["by_reason"]["stamp_future"] == 1


def recorded_run(path, ros2_log=None) -> list:
    """A coordinator recording to `path` (and `ros2_log`) while two robots report, until three plans for both;
    everything closed. The plans r1 received."""
    fleet_log = FleetLog()
    writer = record(fleet_log, path)
    c = RunningCoordinator(fleet_log=fleet_log, ros2_log=ros2_log)
    a, b = FakeRobot("r1", c.endpoint, (0.0, 1.0)), FakeRobot("r2", c.endpoint, (0.0, -1.0))
    try:
        assert wait_for(lambda: sum(set(p.robot_ids) == {"r1", "r2"} for p in a.plans_since(0)) >= 3)
    finally:
        a.close()
        b.close()
        c.close()
        writer.close()
        if ros2_log is not None:
            ros2_log.close()
    return a.plans_since(0)


def test_a_recorded_run_holds_scans_poses_target_field_and_goals(tmp_path):
    path = tmp_path / "run.mcap"
    plans = {p.seq: p for p in recorded_run(path)}
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        messages = [(ch.topic, msg) for _, ch, msg in reader.iter_messages()]
    assert topics["/robots/r1/scan"] == "foxglove.PointCloud"
    assert topics["/robots/r2/pose"] == "foxglove.PoseInFrame"
    assert topics["/target"] == "foxglove.PoseInFrame"
    assert topics["/field"] == "foxglove.Grid"
    assert topics["/goals"] == "foxglove.PosesInFrame"
    counts = {t: sum(1 for topic, _ in messages if topic == t) for t in topics}
    assert min(counts[t] for t in ("/robots/r1/scan", "/target", "/field", "/goals", "/plan")) >= 3
    # Every plan recorded is a plan the robots received, goal for goal.
    for topic, msg in messages:
        if topic == "/plan":
            rec = json.loads(msg.data)
            if rec["seq"] in plans:
                np.testing.assert_allclose(rec["goals"], plans[rec["seq"]].goals)
                assert tuple(rec["robot_ids"]) == plans[rec["seq"]].robot_ids


def test_with_ros2_on_the_coordinator_publishes_target_goals_and_map_as_rmw_zenoh_does():
    from ros2face import messages
    from ros2face.settings import CoordinatorRos2Settings

    c = RunningCoordinator(ros2=CoordinatorRos2Settings(enabled=True, domain_id=7))
    a, b = FakeRobot("r1", c.endpoint, (0.0, 1.0)), FakeRobot("r2", c.endpoint, (0.0, -1.0))
    peer = open_session(ZenohSettings(connect=(c.endpoint,)))
    got: dict[str, list[bytes]] = {}
    lock = threading.Lock()

    def keep(sample) -> None:
        with lock:
            got.setdefault(str(sample.key_expr).split("/")[2], []).append(sample.payload.to_bytes())

    sub = peer.declare_subscriber("7/fleet/**", keep)
    try:
        assert wait_for(lambda: sum(set(p.robot_ids) == {"r1", "r2"} for p in a.plans_since(0)) >= 3)
        assert wait_for(lambda: all(len(got.get(t, [])) >= 3 for t in ("target", "goals", "map")))
        tokens = [str(r.ok.key_expr) for r in peer.liveliness().get("@ros2_lv/7/**", timeout=2.0) if r.ok]
        assert sum("/MP/%/%fleet/follow_fleet/%fleet%" in t for t in tokens) == 3, tokens
        with lock:
            goals = [messages.decode(g, "geometry_msgs/msg/PoseArray") for g in got["goals"]]
            target = messages.decode(got["target"][-1], "geometry_msgs/msg/PoseStamped")
            grid = messages.decode(got["map"][-1], "nav_msgs/msg/OccupancyGrid")
        planned = [p.goals for p in a.plans_since(0) if len(p.robot_ids) == 2]
        published = [np.array([[q.position.x, q.position.y] for q in g.poses])
                     for g in goals if len(g.poses) == 2]
        assert published and all(any(np.allclose(g, p) for p in planned) for g in published)
        assert target.header.frame_id == "fleet"
        assert np.hypot(target.pose.position.x - TARGET[0], target.pose.position.y - TARGET[1]) < 0.3
        assert grid.header.frame_id == "fleet" and (np.asarray(grid.data) > 0).sum() > 50  # the walls
        assert c.coordinator.status()["ros2"]["published"] >= 3
    finally:
        sub.undeclare()
        peer.close()
        a.close()
        b.close()
        c.close()


def test_a_ros2_recording_beside_the_foxglove_one_decodes_every_message_with_mcap_ros2_support(tmp_path):
    from mcap_ros2.decoder import DecoderFactory

    from fleet.recording import Ros2Log, ros2_path

    path = tmp_path / "run.mcap"
    plans = {p.seq: p for p in recorded_run(path, Ros2Log(ros2_path(path)))}
    assert ros2_path(path) == tmp_path / "run.ros2.mcap" and path.exists()
    decoded: dict[str, list] = {}
    schemas: dict[str, str] = {}
    with ros2_path(path).open("rb") as f:  # iter_decoded_messages raises on a message it cannot decode
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            schemas[channel.topic] = schema.name
            decoded.setdefault(channel.topic, []).append(msg)
    assert schemas["/robots/r1/scan"] == "sensor_msgs/msg/PointCloud2"
    assert schemas["/robots/r2/pose"] == "geometry_msgs/msg/PoseStamped"
    assert schemas["/tf"] == "tf2_msgs/msg/TFMessage" and schemas["/field"] == "nav_msgs/msg/OccupancyGrid"
    assert schemas["/goals"] == "geometry_msgs/msg/PoseArray" and schemas["/plan"] == "std_msgs/msg/String"
    assert min(len(decoded[t]) for t in ("/robots/r1/scan", "/target", "/field", "/goals", "/plan")) >= 3
    pose = decoded["/robots/r1/pose"][-1]
    assert (pose.pose.position.x, pose.pose.position.y) == (0.0, 1.0)
    cloud = decoded["/robots/r1/scan"][-1]
    assert cloud.width == len(corridor_points())
    for text, goals in zip(decoded["/plan"], decoded["/goals"], strict=True):
        rec = json.loads(text.data)
        assert np.allclose(rec["goals"], [[g.position.x, g.position.y] for g in goals.poses])
        if rec["seq"] in plans:
            np.testing.assert_allclose(rec["goals"], plans[rec["seq"]].goals)


class StalledLog:
    """A fleet log on a disk that hangs: its first write blocks until `release` is set."""

    def __init__(self) -> None:
        self.stalled = threading.Event()
        self.release = threading.Event()
        self.plans = 0

    def reports(self, _reports, _now) -> None:
        self.stalled.set()
        self.release.wait(WAIT)

    def command(self, _command, _now) -> None:
        pass

    def plan_from(self, _plan, _snapshot, _field, _now) -> None:
        self.plans += 1

    def status(self, _status, _now) -> None:
        pass


def test_a_stalled_recording_drops_its_oldest_cycles_and_the_plans_go_on():
    fleet_log = StalledLog()
    c = RunningCoordinator(fleet_log=fleet_log, record_queue=3)
    a = FakeRobot("r1", c.endpoint, (0.0, 1.0))
    try:
        assert fleet_log.stalled.wait(WAIT), "the recording never started"
        t = time.time()
        assert wait_for(lambda: len(a.plans_since(t)) >= 10), "plans stopped while the recording stalled"
        recording = c.coordinator.status()["recording"]
        assert recording["queued"] == 3 and recording["dropped"] > 0 and recording["written"] == 0
        assert fleet_log.plans == 0
        fleet_log.release.set()
        assert wait_for(lambda: fleet_log.plans > 0), "the recording did not go on once the disk came back"
    finally:
        fleet_log.release.set()
        a.close()
        c.close()


def test_follow_fleet_run_notifies_systemd_and_stops_cleanly_on_sigterm(tmp_path):
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.settimeout(WAIT)
    endpoint = free_endpoint()
    config = tmp_path / "fleet.toml"
    config.write_text(f'fleet = "{FLEET}"\nplan_rate = 5.0\n[zenoh]\nlisten = ["{endpoint}"]\n'
                      'insecure = true\n')
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"), WATCHDOG_USEC="400000")
    env.pop("WATCHDOG_PID", None)
    argv = [sys.executable, "-m", "fleet.cli", "run", "--config", str(config), "--mode", "fixed"]
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ready = notify.recv(4096).decode()
        assert ready.startswith("READY=1") and "STATUS=mode=fixed" in ready
        got = [notify.recv(4096).decode() for _ in range(3)]
        assert "WATCHDOG=1" in got
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(WAIT)
        print(f"\nSIGTERM -> exit: {time.monotonic() - t_term:.3f} s (includes Python teardown)")
        output = proc.stdout.read()
        assert code == 0, output
        rest = []
        notify.setblocking(False)
        while True:
            try:
                rest.append(notify.recv(4096).decode())
            except BlockingIOError:
                break
        assert "STOPPING=1" in rest and not any(m.startswith("READY=1") for m in got + rest)
        assert "coordinator stopped" in output
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        notify.close()


def test_without_tls_and_access_control_the_coordinator_refuses_to_start(tmp_path, capsys):
    config = tmp_path / "fleet.toml"
    config.write_text('[zenoh]\nlisten = ["tcp/127.0.0.1:7447"]\n')
    assert cli.main(["run", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "refuses to start without mutual TLS and access control" in err and "insecure = true" in err
    peer = ROOT / "systemd" / "zenoh-peer.json5"  # a config file without TLS nor an ACL is no better
    config.write_text(f'[zenoh]\nlisten = ["tcp/127.0.0.1:7447"]\nconfig_file = "{peer}"\n')
    assert cli.main(["run", "--config", str(config)]) == 2
    assert "access_control/enabled is not true" in capsys.readouterr().err


def test_a_bad_config_is_refused_naming_the_key(tmp_path, capsys):
    config = tmp_path / "fleet.toml"
    config.write_text('plan_rate = 50.0\n[zenoh]\nlisten = ["tcp/127.0.0.1:7447"]\n')
    assert cli.main(["run", "--config", str(config)]) == 2
    assert "plan_rate: 50.0 Hz is outside the allowed range [5.0, 10.0]" in capsys.readouterr().err



@pytest.mark.parametrize("schemas", ["foxglove", "ros2", "both"])
def test_the_live_view_starts_whatever_the_recording_and_each_schema_gets_its_file(tmp_path, schemas):
    from fleet.daemon import open_sinks
    from ros2face.settings import CoordinatorRos2Settings

    cfg = load(listen=[free_endpoint()], fleet=FLEET)
    cfg = dataclasses.replace(cfg, ros2=CoordinatorRos2Settings(record=schemas))
    fleet_log, writer, server, ros2_log = open_sinks(cfg, None, 0, "127.0.0.1")
    try:
        assert fleet_log is not None and server is not None and server.port > 0
        assert writer is None and ros2_log is None
    finally:
        server.stop()
    path = tmp_path / "run.mcap"
    fleet_log, writer, server, ros2_log = open_sinks(cfg, path, None, "127.0.0.1")
    assert server is None
    assert (writer is not None) == (schemas != "ros2") and (ros2_log is not None) == (schemas != "foxglove")
    for sink in (writer, ros2_log):
        if sink is not None:
            sink.close()
    files = {"foxglove": {"run.mcap"}, "ros2": {"run.mcap"}, "both": {"run.mcap", "run.ros2.mcap"}}[schemas]
    assert {p.name for p in tmp_path.iterdir()} == files
