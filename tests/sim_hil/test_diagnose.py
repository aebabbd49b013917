"""`follow-sim diagnose`: every lost step gets one cause, on the following score's own test."""

import json

import numpy as np

from sim_hil.cli import main
from sim_hil.diagnose import CAUSES, _runs, diagnose_episode
from sim_hil.evaluation import SHIPPED_MODEL, Episode, run_episode


def test_runs_are_the_stretches_of_true_at_least_that_long():
    flags = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1, 1, 1, 1], dtype=bool)
    assert _runs(flags, 3) == [(3, 6), (8, 12)]
    assert _runs(flags, 2) == [(0, 2), (3, 6), (8, 12)]
    assert _runs(np.zeros(4, dtype=bool), 1) == []


def test_the_causes_and_the_following_score_make_up_every_step_and_match_eval():
    row = diagnose_episode("crowd", "ours", 3, str(SHIPPED_MODEL), duration=12.0)
    assert abs(row["following_score"] + sum(row[c] for c in CAUSES) - 100.0) <= 0.3
    metrics = run_episode(Episode("crowd", "potential", 3, 3, 12.0, str(SHIPPED_MODEL), 5.0))
    assert abs(row["following_score"] - metrics["following_score"]) <= 0.05


def test_a_bad_scene_or_method_exits_2_before_any_episode(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration = "long"\n')
    assert main(["diagnose", "--scenario", str(bad), "--episodes", "1"]) == 2
    assert "duration" in capsys.readouterr().err
    assert main(["diagnose", "--scenario", "crowd", "--method", "best"]) == 2
    assert "--method" in capsys.readouterr().err
    assert main(["diagnose", "--scenario", "crowd", "--hard"]) == 2
    assert "--hard" in capsys.readouterr().err


def test_the_cli_prints_the_mean_and_each_episode_as_json(capsys):
    assert main(["diagnose", "--scenario", "corridor", "--episodes", "1", "--seed", "5"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["corridor"]
    assert result["scene"] == "corridor" and result["episodes"] == 1
    assert set(result["mean"]) == {"following_score", *CAUSES}
    assert len(result["per_episode"]) == 1 and result["per_episode"][0]["seed"] == 5
