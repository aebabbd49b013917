"""The SIL fleet: `follow-sim run --scenario crowd --robots 3 --duration 30` as a subprocess. Every
process starts and stops cleanly, the plan reaches all robots, no robot collides, and the team's following
score is at least 80 %. The metrics are the JSON on the command's last stdout line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

MIN_FOLLOWING_SCORE = 80.0  # percent: the SIL fleet's bar

@pytest.mark.long
def test_three_robots_follow_through_the_crowd(tmp_path):
    """8 of 8 runs at 6899513 (following 97.3-100 %, no collision, 152-154 plans to each robot); it was an
    expected failure from 2026-12-14, when 1 run in 4 had a robot drive into a pedestrian."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim_hil.cli",
            "run",
            "--scenario",
            "crowd",
            "--robots",
            "3",
            "--duration",
            "30",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    shown = (
        "following_score",
        "avg_obstacle_distance_m",
        "collisions",
        "contacts",
        "plans_received",
        "processes",
    )
    print("\n" + json.dumps({k: result[k] for k in shown}))
    assert set(result["processes"]) == {"coordinator", "r0", "r1", "r2"}
    for name, p in result["processes"].items():
        assert p["returncode"] == 0 and not p["killed"], (name, p)
    assert result["plan_received"] == {"r0": True, "r1": True, "r2": True}
    assert result["collisions"] == 0, result["collision_kinds"]
    assert result["following_score"] >= MIN_FOLLOWING_SCORE
    leftover = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True)
    assert leftover.stdout.strip() == "", f"processes left behind: {leftover.stdout}"
