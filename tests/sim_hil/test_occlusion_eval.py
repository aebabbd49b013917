"""`follow-sim eval --table occlusion`: the target hidden from every lidar in the fast fleet, each robot's
TRACKING estimates judged against the truth."""

import json
import math

from sim_hil import cli
from sim_hil.evaluation import SHIPPED_MODEL
from sim_hil.occlusion_eval import OcclusionEpisode, run_occlusion_episode, summarize


def _row(seed, reacquire, wrong, contacts=0):
    return {"seed": seed, "reacquire_s": reacquire, "plan_reacquire_s": reacquire, "wrong_robot_s": wrong,
            "target_contacts": contacts}


def test_the_summary_counts_late_and_missing_reacquisitions_and_episodes_with_a_wrong_track():
    s = summarize([_row(0, 0.4, 0.0), _row(1, 3.0, 0.0), _row(2, None, 1.5, contacts=3), _row(3, 0.6, 0.2)])
    assert s["episodes"] == 4 and s["reacquired_rate"] == 0.75 and s["reacquired_within_bound_rate"] == 0.5
    assert math.isclose(s["reacquire_median_s"], 0.6) and s["wrong_track_rate"] == 0.5
    assert math.isclose(s["wrong_robot_s_mean"], 0.425) and s["hidden_contact_rate"] == 0.25


def test_a_hidden_target_is_found_again_and_nobody_else_is_tracked_meanwhile():
    # seed 0: the target comes out near every robot's prediction (fast fleet, crowd)
    row = run_occlusion_episode(OcclusionEpisode(0, 3.0, 5.0, str(SHIPPED_MODEL)))
    assert row["reacquire_s"] is not None and row["reacquire_s"] <= 1.0, row
    assert row["plan_reacquire_s"] is not None and row["plan_reacquire_s"] <= 1.5, row
    assert row["wrong_robot_s"] == 0.0, row


def test_a_target_never_hidden_is_tracked_by_nobody_else_and_never_needs_finding(tmp_path, capsys):
    rc = cli.main(["eval", "--table", "occlusion", "--episodes", "1", "--seed", "0", "--hide-at", "3",
                   "--hide", "0", "--out", str(tmp_path)])
    assert rc == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["episodes"] == 1 and last["reacquired_rate"] == 1.0 and last["wrong_track_rate"] == 0.0
    assert last["reacquire_median_s"] <= 0.1  # tracked all along: on the target at the first step
    saved = json.loads((tmp_path / "occlusion.json").read_text())
    assert saved["hide_s"] == 0.0 and len(saved["result"]["episodes"]) == 1
    assert "within 2 s" in (tmp_path / "occlusion.md").read_text()
    assert (tmp_path / "occlusion.png").read_bytes()[:4] == b"\x89PNG"
