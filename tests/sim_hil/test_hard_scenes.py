"""The shipped hard suite (sim_hil/scenarios/hard): every scene loads, spawns clear, lasts 60 s with 3 robots,
and its target's route can be walked; together the scenes hold a door, corners, a narrow corridor with people
coming both ways, and a dense open crowd."""

import json

import numpy as np
import pytest

from sim_hil.cli import main
from sim_hil.scenarios import load_scenario
from sim_hil.scenarios.loader import HARD
from sim_hil.scene_eval import hard_scenes
from sim_hil.world import World

SCENES = sorted(HARD.glob("*.toml"))


def test_the_suite_holds_the_four_kinds_of_hard_part():
    assert set(hard_scenes()) == {"rooms", "corner", "narrow", "plaza"}
    plaza = load_scenario(HARD / "plaza.toml")
    b = plaza.bounds
    assert plaza.pedestrians.count / ((b.xmax - b.xmin) * (b.ymax - b.ymin)) >= 0.2


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_hard_scene_loads_spawns_clear_and_its_target_route_is_reachable(path):
    sc = load_scenario(path)
    assert sc.duration == 60.0 and len(sc.robots) == 3 and sc.success.kind == "follow"
    w = World(sc, seed=0)
    assert np.all(w.static_distance(w.robot_poses[:, :2]) > w.robot_spec.radius)
    assert not w.step(np.zeros((3, 2))).collided.any()
    router = w.batch._router(0, sc.target.radius)
    legs = [(sc.target.start.x, sc.target.start.y), *sc.target.goals]
    if sc.target.after_last == "loop":
        legs.append(sc.target.goals[0])
    assert len(sc.target.goals) >= 2
    for p, q in zip(legs[:-1], legs[1:], strict=True):
        assert router.reachable(p, q), (p, q)


def test_eval_table_hard_runs_the_suite_like_scenario(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["eval", "--table", "hard", "--methods", "fixed", "--episodes", "1", "--duration", "1",
            "--planner", "classical", "--out", str(out)]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result) == {"rooms", "corner", "narrow", "plaza"}
    assert all(list(row) == ["fixed"] and row["fixed"]["episodes"] == 1 for row in result.values())
    assert json.loads((out / "hard.json").read_text())["scenes"]["rooms"] == str(HARD / "rooms.toml")
