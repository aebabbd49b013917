"""The learned local planner at run time: an ONNX actor run by onnxruntime, single-threaded on the CPU.

The model contract (docs/policy_contract.md): inputs "maps" (B, 1, K, H, W), "goals" (B, L, 2) and
"velocity" (B, 2), all float32 in [0, 1] from `onboard.observation.build_observation`; output "action" (B, 2)
in [-1, 1] (tanh), mapped here to v in [v_min, v_max], w in [w_min, w_max]. The model's metadata key
"observation_spec" holds the JSON of the spec it was trained with; a model trained for any other spec is
refused.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort

from onboard.observation import ObservationSpec, spec_differences, spec_from_json

INPUT_NAMES = ("maps", "goals", "velocity")
OUTPUT_NAME = "action"
SPEC_METADATA_KEY = "observation_spec"


class PolicySpecError(ValueError):
    """The model was built for another observation spec, or carries none, or has the wrong inputs."""


def action_to_command(action: np.ndarray, spec: ObservationSpec) -> np.ndarray:
    """(..., 2) network output in [-1, 1] -> (..., 2) (v, w): -1 -> the range's low end, +1 -> its high end,
    exactly (mid + a * half is exact at both ends for these ranges in float64)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    low, high = spec.action_low, spec.action_high
    out = 0.5 * (low + high) + a * (0.5 * (high - low))
    return np.clip(out, low, high)


def _range(low: float, high: float) -> tuple[float, float, float, float]:
    low, high = float(low), float(high)
    return low, high, 0.5 * (low + high), 0.5 * (high - low)


def _to_range(a: float, rng: tuple[float, float, float, float]) -> float:
    """`action_to_command` for one float: min/max propagate NaN as np.clip does."""
    low, high, mid, half = rng
    return min(max(mid + min(max(a, -1.0), 1.0) * half, low), high)


class OnnxPolicy:
    def __init__(self, path: str | Path, spec: ObservationSpec) -> None:
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1  # one control loop per robot: threads only add wake-up latency
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.path = Path(path)
        self.session = ort.InferenceSession(
            str(self.path), sess_options=opts, providers=["CPUExecutionProvider"]
        )
        self.spec = spec
        meta = self.session.get_modelmeta().custom_metadata_map
        if SPEC_METADATA_KEY not in meta:
            raise PolicySpecError(
                f"{self.path}: no '{SPEC_METADATA_KEY}' in the model metadata; export it with "
                f"the spec it was trained for"
            )
        try:
            model_spec = spec_from_json(meta[SPEC_METADATA_KEY])
        except (ValueError, TypeError, json.JSONDecodeError) as exc:
            raise PolicySpecError(f"{self.path}: unreadable '{SPEC_METADATA_KEY}': {exc}") from exc
        diff = spec_differences(model_spec, spec)
        if diff:
            raise PolicySpecError(
                f"{self.path}: model was trained for another observation spec "
                f"(model != robot): {'; '.join(diff)}"
            )
        names = {i.name for i in self.session.get_inputs()}
        if names != set(INPUT_NAMES):
            raise PolicySpecError(f"{self.path}: inputs {sorted(names)}, expected {sorted(INPUT_NAMES)}")
        if OUTPUT_NAME not in {o.name for o in self.session.get_outputs()}:
            raise PolicySpecError(f"{self.path}: no output named '{OUTPUT_NAME}'")
        self._outputs = [OUTPUT_NAME]
        # (low, high, mid, half) per command, as action_to_command computes them
        self._v_range = _range(spec.v_min, spec.v_max)
        self._w_range = _range(spec.w_min, spec.w_max)

    def raw(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Batched observation (leading B) -> (B, 2) network output in [-1, 1]."""
        feeds = {k: np.ascontiguousarray(obs[k], dtype=np.float32) for k in INPUT_NAMES}
        return self.session.run([OUTPUT_NAME], feeds)[0]

    def act(self, obs: dict[str, np.ndarray]) -> tuple[float, float]:
        """One unbatched observation from `build_observation` -> (v, w) in the spec's action ranges.

        `raw` and `action_to_command` for a batch of one, in plain floats: the same numbers (the float32
        output widens exactly, and the clip and the affine map are the same float64 operations), without the
        per-call array set-up that cost more than the mapping itself."""
        feeds = {k: np.ascontiguousarray(obs[k], dtype=np.float32)[None] for k in INPUT_NAMES}
        a_v, a_w = self.session.run(self._outputs, feeds)[0][0].tolist()
        return _to_range(a_v, self._v_range), _to_range(a_w, self._w_range)

    def act_many(self, observations: list[dict[str, np.ndarray]]) -> list[tuple[float, float]]:
        """`act` for several robots' observations in one run of the network (a batch of B costs far less
        than B runs)."""
        if not observations:
            return []
        batched = {k: np.stack([obs[k] for obs in observations]) for k in INPUT_NAMES}
        return [(float(v), float(w)) for v, w in action_to_command(self.raw(batched), self.spec)]
