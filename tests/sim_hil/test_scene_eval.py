"""`follow-sim eval --scenario`: a user's own scene file, Table III's methods and metrics, clear refusals."""

import json

from sim_hil.cli import main
from sim_hil.scenarios.loader import SHIPPED

CONTRACT = {"following_score", "success_rate", "avg_obstacle_distance_m", "collisions", "episodes"}


def own_scene(tmp_path, name="my-room", extra=""):
    text = (SHIPPED / "crowd.toml").read_text().replace('name = "crowd"', f'name = "{name}"')
    path = tmp_path / "scenes" / f"{name}.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text + extra)
    return path


def test_a_scene_outside_the_repository_is_evaluated_per_method(tmp_path, capsys):
    scene = own_scene(tmp_path)
    out = tmp_path / "out"
    args = ["eval", "--scenario", str(scene), "--methods", "single,ours", "--episodes", "2", "--seed", "7",
            "--duration", "3", "--planner", "classical", "--out", str(out)]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(result) == ["my-room"] and list(result["my-room"]) == ["single", "ours"]
    for cell in result["my-room"].values():
        assert set(cell) == CONTRACT and cell["episodes"] == 2 and 0.0 <= cell["following_score"] <= 100.0
    stored = json.loads((out / "scenes.json").read_text())
    assert stored["scenes"] == {"my-room": str(scene)} and stored["seed"] == 7
    assert (out / "scenes.png").read_bytes()[:4] == b"\x89PNG" and "| my-room | ours |" in (
        out / "scenes.md").read_text()


def test_a_bad_scene_file_names_the_key_and_exits_2(tmp_path, capsys):
    scene = own_scene(tmp_path, extra="\n[target.typo]\nspeeed = 1.0\n")
    assert main(["eval", "--scenario", str(scene), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"follow-sim eval: {scene}: ") and "[target]: typo" in err


def test_methods_and_the_choice_of_table_or_scenes_are_checked(tmp_path, capsys):
    scene = own_scene(tmp_path)
    assert main(["eval", "--scenario", str(scene), "--methods", "ours,best"]) == 2
    assert "best" in capsys.readouterr().err
    assert main(["eval", "--scenario", str(scene), "--table", "overall"]) == 2
    assert main(["eval"]) == 2
    (tmp_path / "other").mkdir()
    twin = own_scene(tmp_path / "other")
    assert main(["eval", "--scenario", str(scene), "--scenario", str(twin)]) == 2
    assert "two scenes are named 'my-room'" in capsys.readouterr().err
