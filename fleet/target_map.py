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
        points = np.asarray(points)
        return self.flat_index_xy(points[:, 0], points[:, 1])

    def flat_index_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """`flat_index` of points given as their (N,) x and y."""
        i = np.floor((x + self.half) / self.resolution)
        j = np.floor((y + self.half) / self.resolution)
        inside = (i >= 0) & (i < self.cells) & (j >= 0) & (j < self.cells)
        out = np.full(len(i), -1, dtype=np.int64)
        out[inside] = i[inside].astype(np.int64) * self.cells + j[inside].astype(np.int64)
        return out

    def inside_index_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The flat indices of those of the points (x, y) that fall inside the grid, in their order."""
        i = np.floor((x + self.half) / self.resolution)
        j = np.floor((y + self.half) / self.resolution)
        inside = (i >= 0) & (i < self.cells) & (j >= 0) & (j < self.cells)
        return i[inside].astype(np.int64) * self.cells + j[inside].astype(np.int64)

    def flat_to_xy(self, flat: np.ndarray) -> np.ndarray:
        """(K,) flat indices -> (K, 2) target-frame cell centres."""
        flat = np.asarray(flat, dtype=np.int64)
        ij = np.stack([flat // self.cells, flat % self.cells], axis=-1)
        return (ij + 0.5) * self.resolution - self.half


@dataclass(frozen=True, slots=True)
class _Frame:
    stamp: float
    x: np.ndarray  # (M,) fleet frame, contiguous: each plan re-projects every point of every frame
    y: np.ndarray  # (M,)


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
        x, y = pts[:, 0], pts[:, 1]
        finite = np.isfinite(x) & np.isfinite(y)
        if not finite.all():
            x, y = x[finite], y[finite]
        keep = _between(x - target_xy[0], y - target_xy[1], target_radius + self.cfg.body_clear_margin,
                        self._keep_radius)
        x, y = x[keep], y[keep]
        robot_xy = np.asarray(robot_xy, dtype=np.float64).reshape(-1, 2)
        bound = robot_radius + self.cfg.body_clear_margin
        if len(robot_xy) and len(x) and bound > 0.0:  # (no point lies strictly within 0 m of a robot)
            # Only points near some robot can be its body: the tree is asked about those alone (it answers
            # each point on its own, so the others would all have come back as no robot in reach).
            near = np.flatnonzero(_near(x, y, robot_xy, bound))
            d_robot, _ = cKDTree(robot_xy).query(np.stack([x[near], y[near]], axis=1),
                                                 distance_upper_bound=bound)
            body = near[np.isfinite(d_robot)]
            if len(body):
                keep = np.ones(len(x), dtype=bool)
                keep[body] = False
                x, y = x[keep], y[keep]
        self._frames.append(_Frame(float(stamp), np.ascontiguousarray(x), np.ascontiguousarray(y)))

    def occupancy(self, target_pose: Pose2D, now: float) -> np.ndarray:
        """(cells, cells) float32 occupancy in the frame of `target_pose`. Forgets frames past their trail."""
        horizon = self.cfg.trail_time
        self._frames = [f for f in self._frames if now - f.stamp <= horizon]
        occ = np.zeros(self.grid.cells * self.grid.cells, dtype=np.float32)
        to_target = target_pose.inverse()
        # Pose2D.apply's arithmetic, on the frames' coordinate columns
        ox, oy, c, s = to_target.x, to_target.y, math.cos(to_target.theta), math.sin(to_target.theta)
        # Oldest first, so that a newer (heavier) mark overwrites an older one in its cell: a per-cell max.
        for frame in sorted(self._frames, key=lambda f: f.stamp):
            if not len(frame.x):
                continue
            weight = 1.0 if horizon == 0.0 else min(1.0, 1.0 - (now - frame.stamp) / horizon)
            idx = self.grid.inside_index_xy(ox + c * frame.x - s * frame.y, oy + s * frame.x + c * frame.y)
            occ[idx] = max(weight, np.float32(1e-3))
        return occ.reshape(self.grid.cells, self.grid.cells)


def _near(x: np.ndarray, y: np.ndarray, centres: np.ndarray, reach: float) -> np.ndarray:
    """(N,) bool, a superset of the points (x, y) within `reach` of some of the (R, 2) centres: those in the
    square cell (side a hair over `reach`) of some centre or in one of its eight neighbours."""
    cell = 1.001 * reach
    ci = np.floor(centres / cell)
    lo = ci.min(axis=0) - 1.0
    span = ci.max(axis=0) + 2.0 - lo
    if not np.isfinite(span).all() or span[0] * span[1] > 4e6:  # robots kilometres apart: ask about all
        return np.ones(len(x), dtype=bool)
    span = span.astype(np.int64)
    table = np.zeros(span, dtype=bool)
    i, j = (ci - lo).astype(np.int64).T
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            table[i + di, j + dj] = True
    i, j = np.floor(x / cell) - lo[0], np.floor(y / cell) - lo[1]
    inside = (i >= 0) & (i < span[0]) & (j >= 0) & (j < span[1])
    near = np.zeros(len(x), dtype=bool)
    near[inside] = table[i[inside].astype(np.int64), j[inside].astype(np.int64)]
    return near


# Relative margin within which a squared distance cannot tell np.hypot's verdict: it is off by a few units
# in the last place (1e-16), np.hypot by one.
_UNSURE = 1e-9


def _between(dx: np.ndarray, dy: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(N,) np.hypot(dx, dy) > lo and < hi, as np.hypot decides it (it takes some 13 ns a point, no SIMD):
    the squared distance settles every point but those within a relative 1e-9 of a bound, and np.hypot
    judges those few."""
    d2 = dx * dx + dy * dy
    hi2 = hi * hi
    out = d2 < hi2 * (1.0 - _UNSURE)
    unsure = (d2 >= hi2 * (1.0 - _UNSURE)) & (d2 <= hi2 * (1.0 + _UNSURE))
    if lo >= 0.0:
        lo2 = lo * lo
        out &= d2 > lo2 * (1.0 + _UNSURE)
        unsure |= (d2 >= lo2 * (1.0 - _UNSURE)) & (d2 <= lo2 * (1.0 + _UNSURE))
    if unsure.any():
        d = np.hypot(dx[unsure], dy[unsure])
        out[unsure] = (d > lo) & (d < hi)
    return out
