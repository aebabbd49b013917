"""docs/faults.md's faults in the process-level SIL: each one injected into a running fleet (real processes,
emulated devices), judged by what the emulated bus and the fleet's own messages show. Each test prints its
figures (run with -s); docs/faults.md lists them.

Wheel "zero" is what the emulated ODrive axes drive toward: a Set_Input_Vel of 0 or an axis out of closed loop
(idled by the driver or by the firmware's own watchdog).
"""

from __future__ import annotations

import json
import time

import pytest

from msgs.messages import RobotMode, TargetStatus
from sim_hil.sil.faults import parse_fault
from sim_hil.sil.run import SilConfig, SilRun

SCAN_PERIOD = 0.1  # s: the LD06 at 10 Hz
LIDAR_STOP_BOUND = 3 * SCAN_PERIOD  # wheels at zero within 3 scan periods of a lidar fault
FALLBACK_BOUND = 0.5  # s after the plan goes stale, the robot on its local fallback
LEASE = 2.0  # s: the coordinator's robot_lease
PLAN_TIMEOUT = 1.0  # s: the robots' goal.plan_timeout
MIN_TEAM_SCORE = 80.0  # percent: the bar for the SIL fleet's following score (tests/sil/test_crowd_run.py)
UNTIL_DEADLINE = 20.0  # s: how long a run may go on waiting for the event it is judged by
OCCLUSION = 5.0  # s: the target behind a wall
# Re-acquiring takes one scan (0.1 s) to see the target near the search plan's estimate, the robot's report
# (10 Hz) and the coordinator's next plan (5 Hz): 0.4 s; 2 s leaves a loaded CI machine's late cycles and a
# robot a few cycles to turn its lidar's view back onto the target.
REACQUIRE_BOUND = 2.0
SETTLE_S = 1.0  # s of tracking after the re-acquisition before the end error is judged


def run_with_faults(tmp_path, robots: int, duration: float, faults: list[str], until=None, **kw) -> dict:
    """Run `duration` s; then, if `until(sil)` is given, on until it holds or UNTIL_DEADLINE more seconds pass
    (a loaded CI machine starts a process seconds later: wait on the event, not on a fixed sleep)."""
    cfg = SilConfig(
        robots=robots,
        out=tmp_path,
        record_mcap=False,
        faults=tuple(parse_fault(f) for f in faults),
        **kw,
    )
    with SilRun(cfg) as sil:
        sil.run_for(duration)
        deadline = time.monotonic() + UNTIL_DEADLINE
        while until is not None and not until(sil) and time.monotonic() < deadline:
            sil.run_for(0.5)
        result = sil.finish()
    shown = ("faults", "processes", "motor_faults", "rearms", "harness_stalls")
    print("\n" + json.dumps({k: result.get(k) for k in shown}, indent=1))
    return result


def by_kind(result: dict) -> dict[str, dict]:
    return {row["kind"]: row for row in result["faults"]}


@pytest.mark.long
def test_lidar_unplugged_stalled_or_spewing_garbage_stops_the_wheels_and_recovers(tmp_path):
    result = run_with_faults(
        tmp_path, 3, 7.0, ["lidar-unplug@3:r0:1.5", "lidar-stall@3:r1:1.5", "lidar-garbage@3:r2:1.5"]
    )
    for kind, row in by_kind(result).items():
        assert row["moving_before"], f"{kind}: the robot stood still before the fault, nothing to stop"
        assert row["stop_s"] is not None and row["stop_s"] <= LIDAR_STOP_BOUND, (kind, row)
        assert row["resume_s"] is not None, f"{kind}: the robot did not drive again after the lidar returned"
    assert result["clean_exit"], result["processes"]


@pytest.mark.long
def test_motor_faults_stop_the_robot_name_the_fault_and_hold_until_release(tmp_path):
    result = run_with_faults(
        tmp_path,
        3,
        9.0,
        ["can-heartbeat@3:r0:1", "can-busoff@3:r1:1", "axis-error@3:r2", "release@6"],
    )
    rows = by_kind(result)
    expected = {
        "can-heartbeat": ["left: heartbeat lost"],
        "can-busoff": ["left: heartbeat lost", "right: heartbeat lost"],
        "axis-error": ["left: axis error MOTOR_FAILED"],
    }
    for kind, names in expected.items():
        row = rows[kind]
        assert row["moving_before"], f"{kind}: the robot stood still before the fault, nothing to stop"
        assert row["stop_s"] is not None, (kind, row)
        # The silence ends at 4 s; the wheels stay at zero until the operator's release at 6 s.
        assert row["held_until_release"], (kind, row)
        for name in names:
            assert name in row["faults_reported"], (kind, row["faults_reported"])
        assert row["resume_after_release_s"] is not None, f"{kind}: not re-armed by follow-fleet release"
    assert rows["release"]["result"].startswith("rc=0"), rows["release"]
    assert result["clean_exit"], result["processes"]


@pytest.mark.long
def test_coordinator_killed_robots_follow_locally_then_take_the_new_plan(tmp_path):
    def all_back_on_plan(sil) -> bool:
        restarts = [a.cleared for a in sil.fault_clock.applied if a.fault.kind == "coordinator-kill"]
        return bool(restarts) and restarts[0] is not None and all(
            sil.tap.first_mode(rid, restarts[0], RobotMode.FOLLOW_PLAN) is not None for rid in ("r0", "r1")
        )

    result = run_with_faults(tmp_path, 2, 9.0, ["coordinator-kill@2:3"], until=all_back_on_plan)
    row = by_kind(result)["coordinator-kill"]
    for rid in ("r0", "r1"):
        fallback = row["fallback_after_stale_s"][rid]
        assert fallback is not None and fallback <= FALLBACK_BOUND, (rid, row)
        assert row["replan_after_restart_s"][rid] is not None, f"{rid} never took the new coordinator's plan"
    assert result["clean_exit"], result["processes"]


@pytest.mark.long
def test_robot_killed_then_robot_joining_replans_for_n_minus_1_then_n_plus_1(tmp_path):
    def r3_planned(sil) -> bool:
        plan = sil.tap.latest_plan()
        return plan is not None and "r3" in plan.robot_ids

    # a loaded CI machine starts a process seconds later: wait for the join, then judge it
    result = run_with_faults(tmp_path, 3, 9.0, ["robot-kill@2:r2", "robot-join@4:r3"], until=r3_planned)
    rows = by_kind(result)
    assert rows["robot-kill"]["left_plan_s"] is not None and rows["robot-kill"]["left_plan_s"] <= LEASE
    joined = rows["robot-join"]
    assert joined["joined_plan_s"] is not None, "the new robot never entered the plan"
    assert joined["robots_in_plan"] == ["r0", "r1", "r3"]
    assert result["processes"]["r3"]["returncode"] == 0
    assert result["clean_exit"], result["processes"]


@pytest.mark.long
def test_zenoh_link_cut_robot_declared_lost_within_the_lease_and_rejoins(tmp_path):
    result = run_with_faults(tmp_path, 2, 9.0, ["link-cut@2:r1:3"])
    row = by_kind(result)["link-cut"]
    assert row["left_plan_s"] is not None and row["left_plan_s"] <= LEASE, row
    assert row["rejoined_plan_s"] is not None, "r1 never came back into the plan after the link healed"
    assert result["clean_exit"], result["processes"]


@pytest.mark.long
def test_target_occluded_the_fleet_searches_around_its_estimate_and_reacquires(tmp_path):
    """The plan's robot positions keep a coasting track off the formation's robots; once a robot's track is
    LOST, tracks out of view leave the body on its spot to a new track
    (docs/decisions/0002-lost-track-own-spot.md)."""
    def reacquired(sil) -> bool:
        """The first TRACKING plan after the occlusion came a second ago: the track has settled on the body
        it took (the end error is judged then, against the truth at the last plan's stamp)."""
        ends = [a.cleared for a in sil.fault_clock.applied if a.fault.kind == "target-occlude"]
        back = bool(ends) and ends[0] is not None and sil.tap.first_plan(
            ends[0], lambda p: p.target.status is TargetStatus.TRACKING
        )
        return bool(back) and time.monotonic() - back[0] >= SETTLE_S

    result = run_with_faults(tmp_path, 3, 3.0 + OCCLUSION + 1.0, [f"target-occlude@3:{OCCLUSION:g}"],
                             until=reacquired)
    row = by_kind(result)["target-occlude"]
    print(f"target occluded {OCCLUSION:g} s: {json.dumps(row)}; target hidden longest "
          f"{result['target_hidden_longest_s']} s")
    assert result["target_hidden_longest_s"] >= OCCLUSION - 0.1, "the occlusion did not hide the target"
    # the search: plans went on through the occlusion, the last of them around a LOST (unseen) target
    statuses = [status for status, _ in row["plan_status_changes"]]
    assert statuses[-1] == "LOST", row  # no robot took anything else for the hidden target
    assert row["max_plan_gap_s"] < PLAN_TIMEOUT, row  # the robots never held a stale plan
    for rid, modes in row["robot_modes_during"].items():
        assert set(modes) <= {"FOLLOW_PLAN", "STOPPED"}, (rid, modes)  # never IDLE or on the local fallback
        assert not row["stale_stops_during"][rid], (rid, row["stale_stops_during"])
    assert row["reacquire_plan_s"] is not None and row["reacquire_plan_s"] <= REACQUIRE_BOUND, row
    # the target found again, not a pedestrian near it: each robot that tracks it puts it where it truly is,
    # seen from the robot (the plan's fleet-frame error, printed, adds the robots' odometry drift: 0.67 m for
    # one robot in one 11 s run; so does end_plan_error_seen_from_m, printed, the plan's target seen from
    # each robot)
    relative = {rid: e for rid, e in row["end_relative_error_m"].items() if e is not None}
    assert relative and max(relative.values()) <= 0.5, row
    assert result["clean_exit"], result["processes"]


@pytest.mark.long
def test_odometry_drift_degrades_following_gracefully(tmp_path):
    """r0's true wheel radius is 10 % larger than its config says; r1's carries only the world's own small
    per-wheel error. r0's odometry under-reads every metre and every turn by 1/1.1, so its pose, and the
    plan's goals as it sees them, drift off the truth."""
    bias = 0.10
    result = run_with_faults(tmp_path, 2, 25.0, [], wheel_bias={"r0": bias})
    odo = result["odometry"]
    score = dict(zip(("r0", "r1"), result["following_score_per_robot"], strict=True))
    print(
        f"odometry (end of run): {odo}; following score per robot (%): {score}, "
        f"team {result['following_score']:.1f}, collisions {result['collision_kinds']}"
    )
    assert odo["r0"]["scale"] == pytest.approx(1 / (1 + bias), abs=0.04), odo
    assert odo["r1"]["scale"] == pytest.approx(1.0, abs=0.04), odo
    # Graceful: the team still follows (MIN_TEAM_SCORE) while one robot's odometry drifts. The drifting robot
    # itself may lose much more: over six runs it scored 25 points below to 5 points above the true one.
    assert result["following_score"] >= MIN_TEAM_SCORE, score
