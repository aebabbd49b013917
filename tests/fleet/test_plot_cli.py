"""The Figure-5-like plot and the bench command's output contract."""

import json

import numpy as np

from fleet import cli
from fleet.core import FleetCore
from fleet.plot import plot_plan


def test_plot_writes_a_png_of_the_last_plan(scene, tmp_path):
    core = FleetCore()
    core.step(scene.reports(0.0, [(-1.0, 0.5), (-1.5, -0.5)], scene.corridor(1.6), (0.0, 0.0, 0.4, 0.0)), 0.0)
    out = plot_plan(core, tmp_path / "plan.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_bench_prints_plan_times_per_fleet_size_as_json_on_its_last_line(capsys):
    assert cli.main(["bench", "--sizes", "1", "3", "--repeats", "3"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    result = json.loads(last)
    assert set(result) == {"plan_ms_p50", "plan_ms_p99"}
    assert set(result["plan_ms_p50"]) == {"1", "3"}
    assert all(np.isfinite(v) and v > 0 for v in result["plan_ms_p99"].values())
