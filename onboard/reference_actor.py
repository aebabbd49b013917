"""A randomly initialised actor of the paper's shape, exported to ONNX under the policy contract (needs
torch).

The paper's actor (Fig. 3): a 3D-CNN over the stacked maps, an LSTM over the goal history, the own velocity,
joined by fully connected layers, tanh output. This one is small and untrained: the benchmark uses it when no
shipped model exists, and the tests use it as a stand-in. Training lives in `models/`; the robot never needs
torch.
"""

from __future__ import annotations

from pathlib import Path

from onboard.observation import ObservationSpec, spec_to_json
from onboard.policy import INPUT_NAMES, OUTPUT_NAME, SPEC_METADATA_KEY


def build_actor(spec: ObservationSpec, seed: int = 0):
    import torch
    from torch import nn

    torch.manual_seed(seed)

    class Actor(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            k = spec.frames
            self.conv = nn.Sequential(
                nn.Conv3d(1, 8, kernel_size=(min(k, 2), 5, 5), stride=(1, 2, 2), padding=(0, 2, 2)),
                nn.ReLU(),
                nn.Conv3d(8, 16, kernel_size=(1, 3, 3), stride=(1, 2, 2), padding=(0, 1, 1)),
                nn.ReLU(),
                nn.AdaptiveMaxPool3d((1, 5, 5)),
                nn.Flatten(),
            )
            self.lstm = nn.LSTM(input_size=2, hidden_size=32, batch_first=True)
            self.head = nn.Sequential(nn.Linear(16 * 25 + 32 + 2, 64), nn.ReLU(), nn.Linear(64, 2), nn.Tanh())

        def forward(self, maps, goals, velocity):
            _, (h, _) = self.lstm(goals)
            return self.head(torch.cat([self.conv(maps), h[-1], velocity], dim=1))

    return Actor().eval()


def export_actor(
    model, spec: ObservationSpec, path: str | Path, metadata_spec: ObservationSpec | None = None
) -> Path:
    """Export `model` to `path` with the spec JSON in the metadata (`metadata_spec` overrides it, for tests of
    the mismatch check). Batch dimension dynamic."""
    import onnx
    import torch

    path = Path(path)
    dummy = (
        torch.zeros(1, 1, spec.frames, spec.grid_h, spec.grid_w),
        torch.zeros(1, spec.goal_history, 2),
        torch.zeros(1, 2),
    )
    axes = {n: {0: "batch"} for n in (*INPUT_NAMES, OUTPUT_NAME)}
    torch.onnx.export(
        model,
        dummy,
        str(path),
        input_names=list(INPUT_NAMES),
        output_names=[OUTPUT_NAME],
        dynamic_axes=axes,
        opset_version=17,
        dynamo=False,
    )
    proto = onnx.load(str(path))
    entry = proto.metadata_props.add()
    entry.key, entry.value = SPEC_METADATA_KEY, spec_to_json(metadata_spec or spec)
    onnx.save(proto, str(path))
    return path
