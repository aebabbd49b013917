"""The trained actor -> ONNX under the robot's contract (`onboard.policy`).

Inputs "maps", "goals", "velocity"; outputs "action" ([-1, 1], what `onboard.policy.OnnxPolicy` reads) and
"command" ((v, w) in m/s and rad/s: the action scale and bias travel inside the model). Metadata:
`observation_spec` (the JSON the robot checks), `action_low` / `action_high`, `training_commit`, `seed`,
`env_steps` and `evaluation` (JSON), so a model file says what it is and how well it did.
"""

from __future__ import annotations

import copy
import json
import subprocess
from pathlib import Path

import onnx
import torch

from models.networks import Actor, ExportedActor
from onboard.observation import ObservationSpec, spec_to_json
from onboard.policy import INPUT_NAMES, OUTPUT_NAME, SPEC_METADATA_KEY

COMMAND_OUTPUT = "command"


def git_commit(cwd: Path | None = None) -> str:
    """The checkout's HEAD commit ('unknown' outside a git checkout), '+dirty' when models/ has changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=cwd).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "models"], capture_output=True, text=True,
                               check=True, cwd=cwd).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def export_onnx(actor: Actor, spec: ObservationSpec, path: str | Path, metadata: dict | None = None) -> Path:
    """Write `actor` to `path` (batch dimension dynamic) with the spec and `metadata` (values JSON-encoded
    unless they are strings) in the model's metadata."""
    path = Path(path)
    model = ExportedActor(copy.deepcopy(actor).eval())
    dummy = (torch.zeros(1, 1, spec.frames, spec.grid_h, spec.grid_w), torch.zeros(1, spec.goal_history, 2),
             torch.zeros(1, 2))
    outputs = [OUTPUT_NAME, COMMAND_OUTPUT]
    axes = {n: {0: "batch"} for n in (*INPUT_NAMES, *outputs)}
    torch.onnx.export(model, dummy, str(path), input_names=list(INPUT_NAMES), output_names=outputs,
                      dynamic_axes=axes, opset_version=17, dynamo=False)
    proto = onnx.load(str(path))
    meta = {SPEC_METADATA_KEY: spec_to_json(spec), "action_low": json.dumps(spec.action_low.tolist()),
            "action_high": json.dumps(spec.action_high.tolist())}
    meta.update({k: v if isinstance(v, str) else json.dumps(v) for k, v in (metadata or {}).items()})
    for k, v in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    return path

