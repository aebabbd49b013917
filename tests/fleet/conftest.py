"""Hand-built fleet states: walls as dense rows of scan points, robots reporting a tracked target."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from msgs.geometry import Pose2D
from msgs.messages import RobotMode, RobotReport, TargetEstimate, TargetStatus


def wall(a, b, step: float = 0.05) -> np.ndarray:
    """(K, 2) points every `step` metres from a to b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.linspace(0.0, 1.0, int(np.hypot(*(b - a)) / step) + 1)
    return a + t[:, None] * (b - a)


def corridor(width: float, x0: float = -10.0, x1: float = 10.0) -> np.ndarray:
    """Two walls along x at y = +-width/2."""
    return np.concatenate([wall((x0, width / 2), (x1, width / 2)), wall((x0, -width / 2), (x1, -width / 2))])


def estimate(stamp, x, y, vx, vy, std=0.1, status=TargetStatus.TRACKING) -> TargetEstimate:
    cov = np.diag([std**2, std**2, (2 * std) ** 2, (2 * std) ** 2])
    return TargetEstimate(stamp, x, y, vx, vy, cov, status)


def reports(stamp, robots, points, target, mode=RobotMode.FOLLOW_PLAN, ids=None) -> list[RobotReport]:
    """Every robot at `robots` (K, 2) sees the target state `target` (x, y, vx, vy) and reports `points`."""
    ids = ids or [f"r{i}" for i in range(len(robots))]
    return [RobotReport(rid, stamp, Pose2D(float(p[0]), float(p[1]), 0.0), 0.0, 0.0, mode,
                        estimate(stamp, *target), np.asarray(points, np.float32))
            for rid, p in zip(ids, robots, strict=True)]


@pytest.fixture
def scene():
    """The builders above (pytest's importlib mode keeps test modules from importing each other)."""
    return SimpleNamespace(wall=wall, corridor=corridor, estimate=estimate, reports=reports)
