"""The follow-sim command line: bench prints its JSON figure last, demo writes a picture and metrics."""

import json

from sim_hil.cli import main


def test_bench_prints_robot_steps_per_second_as_json_on_its_last_line(capsys):
    assert main(["bench", "--worlds", "2", "--robots", "2", "--steps", "3", "--shapes", "4"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    result = json.loads(last)
    assert result["worlds"] == 2 and result["robots"] == 2 and result["world_robot_steps_per_s"] > 0


def test_demo_writes_a_png_and_reports_metrics(tmp_path, capsys):
    out = tmp_path / "demo.png"
    assert main(["demo", "--scenario", "corridor", "--duration", "3", "--out", str(out)]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result["scenario"] == "corridor" and 0.0 <= result["following_score"] <= 100.0
    assert result["robots"] == 3 and abs(result["time"] - 3.0) < 1e-9 and "total" in result["collisions"]
