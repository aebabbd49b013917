"""The shipped TLS + access-control configs (systemd/tls/) on loopback: who may connect, who may publish what.

Every session is opened through the project's own path (`ZenohSettings(config_file=...)` and `open_session`),
with the shipped JSON5 files; only the certificate directory is moved from /etc/socialfollow/tls to a
temporary one made by systemd/tls/make-certs.sh. Negative checks are paired with a positive control over the
same time window: the forbidden message is sent over and over while an allowed one from the same sender (or
an honest peer started at the same moment) keeps arriving, and the forbidden one must never arrive.
"""

import shutil
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh

from msgs import keys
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
from msgs.ports import free_port
from msgs.zenoh_session import (
    RobotPresence,
    TypedPublisher,
    TypedSubscriber,
    ZenohSettings,
    declare_alive,
    open_session,
    query_json,
    serve_json,
    zenoh_config,
)
from tests.loopback import WAIT, wait_for

TLS_DIR = Path(__file__).resolve().parents[2] / "systemd" / "tls"
SHIPPED = {role: TLS_DIR / f"zenoh-{role}-tls.json5" for role in ("robot", "coordinator", "operator")}
FLEET = "default"  # the fleet the shipped access_control block names
CONTROL = 20  # allowed messages that must arrive while the forbidden one is being sent

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="make-certs.sh needs openssl")






def make_certs(out: Path, *names: str) -> None:
    subprocess.run(["sh", str(TLS_DIR / "make-certs.sh"), str(out), *names], check=True, capture_output=True)


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> dict[str, Path]:
    """The fleet CA with its certificates, and a second CA that signed a look-alike robot-r1."""
    fleet = tmp_path_factory.mktemp("fleet-ca")
    make_certs(fleet, "coordinator", "operator", "robot-r1", "robot-r2", "robot-r9")
    rogue = tmp_path_factory.mktemp("rogue-ca")
    make_certs(rogue, "robot-r1")
    return {"fleet": fleet, "rogue": rogue}


class Node:
    """Installs one process's config and certificates the way docs/security.md says, in a temporary /etc."""

    def __init__(self, root: Path, ca_dir: Path, role: str, name: str) -> None:
        tls = root / "tls"
        tls.mkdir(parents=True)
        shutil.copy(ca_dir / "ca.pem", tls / "ca.pem")
        shutil.copy(ca_dir / f"{name}.pem", tls / f"{role}.pem")
        shutil.copy(ca_dir / f"{name}.key", tls / f"{role}.key")
        self.config_file = root / SHIPPED[role].name
        self.config_file.write_text(SHIPPED[role].read_text().replace("/etc/socialfollow/tls/", f"{tls}/"))

    def settings(self, **endpoints) -> ZenohSettings:
        return ZenohSettings(config_file=str(self.config_file), **endpoints)


@pytest.fixture
def mesh(tmp_path, certs):
    """open(role, name, rogue=False, listen=False) -> a session of that certificate joined to one coordinator
    that listens on a TLS loopback endpoint; all closed at the end."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    sessions = []

    def open_node(role: str, name: str, rogue: bool = False, listen: bool = False) -> zenoh.Session:
        node = Node(tmp_path / f"{name}-{len(sessions)}", certs["rogue" if rogue else "fleet"], role, name)
        endpoints = {"listen": (endpoint,)} if listen else {"connect": (endpoint,)}
        if role == "robot":  # robots listen too (the shipped file says 0.0.0.0:7447): on loopback here
            endpoints["listen"] = (f"tls/127.0.0.1:{free_port()}",)
        session = open_session(node.settings(**endpoints))
        sessions.append(session)
        return session

    open_node.endpoint = endpoint
    open_node.coordinator = open_node("coordinator", "coordinator", listen=True)
    try:
        yield open_node
    finally:
        for session in reversed(sessions):
            session.close()


def linked(a: zenoh.Session, b: zenoh.Session) -> bool:
    return b.info.zid() in list(a.info.peers_zid())


class Inbox:
    def __init__(self):
        self.items = []
        self.lock = threading.Lock()

    def __call__(self, key, message):
        with self.lock:
            self.items.append((key, message))

    def keys(self) -> list[str]:
        with self.lock:
            return [k for k, _ in self.items]


def report(robot_id: str, stamp: float = 1.0) -> RobotReport:
    return RobotReport(robot_id, stamp, Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, RobotMode.FOLLOW_LOCAL, None,
                       np.zeros((0, 2), dtype=np.float32))


def plan(stamp: float = 1.0) -> FormationPlan:
    target = TargetEstimate(stamp, 3.0, 0.0, 0.0, 0.0, np.eye(4), TargetStatus.TRACKING)
    return FormationPlan(stamp, 7, "fixed", target, ("r1",), np.array([[2.0, 0.5]]))


def keep_sending(until, *sends) -> bool:
    """Call every send (forbidden and allowed) every 20 ms until `until()` holds; False at the deadline."""
    return wait_for(lambda: ([send() for send in sends], until())[1])


def test_the_three_shipped_configs_share_one_deny_by_default_policy_over_mutual_tls():
    configs = {role: zenoh.Config.from_file(str(path)) for role, path in SHIPPED.items()}
    acl = {role: cfg.get_json("access_control") for role, cfg in configs.items()}
    assert acl["robot"] == acl["coordinator"] == acl["operator"]
    for role, cfg in configs.items():
        assert cfg.get_json("transport/link/protocols") == '["tls"]'
        assert cfg.get_json("transport/link/tls/enable_mtls") == "true"
        assert cfg.get_json("transport/link/tls/root_ca_certificate") == '"/etc/socialfollow/tls/ca.pem"'
        assert cfg.get_json("transport/link/tls/connect_certificate") == f'"/etc/socialfollow/tls/{role}.pem"'
        assert '"default_permission":"deny"' in acl[role]
        # The session layer keeps the file's TLS and ACL when it applies the [zenoh] table over it.
        merged = zenoh_config(ZenohSettings(config_file=str(SHIPPED[role]), connect=("tls/127.0.0.1:1",)))
        assert merged.get_json("access_control") == acl[role]
        assert merged.get_json("transport/link/tls/enable_mtls") == "true"


def test_certified_robot_reports_tokens_and_status_reach_the_coordinator_and_its_plan_reaches_the_robot(mesh):
    coordinator = mesh.coordinator
    robot = mesh("robot", "robot-r1")
    assert wait_for(lambda: linked(coordinator, robot)), "the certified robot never linked"
    reports, plans = Inbox(), Inbox()
    with TypedSubscriber(coordinator, keys.all_reports(FLEET), RobotReport, reports), \
            TypedSubscriber(robot, keys.plan(FLEET), FormationPlan, plans), \
            RobotPresence(coordinator, FLEET) as presence, \
            TypedPublisher(robot, keys.report(FLEET, "r1")) as report_pub, \
            TypedPublisher(coordinator, keys.plan(FLEET)) as plan_pub:
        token = declare_alive(robot, keys.robot_alive(FLEET, "r1"))
        status = serve_json(robot, keys.robot_status(FLEET, "r1"), lambda: {"mode": "follow_local"})
        assert keep_sending(lambda: reports.keys() and plans.keys(),
                            lambda: report_pub.publish(report("r1")), lambda: plan_pub.publish(plan()))
        assert wait_for(lambda: presence.alive() == {"r1"})
        answer = query_json(coordinator, keys.robot_status(FLEET, "r1"), timeout=WAIT)
        assert answer == {"mode": "follow_local"}
        status.undeclare()
        token.undeclare()
    assert plans.items[0][1].goals.tolist() == [[2.0, 0.5]]


@pytest.mark.parametrize("peer", ["certificate of another CA", "no client certificate", "plain tcp"])
def test_a_peer_without_a_certificate_of_the_fleet_ca_cannot_connect(mesh, tmp_path, certs, peer):
    coordinator = mesh.coordinator
    port = mesh.endpoint.rsplit(":", 1)[1]
    if peer == "certificate of another CA":
        intruder = mesh("robot", "robot-r1", rogue=True)
    else:
        node = Node(tmp_path / "intruder", certs["fleet"], "robot", "robot-r1")
        if peer == "no client certificate":
            # A TLS client that trusts the fleet CA but has no certificate of its own to show.
            cfg = zenoh_config(node.settings(connect=(mesh.endpoint,)))
            cfg.insert_json5("listen/endpoints", "[]")
            cfg.insert_json5("transport/link/tls/enable_mtls", "false")
            for side in ("connect", "listen"):
                cfg.insert_json5(f"transport/link/tls/{side}_certificate", "null")
                cfg.insert_json5(f"transport/link/tls/{side}_private_key", "null")
        else:
            cfg = zenoh_config(ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",)))
        intruder = zenoh.open(cfg)
    honest = mesh("robot", "robot-r2")
    reports = Inbox()
    with TypedSubscriber(coordinator, keys.all_reports(FLEET), RobotReport, reports), \
            TypedPublisher(intruder, keys.report(FLEET, "r1")) as forged, \
            TypedPublisher(honest, keys.report(FLEET, "r2")) as real:
        assert keep_sending(lambda: reports.keys().count(keys.report(FLEET, "r2")) >= CONTROL,
                            lambda: forged.publish(report("r1")), lambda: real.publish(report("r2")))
        assert keys.report(FLEET, "r1") not in reports.keys()
        assert not linked(coordinator, intruder) and list(intruder.info.peers_zid()) == []
    if peer != "certificate of another CA":
        intruder.close()


def test_a_robot_certificate_cannot_publish_a_plan_or_a_command(mesh):
    coordinator = mesh.coordinator
    robot = mesh("robot", "robot-r1")
    assert wait_for(lambda: linked(coordinator, robot))
    reports, plans, commands = Inbox(), Inbox(), Inbox()
    with TypedSubscriber(coordinator, keys.all_reports(FLEET), RobotReport, reports), \
            TypedSubscriber(coordinator, keys.plan(FLEET), FormationPlan, plans), \
            TypedSubscriber(coordinator, keys.command(FLEET), FleetCommand, commands), \
            TypedPublisher(robot, keys.plan(FLEET)) as forged_plan, \
            TypedPublisher(robot, keys.command(FLEET), urgent=True) as forged_command, \
            TypedPublisher(robot, keys.report(FLEET, "r1")) as own:
        # Same link, same sender: the allowed report arriving shows the forbidden ones were not just late.
        assert keep_sending(lambda: len(reports.keys()) >= CONTROL,
                            lambda: forged_plan.publish(plan()),
                            lambda: forged_command.publish(FleetCommand(1.0, CommandKind.RELEASE)),
                            lambda: own.publish(report("r1")))
        assert plans.items == [] and commands.items == []


def test_a_robot_certificate_cannot_publish_another_robots_report_or_token(mesh):
    coordinator = mesh.coordinator
    r1 = mesh("robot", "robot-r1")
    r2 = mesh("robot", "robot-r2")
    assert wait_for(lambda: linked(coordinator, r1) and linked(coordinator, r2))
    reports = Inbox()
    with TypedSubscriber(coordinator, keys.all_reports(FLEET), RobotReport, reports), \
            RobotPresence(coordinator, FLEET) as presence, \
            TypedPublisher(r1, keys.report(FLEET, "r2")) as forged, \
            TypedPublisher(r1, keys.report(FLEET, "r1")) as own, \
            TypedPublisher(r2, keys.report(FLEET, "r2")) as real:
        forged_token = declare_alive(r1, keys.robot_alive(FLEET, "r2"))
        own_token = declare_alive(r1, keys.robot_alive(FLEET, "r1"))
        assert keep_sending(lambda: reports.keys().count(keys.report(FLEET, "r1")) >= CONTROL,
                            lambda: forged.publish(report("r2", stamp=666.0)),
                            lambda: own.publish(report("r1")))
        assert keys.report(FLEET, "r2") not in reports.keys()
        assert wait_for(lambda: presence.alive() == {"r1"})
        # r2's own reports still get through, and none of the forged ones (stamp 666) among them.
        assert keep_sending(lambda: keys.report(FLEET, "r2") in reports.keys(),
                            lambda: real.publish(report("r2")))
        assert all(m.stamp != 666.0 for k, m in reports.items if k == keys.report(FLEET, "r2"))
        assert presence.alive() == {"r1"}
        forged_token.undeclare()
        own_token.undeclare()


def test_the_operator_may_command_but_not_plan_and_a_stranger_of_the_fleet_ca_may_do_neither(mesh):
    coordinator = mesh.coordinator
    operator = mesh("operator", "operator")
    stranger = mesh("robot", "robot-r9")  # signed by the fleet CA but named in no rule
    assert wait_for(lambda: linked(coordinator, operator) and linked(coordinator, stranger))
    plans, commands, reports = Inbox(), Inbox(), Inbox()
    with TypedSubscriber(coordinator, keys.plan(FLEET), FormationPlan, plans), \
            TypedSubscriber(coordinator, keys.command(FLEET), FleetCommand, commands), \
            TypedSubscriber(coordinator, keys.all_reports(FLEET), RobotReport, reports), \
            TypedPublisher(operator, keys.plan(FLEET)) as operator_plan, \
            TypedPublisher(operator, keys.command(FLEET), urgent=True) as operator_command, \
            TypedPublisher(stranger, keys.command(FLEET), urgent=True) as stranger_command, \
            TypedPublisher(stranger, keys.report(FLEET, "r9")) as stranger_report:
        assert keep_sending(lambda: len(commands.keys()) >= CONTROL,
                            lambda: operator_plan.publish(plan()),
                            lambda: stranger_command.publish(FleetCommand(2.0, CommandKind.RELEASE)),
                            lambda: stranger_report.publish(report("r9")),
                            lambda: operator_command.publish(FleetCommand(1.0, CommandKind.ESTOP)))
        assert plans.items == [] and reports.items == []
        assert {m.kind for _, m in commands.items} == {CommandKind.ESTOP}
