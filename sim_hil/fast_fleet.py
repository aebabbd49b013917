"""The fast in-process fleet: the robots' and the coordinator's own cores against one simulated world, in
simulated time, with no devices, processes or threads.

Each world step (one lidar revolution, `world.dt`): every robot's `OnboardCore` cycle gets its lidar scan and
wheel state from the world, and the newest plan and fused target it has received; its wheel commands are taken
back to body (v, w) for `World.step`, exactly as the motor controller would drive them. The cycle is
`OnboardCore.step` in two halves (`sense`, `finish`) so that the robots' shared ONNX policy runs once per step
for all of them, as a batch. Every message between
robot and coordinator goes through `msgs.wire.encode`/`decode`, as over zenoh, so this loop keeps to the wire
contract. The coordinator (`FleetCore.step`) plans at `plan_rate_hz` (DESIGN.md: 5-10 Hz) from the newest
report of each robot; its plan reaches the robots at their next cycle (one scan of latency, like the
network's).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from fleet.core import FleetConfig, FleetCore
from msgs.config import param
from msgs.messages import FormationPlan, RobotReport
from msgs.wire import decode, encode
from onboard.core import OnboardConfig, OnboardCore, PendingStep, StepOutput
from onboard.observation import ObservationSpec
from onboard.odometry import OdometryConfig
from onboard.policy import OnnxPolicy
from sim_hil.scenarios import Scenario
from sim_hil.world import World
from sim_hil.world.recording import Recorder
from sim_hil.world.world import StepInfo


@dataclass(frozen=True)
class FastFleetConfig:
    plan_rate_hz: float = param(5.0, "coordinator planning rate (DESIGN.md: 5-10 Hz)", "Hz", lo=0.1, hi=100.0)
    model_path: str = param("", "ONNX policy for every robot; empty: the dynamic-window planner")
    fleet: FleetConfig = param(FleetConfig(), "the coordinator (its mode: potential field or a baseline)")
    onboard: OnboardConfig = param(OnboardConfig(), "template for every robot: id, anchor, target hint, "
                                   "odometry geometry and lidar mount are filled in per robot")
    designate_target: bool = param(True, "each robot starts with the target's start position designated (the "
                                   "operator's pick); off: robots wait for the fleet's estimate")


@dataclass(frozen=True, slots=True, eq=False)
class FleetStep:
    """What one fast-fleet step produced."""

    info: StepInfo  # the world's step result (collisions)
    outputs: list[StepOutput]  # one per robot, in robot order
    plan: FormationPlan | None  # the plan made this step, if the coordinator planned


@dataclass
class WireStats:
    """Messages and bytes that crossed the (in-process) wire, per direction."""

    reports: int = 0
    report_bytes: int = 0
    plans: int = 0
    plan_bytes: int = 0
    plans_delivered: dict[str, int] = field(default_factory=dict)  # robot id -> plans its core was given


def robot_ids(n: int) -> list[str]:
    return [f"r{i}" for i in range(n)]


class FastFleet:
    """One World, one OnboardCore per robot, one FleetCore. `step()` advances everything by one world step."""

    def __init__(self, scenario: Scenario, seed: int = 0, n_robots: int | None = None,
                 cfg: FastFleetConfig | None = None, spec: ObservationSpec | None = None,
                 policy: OnnxPolicy | None = None) -> None:
        self.cfg = cfg or FastFleetConfig()
        self.world = World(scenario, seed=seed, n_robots=n_robots)
        self.spec = spec or ObservationSpec()
        if policy is None and self.cfg.model_path:
            policy = OnnxPolicy(self.cfg.model_path, self.spec)
        self.policy = policy  # one session shared by all robots: each core calls it in turn
        self.ids = robot_ids(self.world.n_robots)
        rs = self.world.robot_spec
        self.odometry = OdometryConfig(wheel_radius=rs.wheel_radius, track_width=rs.track_width)
        template = replace(self.cfg.onboard, odometry=self.odometry,
                           lidar_mount=(rs.lidar.mount.x, rs.lidar.mount.y, rs.lidar.mount.theta))
        hint = tuple(float(x) for x in self.world.target_pose[:2]) if self.cfg.designate_target else ()
        self.robots = [OnboardCore(replace(template, robot_id=rid, anchor=tuple(float(x) for x in pose),
                                           target_hint=hint), self.spec, self.policy)
                       for rid, pose in zip(self.ids, self.world.robot_poses, strict=True)]
        self.fleet = FleetCore(self.cfg.fleet)
        self.stats = WireStats(plans_delivered={rid: 0 for rid in self.ids})
        self._plan_every = max(1, round(1.0 / (self.cfg.plan_rate_hz * self.world.dt)))
        self._reports: dict[str, bytes] = {}  # newest report per robot, as received
        self._plan_wire: bytes | None = None  # the newest plan, in flight to the robots
        self._steps = 0
        # True: a wall between every lidar and the target (World.scan_ranges_target_behind_wall)
        self.hide_target = False

    @property
    def time(self) -> float:
        return self.world.time

    def _body_command(self, out: StepOutput) -> tuple[float, float]:
        """The motor controllers drive the wheel speeds; the world takes the body (v, w) they make."""
        o = self.odometry
        left, right = o.left_sign * out.left, o.right_sign * out.right
        return 0.5 * o.wheel_radius * (left + right), o.wheel_radius * (right - left) / o.track_width

    def _plan_commands(self, pending: list[PendingStep]) -> list[tuple[float, float]]:
        """Every robot's planner (v, w): the shared policy runs once over all robots that have an observation
        (the same numbers as one run per robot; three robots' batch took 0.26 ms here, three runs 0.42 ms)."""
        commands = [p.command for p in pending]
        need = [i for i, p in enumerate(pending) if p.observation is not None]
        if need:
            actions = self.policy.act_many([pending[i].observation for i in need])
            for i, action in zip(need, actions, strict=True):
                commands[i] = action
        return commands

    def step(self) -> FleetStep:
        w = self.world
        now = w.time
        plan = decode(self._plan_wire, FormationPlan) if self._plan_wire is not None else None
        self._plan_wire = None
        target = plan.target if plan is not None else None
        ranges = w.scan_ranges_target_behind_wall() if self.hide_target else None
        # every robot's sensors at once: the world's scans and wheels are one batch per step
        pending = [core.sense(scan, wheels, plan, target, now)
                   for core, scan, wheels in zip(self.robots, w.scans(ranges), w.wheel_states(), strict=True)]
        commands = self._plan_commands(pending)
        outputs = []
        for core, p, command in zip(self.robots, pending, commands, strict=True):
            out = core.finish(p, command)
            core.correct_heading()  # after the command, as the daemon does
            if plan is not None and plan.goal_for(core.cfg.robot_id) is not None:
                self.stats.plans_delivered[core.cfg.robot_id] += 1
            payload = encode(out.report)
            self.stats.reports += 1
            self.stats.report_bytes += len(payload)
            self._reports[core.cfg.robot_id] = payload
            outputs.append(out)
        made = None
        if self._steps % self._plan_every == 0:
            reports = [decode(p, RobotReport) for p in self._reports.values()]
            made = self.fleet.step(reports, now)
            if made is not None:
                self._plan_wire = encode(made)
                self.stats.plans += 1
                self.stats.plan_bytes += len(self._plan_wire)
        self._steps += 1
        info = w.step(np.array([self._body_command(o) for o in outputs]))
        return FleetStep(info, outputs, made)

    def run(self, duration: float, recorder: Recorder | None = None, progress=None) -> list[FleetStep]:
        """Step for `duration` simulated seconds; record every step into `recorder` if given. `progress`:
        optional callable(steps) for a progress bar."""
        steps = int(round(duration / self.world.dt))
        out = []
        for _ in range(steps):
            s = self.step()
            if recorder is not None:
                recorder.add(self.world, s.info)
            if progress is not None:
                progress(1)
            out.append(s)
        return out
