"""`follow-sim record-replay`: one robot's inputs from a fast-fleet run, for `follow-onboard bench --replay`.

The fast fleet (sim_hil.fast_fleet) runs the scene with the shipped policy; every cycle of the chosen robot,
the scan, wheel state and plan its OnboardCore receives are written to an onboard.replay file, with the
robot's OnboardConfig, so the bench replays exactly what that robot computed on.
"""

from __future__ import annotations

from pathlib import Path

from onboard.replay import Cycle, write
from sim_hil.fast_fleet import FastFleet, FastFleetConfig
from sim_hil.scenarios import load_scenario


def record(out: str | Path, scenario: str = "crowd", seed: int = 0, robot: int = 0, cycles: int = 600,
           model: str = "", progress=None) -> dict:
    ff = FastFleet(load_scenario(scenario), seed=seed, cfg=FastFleetConfig(model_path=model))
    core = ff.robots[robot]
    seen: list[Cycle] = []
    sense = core.sense

    def recording_sense(scan, wheels, plan, target, now, clock=None):
        seen.append(Cycle(now, scan, wheels, plan))
        return sense(scan, wheels, plan, target, now, clock)

    core.sense = recording_sense
    while len(seen) < cycles:
        ff.step()
        if progress is not None:
            progress(1)
    source = f"follow-sim record-replay --scenario {scenario} --seed {seed} --robot {robot} --cycles {cycles}"
    n = write(out, core.cfg, seen, source + (f" --model {Path(model).name}" if model else ""))
    plans = sum(c.plan is not None for c in seen)
    return {"replay": str(out), "cycles": n, "plans": plans, "bytes": Path(out).stat().st_size,
            "robot_id": core.cfg.robot_id, "scenario": scenario, "seed": seed}
