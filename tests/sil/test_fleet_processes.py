"""The fleet's processes end to end: two `follow-onboard run` processes on emulated devices and one
`follow-fleet run`, on zenoh over 127.0.0.1. The plan reaches both robots and they drive towards their goals;
`follow-fleet status` lists both; `estop` zeroes both robots' wheel commands on the emulated CAN bus
and holds them at zero until
`release`; a robot that dies (SIGKILL, as a power loss) leaves the plan within the coordinator's lease.

The figures (e-stop latency on the bus, time to leave the plan) are printed; run with -s to see them.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from msgs import keys
from msgs.messages import CommandKind, FleetCommand
from msgs.zenoh_session import TypedPublisher
from sim_hil.sil.estop_bench import zero_after
from sim_hil.sil.run import FLEET, SilConfig, SilRun

ESTOP_BOUND = 0.1  # s: wheel commands at zero on the bus within 100 ms of the e-stop
LEASE = 2.0  # s: fleet.toml robot_lease (the coordinator's default): 2 s or less


def wheel_commands(sil: SilRun, i: int, since: float) -> list:
    return sil.rigs[i].pair.commands_since(since)


def heading_to_goal(sil: SilRun, seconds: float) -> dict[str, tuple[float, float]]:
    """Per robot: (mean cos of the angle between its heading and its goal, distance driven) while it moves."""
    cos = {rid: [] for rid in sil.ids}
    start = sil.world.robot_poses
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        plan = sil.tap.latest_plan()
        with sil.runner.lock:
            poses, vel = sil.world.robot_poses, sil.world.robot_velocities
        for i, rid in enumerate(sil.ids):
            goal = None if plan is None else plan.goal_for(rid)
            if goal is None or vel[i, 0] < 0.05:
                continue
            d = np.asarray(goal) - poses[i, :2]
            if np.hypot(*d) > 0.3:
                cos[rid].append(math.cos(math.atan2(d[1], d[0]) - poses[i, 2]))
        time.sleep(0.1)
    with sil.runner.lock:
        moved = np.hypot(*(sil.world.robot_poses[:, :2] - start[:, :2]).T)
    return {
        rid: (float(np.mean(c)) if c else math.nan, float(moved[i])) for i, (rid, c) in enumerate(cos.items())
    }


@pytest.mark.slow
def test_two_robots_and_a_coordinator(tmp_path, fleet_cli):
    cfg = SilConfig(scenario="crowd", robots=2, out=tmp_path, record_mcap=False, model="")
    with SilRun(cfg) as sil:
        # startup waits until both robots hold a plan with their goal in it
        sil.begin()
        toward = heading_to_goal(sil, 4.0)
        print(f"\nheading to goal (mean cos, metres driven): {toward}")
        for rid, (c, moved) in toward.items():
            assert moved > 0.3, f"{rid} hardly moved: {moved:.2f} m"
            assert c > 0.5, f"{rid} does not drive towards its goal: mean cos {c:.2f}"

        status = fleet_cli(sil, "status")
        assert status.returncode == 0, status.stderr
        lines = status.stdout.splitlines()
        for rid in sil.ids:
            assert any(line.split()[:2] == [rid, "yes"] for line in lines), status.stdout

        # estop through the operator CLI: zero on the bus, held until release
        t_cli = time.monotonic()
        out = fleet_cli(sil, "estop")
        assert out.returncode == 0, out.stdout + out.stderr
        time.sleep(1.0)
        t_hold = time.monotonic()
        for i, rid in enumerate(sil.ids):
            assert zero_after(wheel_commands(sil, i, t_cli), t_cli) is not None, f"{rid} not stopped"
        time.sleep(1.0)
        for i, rid in enumerate(sil.ids):
            held = wheel_commands(sil, i, t_hold)
            assert held and all(c.turns_per_s == 0.0 for c in held), (
                f"{rid} moved during the e-stop or sent nothing: {held[:4]}; harness {sil.harness_stalls()}"
            )
        out = fleet_cli(sil, "release")
        assert out.returncode == 0, out.stdout + out.stderr
        time.sleep(2.0)
        for i, rid in enumerate(sil.ids):
            assert any(c.turns_per_s != 0.0 for c in wheel_commands(sil, i, time.monotonic() - 1.5)), (
                f"{rid} did not drive again after release"
            )

        # e-stop latency: from the publish to every axis of both robots at zero on the emulated bus
        with TypedPublisher(sil.session, keys.command(FLEET), urgent=True) as pub:
            deadline = time.monotonic() + 5.0
            while not pub.matched and time.monotonic() < deadline:
                time.sleep(0.01)
            t0 = time.monotonic()
            pub.publish(FleetCommand(time.time(), CommandKind.ESTOP))
            time.sleep(0.5)
            latency = [zero_after(wheel_commands(sil, i, t0), t0) for i in range(len(sil.ids))]
            pub.publish(FleetCommand(time.time(), CommandKind.RELEASE))
        print(f"e-stop to zero wheel commands on the bus: {latency} s")
        assert all(lat is not None and lat <= ESTOP_BOUND for lat in latency), latency

        # a robot dies: it leaves the plan within the lease
        t_kill = time.monotonic()
        sil.supervisor.kill("r1")
        deadline = t_kill + 10.0
        gone_at = None
        while gone_at is None and time.monotonic() < deadline:
            for arrived, plan in sil.tap.plans_since(t_kill):
                if "r1" not in plan.robot_ids and "r0" in plan.robot_ids:
                    gone_at = arrived
                    break
            time.sleep(0.02)
        assert gone_at is not None, "r1 never left the plan"
        print(f"killed robot left the plan after {gone_at - t_kill:.3f} s")
        assert gone_at - t_kill <= LEASE

        print(f"harness stalls: {sil.harness_stalls()}")
        processes = sil.stop_processes()
        assert processes["r0"]["returncode"] == 0 and not processes["r0"]["killed"], processes
        assert processes["coordinator"]["returncode"] == 0, processes
