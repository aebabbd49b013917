"""`follow-sim eval`: table cells from the metrics functions, the output contract, the files."""

import json

import numpy as np

from sim_hil import cli
from sim_hil.evaluation import Episode, evaluate_cells, run_episode, summarize
from sim_hil.metrics import average_obstacle_distance, obstacle_clearance
from sim_hil.scenarios import load_scenario
from sim_hil.world import World


def _metrics(success, distance, collisions):
    return {"success": success, "following_score": 100.0 * success, "average_distance": distance,
            "collisions": {"total": collisions}, "plans_delivered_min": 10}


def test_a_cell_counts_successes_and_collided_episodes_and_averages_the_distance():
    cell = summarize([_metrics(True, 0.5, 0), _metrics(False, 0.7, 2), _metrics(True, 0.9, 0)])
    assert cell["success_rate"] == 2 / 3
    assert np.isclose(cell["avg_obstacle_distance_m"], 0.7)
    assert cell["collisions"] == 1 and cell["collision_events"] == 2 and cell["episodes"] == 3


def test_an_episode_reports_the_metrics_functions_values_for_its_own_trajectory():
    ep = Episode("corridor", "potential", 3, 4, 3.0, "", 5.0)
    m = run_episode(ep)
    assert m["collisions"]["total"] == 0 and m["success"]
    # the metric is the mean clearance of `obstacle_clearance`: 3 s at <= 0.7 m/s stays near the start value
    w = World(load_scenario("corridor"), seed=4)
    start = average_obstacle_distance(obstacle_clearance(w.robot_poses[None], w.static_map, robot_radius=0.2))
    assert abs(m["average_distance"] - start.mean) < 0.3
    assert m["plans_delivered_min"] >= 10  # 5 Hz for 3 s, after the first track


def test_in_the_corridor_the_potential_field_keeps_the_robots_farther_from_the_walls_than_fixed_positions():
    cells = {("corridor", m): ("corridor", m, 3, 15.0) for m in ("fixed", "potential")}
    res = evaluate_cells(cells, episodes=1, seed=0)
    assert res[("corridor", "potential")]["avg_obstacle_distance_m"] > res[("corridor", "fixed")][
        "avg_obstacle_distance_m"]


def test_eval_overall_prints_the_contract_and_writes_json_markdown_and_plots(tmp_path, capsys):
    rc = cli.main(["eval", "--table", "overall", "--episodes", "1", "--seed", "3", "--duration", "2",
                   "--planner", "classical", "--out", str(tmp_path)])
    assert rc == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(last) == {"single", "fixed", "ours"}
    for cell in last.values():
        assert {"following_score", "avg_obstacle_distance_m", "collisions"} <= set(cell)
        assert 0.0 <= cell["following_score"] <= 100.0 and cell["episodes"] == 1
    saved = json.loads((tmp_path / "overall.json").read_text())
    assert saved["seed"] == 3 and saved["result"]["ours"]["episodes"] == 1
    assert "Following score" in (tmp_path / "overall.md").read_text()
    for png in ("overall.png", "crowd_ours_episode.png", "crowd_ours_plan.png", "crowd_single_episode.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"
