"""The paper's comparison formations (Table "compare"), in the target frame (x along the target's heading).

- `fixed`: "target formation positions are set uniformly around the target ignoring the environment".
- `single`: one robot, behind the target at the comfortable distance.
"""

from __future__ import annotations

import math

import numpy as np


def fixed_points(n: int, distance: float) -> np.ndarray:
    """(n, 2) points evenly spaced on the circle of radius `distance`, the first one straight behind."""
    angles = math.pi + 2.0 * math.pi * np.arange(n) / max(n, 1)
    return distance * np.stack([np.cos(angles), np.sin(angles)], axis=-1).reshape(-1, 2)


def single_point(distance: float) -> np.ndarray:
    """(1, 2): straight behind the target."""
    return np.array([[-distance, 0.0]])
