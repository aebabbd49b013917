"""The shipped network's inference time in torch eager, for `follow-onboard bench` beside onnxruntime's.

Run as `python -m models.policy_timing --iterations N`: the onboard bench starts it as a separate process
when torch and `models` are installed, because a robot's code (`onboard`) never imports torch. It times
`models.networks.Actor` with the shipped config's layer widths (random weights: time depends on the
architecture only) and prints {"policy_torch_ms_p50": ...} as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from models.networks import Actor
from models.td3 import load_config
from onboard.observation import ObservationSpec

SHIPPED_CONFIG = Path(__file__).resolve().parent / "configs" / "shipped.toml"


def torch_p50_ms(iterations: int, warmup: int = 50) -> float:
    torch.set_num_threads(1)  # like onnxruntime on the robot: one thread
    spec = ObservationSpec()
    actor = Actor(spec, load_config(SHIPPED_CONFIG).network).eval()
    feeds = (torch.zeros(1, 1, spec.frames, spec.grid_h, spec.grid_w), torch.zeros(1, spec.goal_history, 2),
             torch.zeros(1, 2))
    times = []
    with torch.inference_mode():
        for _ in range(warmup + iterations):
            t0 = time.perf_counter()
            actor(*feeds)
            times.append(time.perf_counter() - t0)
    return round(float(np.percentile(np.asarray(times[warmup:]) * 1e3, 50)), 4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--iterations", type=int, default=500)
    print(json.dumps({"policy_torch_ms_p50": torch_p50_ms(parser.parse_args().iterations)}))


if __name__ == "__main__":
    main()
