"""`follow-sim run`: the whole fleet as real processes against emulated devices, the world in real time.

    SilRun(SilConfig(...)) as sil:      # devices up, configs written, processes started, plan seen
        sil.run_for(30.0, progress)     # the world steps in real time; trajectories recorded
        result = sil.finish()           # processes stopped (SIGTERM), metrics, plot

Each robot gets an LD06 on a pty and an ODrive pair behind an slcan pty (`sim_hil.sil.rig`), a robot.toml in
the run folder (anchor = its spawn pose, target hint = the target's start) and a `follow-onboard run`
process; one `follow-fleet run` process plans. zenoh runs on 127.0.0.1 on free ports: the coordinator and
every robot listen, the robots connect to the coordinator, and this harness links to all of them (peers do not
forward for one another) to read reports, plans and statuses. The world holds still until every robot has
received a plan, so the measured run starts with the whole fleet up. A fleet that does not come up (a process
exits during start-up, or some robot holds no plan within `startup_timeout`) raises `StartupError`, whose
`details` say which processes were not ready and why; every process is stopped all the same.

The SIL runs plain TCP on loopback, so every zenoh table it writes says `insecure = true` (no TLS, no ACL).
"""

from __future__ import annotations

import logging
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from msgs import keys
from msgs.errors import ConfigError
from msgs.messages import FormationPlan, RobotMode, RobotReport, TargetStatus
from msgs.ports import free_port
from msgs.zenoh_session import QueryError, TypedSubscriber, ZenohSettings, open_session, query_json
from onboard.core import OnboardConfig
from sim_hil.metrics import episode_metrics
from sim_hil.scenarios import Scenario, load_scenario
from sim_hil.sil.cpu import CpuMeter
from sim_hil.sil.faults import Fault, FaultClock, fault_figures
from sim_hil.sil.harness_gc import HarnessGc
from sim_hil.sil.link_proxy import LinkProxy
from sim_hil.sil.rig import RobotRig, ScanSource, WheelGeometry
from sim_hil.sil.soak import memory_growth, rss_kb, tracebacks
from sim_hil.sil.supervisor import Supervisor
from sim_hil.sil.toml_out import dumps
from sim_hil.sil.world_runner import WorldRunner
from sim_hil.world import World

log = logging.getLogger(__name__)

FLEET = "sil"
# The harness and a robot behind a cut-able link learn no peers by gossip: every link is an explicit endpoint,
# so a link cut by the proxy cannot be bypassed by an autoconnect to the robot's or the coordinator's port.
NO_GOSSIP = "{ scouting: { gossip: { enabled: false } } }\n"
SHIPPED_MODEL = Path(__file__).resolve().parents[2] / "models" / "shipped" / "policy.onnx"


@dataclass(frozen=True)
class SilConfig:
    scenario: str = "crowd"  # a shipped name or a path to a scenario TOML
    robots: int | None = None  # None: the scenario's count
    seed: int = 0
    out: Path = Path("out/sil")
    model: str = "auto"  # "auto": the shipped policy if it exists, else the dynamic-window planner; "": DWA
    world_hz: float = 20.0  # world steps per second (the scenario's dt is replaced by 1 / world_hz)
    coordinator: bool = True
    fleet_mode: str = "potential"
    plan_rate: float = 5.0
    record_mcap: bool = True
    startup_timeout: float = 60.0  # s: every process up and every robot holding a plan
    robot_overrides: dict[str, Any] = field(default_factory=dict)  # extra [core] keys for every robot
    faults: tuple[Fault, ...] = ()  # sim_hil.sil.faults; each robot-join adds a dormant robot to the world
    wheel_bias: dict[str, float] = field(default_factory=dict)  # robot id -> true/nominal wheel radius - 1
    soak_warmup: float | None = None  # s: sample each process's memory then and at the end (sil.soak)
    # s: when no robot has reported the target TRACKING for this long, the operator designates it again at
    # its true position (`follow-fleet target --at X Y`), as a person watching the fleet would; None: never
    redesignate_after: float | None = None
    ros2: bool = False  # `[ros2] enabled` in every process (ros2face): what the ROS 2 face costs


LOG_TAIL = 10  # lines of a process's log in a StartupError


class StartupError(RuntimeError):
    """The fleet did not come up. `details` (plain data, JSON-ready) says which processes were not ready:

        {"error": "not ready within 60 s" | "<name> exited with <rc> during startup",
         "not_ready": {name: {"running": bool, "returncode": int | None,
                              "status": its last status answer (dict) | None, "log_tail": [str, ...]}},
         "ready": [name, ...], "run_dir": str}
    """

    def __init__(self, details: dict[str, Any]) -> None:
        super().__init__(format_startup_failure(details))
        self.details = details


def format_startup_failure(details: dict[str, Any], lines: int = 3) -> str:
    """A human account of a StartupError's details: each process not ready, its state, its last log lines."""
    out = [f"{details['error']}; logs in {details['run_dir']}"]
    for name, p in details["not_ready"].items():
        state = "running" if p["running"] else f"exited with {p['returncode']}"
        st = p["status"]
        if st is None:
            said = "no status answer"
        else:
            shown = ("cycles", "plans_received", "mode")
            said = "status " + " ".join(f"{k}={st[k]}" for k in shown if k in st)
        out.append(f"  {name}: {state}, {said}")
        out += [f"    | {line}" for line in p["log_tail"][-lines:]]
    out.append(f"  ready: {', '.join(details['ready']) or 'none'}")
    return "\n".join(out)


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def resolve_model(model: str) -> str:
    if model != "auto":
        return model
    return str(SHIPPED_MODEL) if SHIPPED_MODEL.exists() else ""


def _fleet_supports_record() -> bool:
    try:
        out = subprocess.run(
            [sys.executable, "-m", "fleet.cli", "run", "--help"], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return "--record" in out.stdout


@dataclass(frozen=True, slots=True)
class ReportChange:
    """A report whose mode or faults differ from the robot's previous one."""

    arrival: float  # monotonic
    stamp: float  # the robot's UNIX stamp
    robot_id: str
    mode: RobotMode
    faults: tuple[str, ...]


RECENT = 100  # reports kept per robot by the wiretap (10 s at 10 Hz)


def _target_status(report: RobotReport) -> TargetStatus:
    return TargetStatus.NONE if report.target is None else report.target.status


class Wiretap:
    """The harness's own view of the fleet over zenoh: the latest report of each robot, every change of a
    robot's mode or faults, every change of the target status in its reports, every stop on stale data, and
    every plan, with arrival times."""

    def __init__(self, session) -> None:
        self._lock = threading.Lock()
        self.recent: dict[str, deque[RobotReport]] = {}  # per robot: its last RECENT reports, oldest first
        self.changes: list[ReportChange] = []
        self.plans: list[tuple[float, FormationPlan]] = []  # (monotonic arrival, plan)
        self.path_m: dict[str, float] = {}  # per robot: length of the path its reported poses trace
        self.target_changes: list[tuple[float, str, TargetStatus]] = []  # (arrival, robot id, new status)
        self.stale_stops: list[tuple[float, str, str]] = []  # (arrival, robot id, reason "stale:...")
        self._subs = [
            TypedSubscriber(session, keys.all_reports(FLEET), RobotReport, self._on_report),
            TypedSubscriber(session, keys.plan(FLEET), FormationPlan, self._on_plan),
        ]

    def _on_report(self, _key: str, report: RobotReport) -> None:
        now = time.monotonic()
        with self._lock:
            recent = self.recent.setdefault(report.robot_id, deque(maxlen=RECENT))
            last = recent[-1] if recent else None
            if last is not None:
                step = math.hypot(report.pose.x - last.pose.x, report.pose.y - last.pose.y)
                self.path_m[report.robot_id] = self.path_m.get(report.robot_id, 0.0) + step
            if last is None or (last.mode, last.faults) != (report.mode, report.faults):
                self.changes.append(
                    ReportChange(now, report.stamp, report.robot_id, report.mode, tuple(report.faults))
                )
            status = _target_status(report)
            if last is None or _target_status(last) is not status:
                self.target_changes.append((now, report.robot_id, status))
            if report.safety_reason.startswith("stale:"):
                self.stale_stops.append((now, report.robot_id, report.safety_reason))
            recent.append(report)

    def _on_plan(self, _key: str, plan: FormationPlan) -> None:
        with self._lock:
            self.plans.append((time.monotonic(), plan))

    def latest_plan(self) -> FormationPlan | None:
        with self._lock:
            return self.plans[-1][1] if self.plans else None

    def plans_since(self, t: float) -> list[tuple[float, FormationPlan]]:
        with self._lock:
            return [(a, p) for a, p in self.plans if a >= t]

    def first_plan(self, t: float, test) -> tuple[float, FormationPlan] | None:
        """The first plan arriving at or after monotonic t for which test(plan) holds."""
        return next(((a, p) for a, p in self.plans_since(t) if test(p)), None)

    def last_plan_stamp_before(self, t: float) -> float | None:
        with self._lock:
            stamps = [p.stamp for a, p in self.plans if a < t]
        return stamps[-1] if stamps else None

    def first_mode(self, robot_id: str, t: float, mode: RobotMode) -> tuple[float, float] | None:
        """(arrival, stamp) of the robot's first change into `mode` arriving at or after monotonic t."""
        with self._lock:
            return next(
                (
                    (c.arrival, c.stamp)
                    for c in self.changes
                    if c.robot_id == robot_id and c.arrival >= t and c.mode is mode
                ),
                None,
            )

    def first_target_status(self, robot_id: str, t: float, status: TargetStatus) -> float | None:
        """Arrival of the robot's first report at or after monotonic t whose target status changed to
        `status`."""
        with self._lock:
            return next(
                (a for a, rid, s in self.target_changes if rid == robot_id and a >= t and s is status), None
            )

    def stale_stops_between(self, t0: float, t1: float) -> list[tuple[float, str, str]]:
        with self._lock:
            return [x for x in self.stale_stops if t0 <= x[0] < t1]

    def modes_between(self, robot_id: str, t0: float, t1: float) -> list[RobotMode]:
        """The robot's modes from monotonic t0 to t1: the one it was in at t0, then each change."""
        with self._lock:
            mine = [c for c in self.changes if c.robot_id == robot_id and c.arrival < t1]
        before = [c.mode for c in mine if c.arrival < t0][-1:]
        return before + [c.mode for c in mine if c.arrival >= t0]

    def faults_seen(self, robot_id: str, t0: float, t1: float) -> list[str]:
        """Every fault name the robot reported between monotonic t0 and t1."""
        with self._lock:
            seen = [c.faults for c in self.changes if c.robot_id == robot_id and t0 <= c.arrival < t1]
        return sorted({name for faults in seen for name in faults})

    def report(self, robot_id: str) -> RobotReport | None:
        with self._lock:
            recent = self.recent.get(robot_id)
            return recent[-1] if recent else None

    def recent_reports(self, robot_id: str) -> list[RobotReport]:
        """The robot's last RECENT reports, oldest first."""
        with self._lock:
            return list(self.recent.get(robot_id, ()))

    def close(self) -> None:
        for sub in self._subs:
            sub.close()


def _warm_up(scenario: Scenario, robots: int) -> None:
    """Numba compiles the world's kernels on first use, seconds each while its cache is cold (a fresh
    checkout's first run): do it on a throwaway world of the same scene before any process starts its
    clock, so the harness never stalls the emulated devices."""
    world = World(scenario, seed=0, n_robots=robots)
    world.step(np.zeros((robots, 2)))
    world.scan_ranges()
    world.scan_ranges_target_behind_wall()


class SilRun:
    def __init__(self, cfg: SilConfig) -> None:
        self.cfg = cfg
        sc = load_scenario(cfg.scenario)
        self.scenario: Scenario = replace(sc, dt=1.0 / cfg.world_hz)
        joins = [f.robot for f in cfg.faults if f.kind == "robot-join"]
        n = (cfg.robots if cfg.robots is not None else len(sc.robots)) + len(joins)
        self.world = World(self.scenario, seed=cfg.seed, n_robots=n)
        _warm_up(self.scenario, n)
        self.ids = [f"r{i}" for i in range(self.world.n_robots)]
        # Robots that join mid-run stand powered off in the world (last in the list) until their join.
        self.dormant = set(self.ids[len(self.ids) - len(joins):]) if joins else set()
        if sorted(joins) != sorted(self.dormant):
            raise ConfigError(f"robot-join faults must name the last robots: {sorted(self.dormant)}")
        unknown = {f.robot for f in cfg.faults if f.robot} - set(self.ids)
        if unknown:
            raise ConfigError(f"faults name unknown robots {sorted(unknown)}; robots are {self.ids}")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.run_dir = Path(cfg.out).resolve() / f"{self.scenario.name}-{stamp}-s{cfg.seed}-{os.getpid()}"
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.model = resolve_model(cfg.model)
        self.supervisor = Supervisor(self.run_dir)
        self.rigs: list[RobotRig] = []
        self.runner: WorldRunner | None = None
        self.session = None
        self.tap: Wiretap | None = None
        self.coordinator_endpoint = endpoint()
        self.robot_endpoints = {rid: endpoint() for rid in self.ids}
        self.proxies: dict[str, LinkProxy] = {}  # robot id -> its link to the coordinator
        self.no_gossip = self.run_dir / "no-gossip.json5"
        self.no_gossip.write_text(NO_GOSSIP)
        self.fault_clock = FaultClock(self, list(cfg.faults))
        self.killed: dict[str, float] = {}  # robot id -> monotonic time it was killed
        self.joined: dict[str, float] = {}  # robot id -> monotonic time it was started
        goal = cfg.robot_overrides.get("goal", {})
        self.plan_timeout = float(goal.get("plan_timeout", OnboardConfig().goal.plan_timeout))
        self.mcap: Path | None = None
        self.started_at: float | None = None  # monotonic time the measured run began
        self.final_status: dict[str, dict | None] = {}
        self.gc = HarnessGc()
        self.cpu = CpuMeter()  # every process's CPU over the measured run ("world": this process)

    # -- setup -------------------------------------------------------------------------------------------
    def __enter__(self) -> SilRun:
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def start(self) -> None:
        self.gc.start()
        self._start_devices()
        host, port = self.coordinator_endpoint.removeprefix("tcp/").rsplit(":", 1)
        for rid in {f.robot for f in self.cfg.faults if f.kind == "link-cut"}:
            self.proxies[rid] = LinkProxy((host, int(port)), name=rid).start()
        self.session = open_session(
            ZenohSettings(
                connect=(self.coordinator_endpoint, *self.robot_endpoints.values()),
                config_file=str(self.no_gossip),
                insecure=True,
            )
        )
        self.tap = Wiretap(self.session)
        if self.cfg.coordinator:
            self.start_coordinator()
        for i, rid in enumerate(self.ids):
            if rid not in self.dormant:
                self.start_robot(i, rid)
        self.wait_ready(self.cfg.startup_timeout)

    def _start_devices(self) -> None:
        spec = self.world.robot_spec
        lidar = spec.lidar
        for rid in self.ids:
            link_dir = self.run_dir / "devices" / rid
            link_dir.mkdir(parents=True, exist_ok=True)
            scale = 1.0 + self.cfg.wheel_bias.get(rid, 0.0)
            wheels = WheelGeometry(spec.wheel_radius, spec.track_width, radius_scale=scale)
            rig = RobotRig(
                ScanSource(lidar.angle_min, lidar.angle_increment, lidar.beams), wheels, str(link_dir)
            )
            self.rigs.append(rig)
        self.runner = WorldRunner(self.world, self.rigs)  # publishes the first sensor readings
        for rid, rig in zip(self.ids, self.rigs, strict=True):
            if rid not in self.dormant:
                rig.start()

    def robot_config(self, i: int, rid: str) -> dict[str, Any]:
        spec = self.world.robot_spec
        m = spec.lidar.mount
        rig = self.rigs[i]
        core = {
            "robot_id": rid,
            "anchor": [float(x) for x in self.world.robot_poses[i]],
            "target_hint": [float(x) for x in self.world.target_pose[:2]],
            "lidar_mount": [m.x, m.y, m.theta],
            "model_path": self.model,
            "odometry": {"wheel_radius": spec.wheel_radius, "track_width": spec.track_width},
            # the robots are set up for the target they follow, as they are told where it starts
            "tracker": {"target_radius": self.scenario.target.radius},
            **self.cfg.robot_overrides,
        }
        return {
            "fleet": FLEET,
            "core": core,
            "lidar": {"model": "ld06", "port": rig.lidar.path, "beams": spec.lidar.beams},
            "motors": {
                "interface": "slcan",
                "channel": rig.can.path,
                "left_node_id": rig.wheels.left_node,
                "right_node_id": rig.wheels.right_node,
                "left_sign": rig.wheels.left_sign,
                "right_sign": rig.wheels.right_sign,
            },
            "zenoh": self._robot_zenoh(rid),
            "ros2": {"enabled": self.cfg.ros2},
        }

    def _robot_zenoh(self, rid: str) -> dict[str, Any]:
        listen = [self.robot_endpoints[rid]]
        if rid in self.proxies:
            via = self.proxies[rid].endpoint
            return {"listen": listen, "connect": [via], "config_file": str(self.no_gossip), "insecure": True}
        return {"listen": listen, "connect": [self.coordinator_endpoint], "insecure": True}

    def start_robot(self, i: int, rid: str) -> None:
        path = self.run_dir / f"{rid}.toml"
        path.write_text(
            f"# follow-sim run: robot {rid}, spawn pose = anchor\n" + dumps(self.robot_config(i, rid))
        )
        argv = [sys.executable, "-m", "onboard.cli", "run", "--config", str(path)]
        child = self.supervisor.spawn(rid, argv)
        self.joined[rid] = time.monotonic()
        if self.started_at is not None:  # joining mid-run: measured from its start
            self.cpu.start({rid: child.proc.pid})

    def join_robot(self, rid: str) -> None:
        """Power up a dormant robot: its devices, then its process (it joins the fleet by itself)."""
        i = self.ids.index(rid)
        self.rigs[i].start()
        self.dormant.discard(rid)
        self.start_robot(i, rid)

    def kill_robot(self, rid: str) -> None:
        """SIGKILL the robot's process, as a power loss (its motor controllers' watchdog stops the wheels)."""
        self.killed[rid] = time.monotonic()
        self.supervisor.kill(rid)

    def alive_ids(self, t: float) -> list[str]:
        """The robots whose process ran at monotonic time t."""
        return [
            rid
            for rid in self.ids
            if self.joined.get(rid, math.inf) <= t and self.killed.get(rid, math.inf) > t
        ]

    def operator(self, command: str, *args: str) -> str:
        """Run `follow-fleet COMMAND` against this fleet, as an operator would; its last output line."""
        argv = [sys.executable, "-m", "fleet.cli", command, *args, "--connect", self.coordinator_endpoint,
                "--fleet", FLEET]
        try:
            out = subprocess.run(argv, capture_output=True, text=True, timeout=30)
        except subprocess.TimeoutExpired:
            return f"follow-fleet {command}: timed out"
        lines = (out.stdout + out.stderr).strip().splitlines()
        return f"rc={out.returncode} " + (lines[-1] if lines else "")

    def start_coordinator(self) -> None:
        path = self.run_dir / "fleet.toml"
        path.write_text(
            "# follow-sim run: the coordinator\n"
            + dumps(
                {
                    "fleet": FLEET,
                    "plan_rate": self.cfg.plan_rate,
                    "core": {"mode": self.cfg.fleet_mode},
                    "zenoh": {"listen": [self.coordinator_endpoint], "insecure": True},
                    "ros2": {"enabled": self.cfg.ros2},
                }
            )
        )
        argv = [sys.executable, "-m", "fleet.cli", "run", "--config", str(path)]
        if self.cfg.record_mcap and _fleet_supports_record():
            self.mcap = self.run_dir / "coordinator.mcap"
            argv += ["--record", str(self.mcap)]
        self.supervisor.spawn("coordinator", argv)

    def status(self, rid: str, timeout: float = 1.0) -> dict | None:
        try:
            return query_json(self.session, keys.robot_status(FLEET, rid), timeout=timeout)
        except QueryError:
            return None

    def coordinator_status(self, timeout: float = 1.0) -> dict | None:
        try:
            return query_json(self.session, keys.coordinator_status(FLEET), timeout=timeout)
        except QueryError:
            return None

    def wait_ready(self, timeout: float) -> None:
        """Until every robot has received a plan (with a coordinator) or reports (without one). Raises
        StartupError when a process exits first or `timeout` s pass."""
        deadline = time.monotonic() + timeout
        waiting = set(self.ids) - self.dormant
        statuses: dict[str, dict | None] = {}  # per robot: its last status answer
        coordinator: dict | None = None  # the coordinator's first status answer
        while waiting and time.monotonic() < deadline:
            self._raise_if_exited(waiting, statuses, coordinator)
            if self.cfg.coordinator and coordinator is None:
                coordinator = self.coordinator_status(timeout=0.5)
            for rid in sorted(waiting):
                st = self.status(rid, timeout=0.5)
                if st is not None:
                    statuses[rid] = st
                if st and st.get("cycles", 0) > 0 and (not self.cfg.coordinator or st.get("plans_received")):
                    waiting.discard(rid)
            time.sleep(0.1)
        if waiting:
            self._raise_if_exited(waiting, statuses, coordinator)
            raise self._startup_error(f"not ready within {timeout:g} s", waiting, statuses, coordinator)
        log.info("sil event=ready robots=%s", ",".join(self.ids))

    def _raise_if_exited(self, waiting: set[str], statuses: dict[str, dict | None],
                         coordinator: dict | None) -> None:
        for name, child in self.supervisor.children.items():
            if not child.alive:
                error = f"{name} exited with {child.proc.returncode} during startup"
                raise self._startup_error(error, waiting, statuses, coordinator, exited=name)

    def _startup_error(self, error: str, waiting: set[str], statuses: dict[str, dict | None],
                       coordinator: dict | None, exited: str | None = None) -> StartupError:
        """Which processes are not ready (the robots still `waiting`, the one that `exited`, the coordinator
        if it never answered its status query) and why, read before any of them is stopped."""
        if self.cfg.coordinator and coordinator is None:
            coordinator = self.coordinator_status(timeout=0.5)
        late_coordinator = self.cfg.coordinator and (coordinator is None or exited == "coordinator")
        started = [rid for rid in self.ids if rid not in self.dormant]
        late = [rid for rid in started if rid in waiting or rid == exited]
        ready = [rid for rid in started if rid not in late]
        last = {rid: statuses.get(rid) for rid in late}
        if late_coordinator:
            last = {"coordinator": coordinator} | last
        elif self.cfg.coordinator:
            ready.insert(0, "coordinator")
        not_ready = {}
        for name, status in last.items():
            state = self.supervisor.state(name, LOG_TAIL)
            not_ready[name] = {
                "running": state["running"],
                "returncode": state["returncode"],
                "status": status,
                "log_tail": state["log_tail"],
            }
        log.error("sil event=startup_failed error=%s not_ready=%s", error, ",".join(not_ready))
        details = {"error": error, "not_ready": not_ready, "ready": ready, "run_dir": str(self.run_dir)}
        return StartupError(details)

    # -- the run -----------------------------------------------------------------------------------------
    def begin(self) -> None:
        """Start the world clock and the recording."""
        assert self.runner is not None
        self.started_at = time.monotonic()
        self.cpu.start(
            {"world": os.getpid()}
            | {name: c.proc.pid for name, c in self.supervisor.children.items() if c.alive}
        )
        self.runner.start_recording()
        self.runner.start()
        self.fault_clock.start()

    def run_for(self, duration: float, progress=None) -> None:
        """Let the world run `duration` s of wall (and world) time; `progress(text)` about once a second."""
        if self.started_at is None:
            self.begin()
        end = time.monotonic() + duration
        while time.monotonic() < end:
            time.sleep(min(1.0, max(0.0, end - time.monotonic())))
            self.gc.tick()
            for name, child in self.supervisor.children.items():
                if not child.alive and child.returncode is None and name not in self.killed:
                    log.error(
                        "sil event=process_died name=%s code=%s\n%s",
                        name,
                        child.proc.returncode,
                        self.supervisor.tail(name),
                    )
                    child.returncode = child.proc.returncode
            if progress is not None:
                progress(self.progress_line())

    def run_watched(self, duration: float, progress=None) -> list[dict[str, Any]]:
        """`run_for`, with the operator re-designating the target whenever no robot has tracked it for
        `cfg.redesignate_after` s. Returns the re-designations: run time, where, and what the command said."""
        if self.cfg.redesignate_after is None:
            self.run_for(duration, progress)
            return []
        done: list[dict[str, Any]] = []
        end = time.monotonic() + duration
        last_tracked = time.monotonic()
        while (left := end - time.monotonic()) > 0:
            self.run_for(min(1.0, left), progress)
            now = time.monotonic()
            statuses = [self.tap.report(rid) for rid in self.alive_ids(now)]
            if any(r is not None and _target_status(r) is TargetStatus.TRACKING for r in statuses):
                last_tracked = now
            elif now - last_tracked > self.cfg.redesignate_after:
                with self.runner.lock:
                    x, y = (float(v) for v in self.world.target_pose[:2])
                said = self.operator("target", "--at", f"{x:.3f}", f"{y:.3f}")
                done.append({"t_s": round(now - self.started_at, 1), "at": [round(x, 2), round(y, 2)],
                             "said": said})
                log.warning("sil event=redesignate t=%.1f x=%.2f y=%.2f said=%s", now - self.started_at, x, y,
                            said)
                last_tracked = now
        return done

    def progress_line(self) -> str:
        w = self.world
        with self.runner.lock:
            t = w.time
            poses = w.robot_poses
            target = w.target_pose[:2].copy()
        parts = [f"t={t:5.1f}s"]
        for i, rid in enumerate(self.ids):
            rep = self.tap.report(rid)
            mode = rep.mode.name if rep is not None else "-"
            d = float(np.hypot(*(poses[i, :2] - target)))
            parts.append(f"{rid}:{mode}@{d:.1f}m")
        parts.append(f"contact_steps={self.runner.contact_steps} late_steps={self.runner.late_steps}")
        return " ".join(parts)

    def finish(self) -> dict[str, Any]:
        """Stop the world, read the robots' final statuses, stop every process, compute the metrics."""
        assert self.runner is not None
        self.fault_clock.stop()
        self.runner.stop()
        rec = self.runner.recorder.record()
        odometry = self.odometry_error(rec.robots)
        self.final_status = {rid: self.status(rid) for rid in self.ids if rid not in self.dormant}
        cpu_cores = self.cpu.cores()
        motors = self.motor_figures()
        processes = self.stop_processes()
        sc = self.scenario
        m = episode_metrics(
            rec,
            self.world.static_map,
            self.world.robot_spec,
            "follow",
            sc.success.catch_distance,
            sc.success.max_lost_time,
        )
        from sim_hil.plot import plot_episode

        png = plot_episode(
            self.run_dir / "trajectories.png",
            self.world.static_map,
            rec,
            f"follow-sim run {sc.name}, {len(self.ids)} robots, seed {self.cfg.seed}: following "
            f"score {m['following_score']:.1f} %",
            self.world.robot_spec.radius,
            self.world.target_radius,
            sc.bounds,
        )
        plan_received = {rid: bool(st and st.get("plans_received")) for rid, st in self.final_status.items()}
        return {
            "following_score": m["following_score"],
            "avg_obstacle_distance_m": m["average_distance"],
            "collisions": m["collisions"]["total"],
            "collision_kinds": m["collisions"],
            "contacts": [
                {
                    "t": round(c.t, 2),
                    "robot": self.ids[c.robot],
                    "kind": c.kind,
                    "v": round(c.v, 3),
                    "robot_closing": round(c.robot_closing, 3),
                    "pedestrian_closing": round(c.other_closing, 3),
                }
                for c in self.runner.contacts
            ],
            "success": m["success"],
            "plan_received": plan_received,
            "plans_received": {
                rid: (st or {}).get("plans_received", 0) for rid, st in self.final_status.items()
            },
            "following_score_per_robot": m["following_score_per_robot"],
            "average_distance_per_robot": m["average_distance_per_robot"],
            "processes": processes,
            "cpu_cores": cpu_cores,
            **motors,
            "clean_exit": all(
                p["returncode"] == 0 and not p["killed"]
                for name, p in processes.items()
                if name not in self.killed
            ),
            "faults": fault_figures(self, self.fault_clock.applied),
            "target_hidden_longest_s": round(self.runner.longest_unseen(), 2),
            "odometry": odometry,
            "net_displacement_m": {
                rid: round(float(np.hypot(*(rec.robots[-1, i, :2] - rec.robots[0, i, :2]))), 3)
                for i, rid in enumerate(self.ids)
            },
            "wheel_bias": dict(self.cfg.wheel_bias),
            "duration_s": float(rec.times[-1] - rec.times[0]) if len(rec.times) > 1 else 0.0,
            "world_steps": self.runner.steps,
            "late_steps": self.runner.late_steps,
            "max_lateness_s": round(self.runner.max_lateness, 4),
            "harness_stalls": self.harness_stalls(),
            "scenario": sc.name,
            "robots": len(self.ids),
            "seed": self.cfg.seed,
            "planner": "policy" if self.model else "dwa",
            "run_dir": str(self.run_dir),
            "plot": str(png),
            "mcap": str(self.mcap) if self.mcap is not None and self.mcap.exists() else None,
        }

    def motor_figures(self) -> dict[str, dict[str, Any]]:
        """Per robot: the longest an armed axis of its emulated ODrive pair went without a Set_Input_Vel,
        every motor fault its reports named (lidar faults left out), and the watchdog trips it recovered from
        by itself."""
        started = [rid for rid in self.ids if rid not in self.dormant]
        reports = {rid: self.tap.report(rid) for rid in started}
        return {
            "command_gap_max_s": {
                rid: round(self.rigs[self.ids.index(rid)].pair.max_command_gap, 3) for rid in started
            },
            "motor_faults": {
                rid: [f for f in self.tap.faults_seen(rid, -math.inf, math.inf) if not f.startswith("lidar:")]
                for rid in started
            },
            "rearms": {rid: reports[rid].rearms if reports[rid] is not None else 0 for rid in started},
        }

    def harness_stalls(self) -> dict[str, Any]:
        """This process's garbage collector (objects frozen at the start, longest pause), and per robot the
        longest its lidar and CAN emulator threads woke after they meant to (about 0 when not starved; an
        ODrive sends a heartbeat every 100 ms and the robot declares it lost after 250 ms)."""
        return {
            "gc_frozen_objects": self.gc.frozen,
            "gc_longest_pause_s": round(self.gc.longest_s, 4),
            "gc_longest_full_s": round(self.gc.longest_full_s, 4),
            "emulator_max_gap_s": {
                rid: {"lidar": round(r.lidar.max_tick_gap, 4), "can": round(r.can.max_tick_gap, 4)}
                for rid, r in zip(self.ids, self.rigs, strict=True)
            },
        }

    def rss(self) -> dict[str, int | None]:
        """Resident memory (kB) of every child process and of this harness."""
        out = {name: rss_kb(c.proc.pid) if c.alive else None for name, c in self.supervisor.children.items()}
        out["harness"] = rss_kb(os.getpid())
        return out

    def odometry_error(self, trajectory: np.ndarray) -> dict[str, dict[str, float | None]]:
        """Per robot with a report: `error_m`, the distance between the pose it last reported (fleet frame,
        from its odometry) and its true pose now (at most one cycle's motion apart), and `scale`, the length
        of the path its reports trace over the length of its true path (`trajectory` (T, R, 3)): a wheel
        radius error shows there alone, as 1 / (true radius / nominal); slip and noise average out."""
        poses = self.world.robot_poses
        true_len = np.hypot(*np.diff(trajectory[:, :, :2], axis=0).transpose(2, 0, 1)).sum(axis=0)
        out = {}
        for i, rid in enumerate(self.ids):
            rep = self.tap.report(rid)
            if rep is None:
                continue
            said = self.tap.path_m.get(rid, 0.0)
            out[rid] = {
                "error_m": round(float(np.hypot(rep.pose.x - poses[i, 0], rep.pose.y - poses[i, 1])), 3),
                "scale": round(said / float(true_len[i]), 3) if true_len[i] > 0.5 else None,
            }
        return out

    def stop_processes(self) -> dict[str, dict[str, Any]]:
        out = {}
        for name in list(self.supervisor.children):
            c = self.supervisor.stop(name)
            out[name] = {
                "returncode": c.returncode,
                "stop_s": None if c.stop_s is None else round(c.stop_s, 3),
                "killed": c.killed,
            }
        return out

    def close(self) -> None:
        """Everything down, whatever happened: processes, zenoh, world, devices. Safe to call twice."""
        self.fault_clock.stop()
        self.supervisor.close()
        for proxy in self.proxies.values():
            proxy.close()
        self.proxies = {}
        if self.tap is not None:
            self.tap.close()
            self.tap = None
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.runner is not None:
            self.runner.stop()
        for rig in self.rigs:
            rig.stop()
        self.rigs = []
        self.gc.stop()


def run_sil(cfg: SilConfig, duration: float, progress=None) -> dict[str, Any]:
    """The `follow-sim run` command: start, run `duration` s, finish; SIGTERM/SIGINT stop it cleanly."""

    def on_signal(signum: int, _frame: object) -> None:
        raise SystemExit(128 + signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        with SilRun(cfg) as sil:
            if progress is not None:
                progress(f"ready: {len(sil.ids)} robots, run folder {sil.run_dir}")
            if cfg.soak_warmup is None:
                sil.run_for(duration, progress)
                return sil.finish()
            warmup = min(cfg.soak_warmup, duration)
            redesignated = sil.run_watched(warmup, progress)
            warm = sil.rss()
            redesignated += sil.run_watched(duration - warmup, progress)
            end = sil.rss()
            result = sil.finish()
            growth = memory_growth(warm, end)
            result["soak"] = {
                "warmup_s": warmup,
                "memory": growth,
                "max_growth_pct_processes": max(
                    (
                        g["growth_pct"]
                        for n, g in growth.items()
                        if n != "harness" and g["growth_pct"] is not None
                    ),
                    default=None,
                ),
                "tracebacks": tracebacks(sil.run_dir),
                "redesignations": redesignated,
            }
            return result
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def format_result(result: dict[str, Any]) -> str:
    """A short human summary for stderr (the JSON line is for machines)."""
    return (
        f"following score {result['following_score']:.1f} %, average obstacle distance "
        f"{result['avg_obstacle_distance_m']:.2f} m, collisions {result['collisions']}, plans "
        f"{result['plans_received']}, clean exit {result['clean_exit']}, late world steps "
        f"{result['late_steps']}/{result['world_steps']}, CPU cores {result['cpu_cores']}, longest command "
        f"gap {result['command_gap_max_s']} s, motor faults {result['motor_faults']}, re-arms "
        f"{result['rearms']}"
        + "".join(f"\n  {row}" for row in result["faults"])
    )
