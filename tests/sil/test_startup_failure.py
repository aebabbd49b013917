"""A fleet that does not come up says which process was not ready and why, and leaves no
process behind. In Python a `StartupError` (a RuntimeError) carries the details; `follow-sim run` prints a
message on stderr, the details as the last stdout line, and exits with 3, without a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim_hil.sil.run import SilConfig, SilRun, StartupError


def processes_mentioning(text: str) -> list[int]:
    """Pids of the processes whose command line contains `text` (a run folder: its fleet's processes)."""
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if text.encode() in cmdline.read_bytes():
                pids.append(int(cmdline.parent.name))
        except OSError:  # gone meanwhile
            pass
    return pids


@pytest.mark.slow
def test_a_robot_that_exits_during_startup_is_named_with_its_log(tmp_path):
    # an unknown [core] key: `follow-onboard run` refuses its config and exits with 2 at once
    cfg = SilConfig(robots=1, coordinator=False, record_mcap=False, model="", out=tmp_path,
                    robot_overrides={"no_such_key": 1}, startup_timeout=30.0)
    sil = SilRun(cfg)
    with pytest.raises(StartupError) as caught, sil:
        pass
    details = caught.value.details
    assert isinstance(caught.value, RuntimeError)
    assert details["error"] == "r0 exited with 2 during startup"
    assert list(details["not_ready"]) == ["r0"]
    r0 = details["not_ready"]["r0"]
    assert r0["running"] is False and r0["returncode"] == 2 and r0["status"] is None
    assert any("no_such_key" in line for line in r0["log_tail"]), r0["log_tail"]
    assert details["ready"] == [] and details["run_dir"] == str(sil.run_dir)
    assert not any(c.alive for c in sil.supervisor.children.values())
    json.dumps(details)  # plain data


@pytest.mark.slow
def test_follow_sim_run_not_ready_in_time_exits_3_with_json_last(tmp_path):
    argv = [sys.executable, "-m", "sim_hil.cli", "run", "--robots", "1", "--ready-timeout", "0.5",
            "--no-record", "--model", "", "--out", str(tmp_path)]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert out.returncode == 3, out.stderr
    assert "Traceback" not in out.stderr
    assert "not ready within 0.5 s" in out.stderr
    details = json.loads(out.stdout.strip().splitlines()[-1])
    assert details["error"] == "not ready within 0.5 s"
    assert "r0" in details["not_ready"]  # no robot holds a plan half a second after its start
    assert set(details["not_ready"]) | set(details["ready"]) == {"coordinator", "r0"}
    for p in details["not_ready"].values():
        assert set(p) == {"running", "returncode", "status", "log_tail"}
    assert processes_mentioning(details["run_dir"]) == []
