"""Target-centred obstacle map: every robot's scan points, in the target's frame, with decaying trails.

The paper (section "Potential Field based Formation Control") aggregates all robots' laser readings,
transforms them into the target's coordinate system and marks "both obstacles at the current time and
historical obstacle trajectories". Frames of points are kept in the fleet frame, where static geometry
stands still, and are re-projected into the current target frame at every plan: a static wall stays one wall
while the target walks, and a pedestrian leaves a trail behind it that fades over `trail_time`.

The bodies of the robots in the formation and of the target are cleared from every frame as it is stored:
otherwise each robot would repel its own goal and the target would fill its own keep-out."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from msgs.config import param
from msgs.geometry import Pose2D


@dataclass(frozen=True, slots=True)
class TargetMapConfig:
    size: float = param(12.0, "side of the square target-centred map", "m", lo=2.0, hi=100.0)
    resolution: float = param(0.1, "cell side of the target-centred map", "m", lo=0.02, hi=1.0)
    trail_time: float = param(0.5, "how long an observed obstacle point stays marked (its trail fades "
                                   "linearly from 1 to 0 over this time)", "s", lo=0.0, hi=10.0)
    body_clear_margin: float = param(0.15, "extra radius around each robot and the target whose points are "
                                           "taken as their own bodies and cleared", "m", lo=0.0, hi=1.0)


@dataclass(frozen=True, slots=True)
class GridSpec:
    """A square grid centred on the target. Cell (ix, iy) covers target-frame x in
    [ix * res - half, (ix + 1) * res - half), and likewise y; arrays are indexed [ix, iy]."""

    cells: int
    resolution: float

    @staticmethod
    def from_config(cfg: TargetMapConfig) -> GridSpec:
        return GridSpec(int(round(cfg.size / cfg.resolution)), cfg.resolution)

    @property
    def half(self) -> float:
        return 0.5 * self.cells * self.resolution

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(cells, cells) target-frame x and y of every cell centre."""
        c = (np.arange(self.cells) + 0.5) * self.resolution - self.half
        return np.meshgrid(c, c, indexing="ij")

    def flat_index(self, points: np.ndarray) -> np.ndarray:
        """Flat cell index of each (N, 2) target-frame point, -1 where it falls outside the grid."""
        ij = np.floor((np.asarray(points) + self.half) / self.resolution).astype(np.int64)
        inside = (ij >= 0).all(axis=1) & (ij < self.cells).all(axis=1)
        return np.where(inside, ij[:, 0] * self.cells + ij[:, 1], -1)

    def flat_to_xy(self, flat: np.ndarray) -> np.ndarray:
        """(K,) flat indices -> (K, 2) target-frame cell centres."""
        flat = np.asarray(flat, dtype=np.int64)
        ij = np.stack([flat // self.cells, flat % self.cells], axis=-1)
        return (ij + 0.5) * self.resolution - self.half


@dataclass(frozen=True, slots=True)
class _Frame:
    stamp: float
    points: np.ndarray  # (M, 2) fleet frame


class TargetMap:
    """Occupancy in [0, 1] around the target: 1 for points seen now, fading to 0 over `trail_time`."""

    def __init__(self, cfg: TargetMapConfig) -> None:
        self.cfg = cfg
        self.grid = GridSpec.from_config(cfg)
        self._frames: list[_Frame] = []
        # Points farther than this from the target when stored can never land in the grid during their trail
        # unless the target walks faster than 5 m/s.
        self._keep_radius = self.grid.half * math.sqrt(2.0) + 5.0 * cfg.trail_time

    def add(self, stamp: float, points: np.ndarray, robot_xy: np.ndarray, robot_radius: float,
            target_xy: np.ndarray, target_radius: float) -> None:
        """Store one frame of fleet-frame points observed at `stamp`, minus the bodies of the robots
        (`robot_xy` (R, 2), all of `robot_radius`) and of the target."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        d_target = np.hypot(pts[:, 0] - target_xy[0], pts[:, 1] - target_xy[1])
        keep = (d_target > target_radius + self.cfg.body_clear_margin) & (d_target < self._keep_radius)
        pts = pts[keep]
        robot_xy = np.asarray(robot_xy, dtype=np.float64).reshape(-1, 2)
        if len(robot_xy) and len(pts):
            d_robot, _ = cKDTree(robot_xy).query(pts, distance_upper_bound=robot_radius
                                                  + self.cfg.body_clear_margin)
            pts = pts[~np.isfinite(d_robot)]
        self._frames.append(_Frame(float(stamp), pts))

    def occupancy(self, target_pose: Pose2D, now: float) -> np.ndarray:
        """(cells, cells) float32 occupancy in the frame of `target_pose`. Forgets frames past their trail."""
        horizon = self.cfg.trail_time
        self._frames = [f for f in self._frames if now - f.stamp <= horizon]
        occ = np.zeros(self.grid.cells * self.grid.cells, dtype=np.float32)
        to_target = target_pose.inverse()
        # Oldest first, so that a newer (heavier) mark overwrites an older one in its cell: a per-cell max.
        for frame in sorted(self._frames, key=lambda f: f.stamp):
            if not len(frame.points):
                continue
            weight = 1.0 if horizon == 0.0 else min(1.0, 1.0 - (now - frame.stamp) / horizon)
            idx = self.grid.flat_index(to_target.apply(frame.points))
            occ[idx[idx >= 0]] = max(weight, np.float32(1e-3))
        return occ.reshape(self.grid.cells, self.grid.cells)
