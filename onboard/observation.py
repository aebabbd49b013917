"""The observation and action contract between the robot and the trainer (DESIGN.md section 4).

One frozen `ObservationSpec` and one function, `build_observation`, that both the robot (`onboard.core`) and
the trainer call, so the network sees the same numbers in training and on the robot. The spec travels inside
every exported model (ONNX metadata key `observation_spec`, JSON of `spec_to_dict`) and the robot refuses a
model whose spec differs from its own (`onboard.policy`).

Grid layout: `maps[k, i, j]` is the cell whose centre is at x = x_min + (i + 0.5) * res (forward),
y = y_min + (j + 0.5) * res (left) in the *current* base_link frame; k = 0 is the oldest scan, k = K - 1 the
newest. A cell is 1.0 when at least one lidar return falls in it, else 0.0.

Default spec: K = 3 frames at 10 Hz (a pedestrian at 1.3 m/s moves about two cells); 40 x 40 cells of 0.15 m
(half a person's width), forward-biased from x = -1.5 to 4.5 m as the robot never reverses; L = 8 goal
positions (0.8 s) in the current robot frame over +-goal_range; own (v, w) normalised over the action ranges
v in [0, 0.7] m/s, w in [-1.5, 1.5] rad/s (paper, IV-A). The map size is bounded by training cost (one TD3
update with a 3 x 40 x 40 stack took about 70 ms on the development machine).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class ObservationSpec:
    frames: int = 3  # K, scans in the map stack
    grid_h: int = 40  # cells along x (forward)
    grid_w: int = 40  # cells along y (left)
    resolution: float = 0.15  # metres per cell
    x_min: float = -1.5  # metres, back edge of the grid in base_link
    y_min: float = -3.0  # metres, right edge of the grid in base_link
    goal_history: int = 8  # L, goal positions, oldest first
    goal_range: float = 5.0  # metres; goals are clipped to +-goal_range before normalising
    v_min: float = 0.0  # m/s, action and velocity-input range
    v_max: float = 0.7
    w_min: float = -1.5  # rad/s
    w_max: float = 1.5
    version: int = 1  # bump when build_observation's meaning changes with the same numbers

    def __post_init__(self) -> None:
        if min(self.frames, self.grid_h, self.grid_w, self.goal_history) < 1:
            raise ValueError(f"ObservationSpec: frames, grid and goal_history must be >= 1: {self}")
        if not (
            self.resolution > 0
            and self.goal_range > 0
            and self.v_max > self.v_min
            and self.w_max > self.w_min
        ):
            raise ValueError(
                f"ObservationSpec: resolution, goal_range and action ranges must be positive: {self}"
            )

    @property
    def x_max(self) -> float:
        return self.x_min + self.grid_h * self.resolution

    @property
    def y_max(self) -> float:
        return self.y_min + self.grid_w * self.resolution

    @property
    def action_low(self) -> np.ndarray:
        return np.array([self.v_min, self.w_min])

    @property
    def action_high(self) -> np.ndarray:
        return np.array([self.v_max, self.w_max])


def spec_to_dict(spec: ObservationSpec) -> dict:
    return dataclasses.asdict(spec)


def spec_from_dict(d: dict) -> ObservationSpec:
    """Inverse of `spec_to_dict`; raises ValueError naming unknown or missing keys."""
    names = {f.name for f in dataclasses.fields(ObservationSpec)}
    unknown = sorted(set(d) - names)
    missing = sorted(names - set(d))
    if unknown or missing:
        raise ValueError(f"observation spec: unknown keys {unknown}, missing keys {missing}")
    return ObservationSpec(**d)


def spec_to_json(spec: ObservationSpec) -> str:
    return json.dumps(spec_to_dict(spec), sort_keys=True)


def spec_from_json(text: str) -> ObservationSpec:
    return spec_from_dict(json.loads(text))


def spec_differences(a: ObservationSpec, b: ObservationSpec) -> list[str]:
    """Human-readable 'field: a != b' for every field that differs."""
    return [
        f"{f.name}: {getattr(a, f.name)!r} != {getattr(b, f.name)!r}"
        for f in dataclasses.fields(ObservationSpec)
        if getattr(a, f.name) != getattr(b, f.name)
    ]


def build_observation(
    spec: ObservationSpec, maps: np.ndarray, goals: np.ndarray, velocity: np.ndarray
) -> dict[str, np.ndarray]:
    """The policy input, every value in [0, 1] (paper, IV-B: 'all state vectors are normalized to [0, 1]').

    maps:     (..., K, H, W) occupancy from `onboard.perception.stack_grids` (already 0/1)
    goals:    (..., L, 2) goal positions in the current base_link frame, metres, oldest first
    velocity: (..., 2) own (v, w), m/s and rad/s
    Returns {"maps": (..., 1, K, H, W), "goals": (..., L, 2), "velocity": (..., 2)}, all float32; the names
    and
    shapes are the ONNX input contract (docs/policy_contract.md). Any leading batch shape works.
    """
    maps = np.asarray(maps, dtype=np.float32)
    goals = np.asarray(goals, dtype=np.float64)
    velocity = np.asarray(velocity, dtype=np.float64)
    if maps.shape[-3:] != (spec.frames, spec.grid_h, spec.grid_w):
        raise ValueError(f"maps shape {maps.shape[-3:]} != spec {(spec.frames, spec.grid_h, spec.grid_w)}")
    if goals.shape[-2:] != (spec.goal_history, 2):
        raise ValueError(f"goals shape {goals.shape[-2:]} != spec {(spec.goal_history, 2)}")
    if velocity.shape[-1] != 2:
        raise ValueError(f"velocity shape {velocity.shape} must end in 2")
    # np.minimum(np.maximum(.)) is np.clip's arithmetic (NaN stays NaN) without its per-call dispatch, which
    # cost more than the clipping of these few values on the robot
    r = spec.goal_range
    g = (np.minimum(np.maximum(goals, -r), r) + r) / (2.0 * r)
    low, high = spec.action_low, spec.action_high
    vel = np.minimum(np.maximum((velocity - low) / (high - low), 0.0), 1.0)
    return {
        "maps": np.minimum(np.maximum(maps, 0.0), 1.0)[..., None, :, :, :],
        "goals": g.astype(np.float32),
        "velocity": vel.astype(np.float32),
    }
