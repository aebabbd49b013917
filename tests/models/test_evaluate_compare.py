"""`follow-train evaluate --compare classical`: both planners on the same episodes, both in one JSON."""

import json

from models.cli import main

FIELDS = {"success_rate", "avg_time_s", "collisions", "timeouts", "episodes"}


def _last_json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_compare_holds_each_planner_as_its_own_run_on_the_same_episodes(capsys):
    args = ["evaluate", "--episodes", "1", "--seed", "7"]
    assert main([*args, "--compare", "classical"]) == 0
    both = _last_json(capsys)
    assert main(args) == 0
    policy = _last_json(capsys)
    assert main([*args, "--planner", "classical"]) == 0
    classical = _last_json(capsys)
    assert set(both) == {"passing", "crossing", "random"}
    for scene, result in both.items():
        assert set(result) == {"policy", "classical"}
        assert set(result["policy"]) == FIELDS and set(result["classical"]) == FIELDS
        assert result["policy"] == policy[scene]
        assert result["classical"] == classical[scene]


def test_compare_with_the_classical_planner_as_the_planner_is_refused(capsys):
    assert main(["evaluate", "--episodes", "1", "--planner", "classical", "--compare", "classical"]) == 2
    assert "--compare" in capsys.readouterr().err
