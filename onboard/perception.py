"""Lidar scan -> points -> egocentric occupancy grids, and the ego-motion-compensated map stack.

The paper (III-A): 'Sequential obstacle maps are stacked by being transformed into the current frame based on
the odometry, so that the static obstacles in scans are overlaid together, while the dynamic obstacles are
highlighted.' The stack keeps each scan's *points* in the odom frame and rasterises all K of them in the
current
base_link frame every cycle: one exact rigid transform per point, no resampling blur from warping old grids.
"""

from __future__ import annotations

import functools
import math
from collections import deque

import numpy as np

from msgs.geometry import Pose2D
from msgs.messages import LaserScan
from onboard.observation import ObservationSpec


def valid_returns(scan: LaserScan) -> tuple[np.ndarray, np.ndarray]:
    """(angles, ranges) of the beams with a finite return inside [range_min, range_max]."""
    ok = beam_mask(scan)
    a = scan.angle_min + scan.angle_increment * np.arange(ok.size)
    return a[ok], np.asarray(scan.ranges, dtype=np.float64)[ok]


def beam_mask(scan: LaserScan) -> np.ndarray:
    r = np.asarray(scan.ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)


@functools.lru_cache(maxsize=16)
def beam_directions(angle_min: float, angle_increment: float, beams: int) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) of every beam's angle, read-only: a lidar's beam angles never change, so one robot computes
    them once instead of every scan."""
    a = angle_min + angle_increment * np.arange(beams)
    cos, sin = np.cos(a), np.sin(a)
    cos.flags.writeable = sin.flags.writeable = False
    return cos, sin


def beams_in_base(scan: LaserScan, mount: Pose2D) -> np.ndarray:
    """(beams, 2) every beam's return in base_link, NaN rows for invalid beams (the beam order kept).

    `beam_mask` and `mount.apply` written out (the same arithmetic, in the same order): their per-call set-up
    (a second conversion of the ranges, an error-state context, the stacked laser-frame points) was most of
    this function's time at 360 beams."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)  # comparing NaN warns of nothing
    cos_a, sin_a = beam_directions(float(scan.angle_min), float(scan.angle_increment), ok.size)
    r = np.where(ok, r, np.nan)
    x, y = r * cos_a, r * sin_a
    c, s = math.cos(mount.theta), math.sin(mount.theta)
    out = np.empty((r.size, 2))
    out[:, 0] = mount.x + c * x - s * y
    out[:, 1] = mount.y + s * x + c * y
    return out


def scan_to_points(scan: LaserScan, mount: Pose2D) -> np.ndarray:
    """(N, 2) valid returns in base_link: the laser frame taken through the lidar's mounting pose."""
    a, r = valid_returns(scan)
    return mount.apply(np.stack([r * np.cos(a), r * np.sin(a)], axis=-1))


def base_to_odom(base: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(beams, 2) base_link points -> odom, through the robot pose (3,) or one pose per beam (beams, 3)."""
    p = np.asarray(poses, dtype=np.float64)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    return np.stack(
        [p[..., 0] + c * base[:, 0] - s * base[:, 1], p[..., 1] + s * base[:, 0] + c * base[:, 1]], axis=-1
    )


def beams_to_odom(scan: LaserScan, mount: Pose2D, poses: np.ndarray) -> np.ndarray:
    """(beams, 2) every beam's return in the odom frame, NaN rows for invalid beams (the segmentation needs
    the
    beam order). `poses` is the robot pose (3,) at scan.stamp, or (beams, 3), one per beam
    (stamp + i * time_increment), which undoes the robot's motion during one revolution."""
    return base_to_odom(beams_in_base(scan, mount), poses)


def rasterize(points: np.ndarray, spec: ObservationSpec) -> np.ndarray:
    """(..., N, 2) base_link points (NaN rows ignored) -> (..., H, W) float32 occupancy (1 where hit).

    One np.bincount over flat cell indices for the whole batch: no Python loop over points or frames.
    """
    pts = np.asarray(points, dtype=np.float64)
    batch = pts.shape[:-2]
    n_cells = spec.grid_h * spec.grid_w
    flat = pts.reshape(-1, pts.shape[-2], 2)
    with np.errstate(invalid="ignore"):
        i = np.floor((flat[..., 0] - spec.x_min) / spec.resolution)
        j = np.floor((flat[..., 1] - spec.y_min) / spec.resolution)
        inside = (i >= 0) & (i < spec.grid_h) & (j >= 0) & (j < spec.grid_w)
    b = np.broadcast_to(np.arange(flat.shape[0])[:, None], inside.shape)
    idx = b[inside] * n_cells + i[inside].astype(np.int64) * spec.grid_w + j[inside].astype(np.int64)
    counts = np.bincount(idx, minlength=flat.shape[0] * n_cells)
    return (counts > 0).astype(np.float32).reshape(*batch, spec.grid_h, spec.grid_w)


def body_axes(points_odom: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`to_body` as its x and y arrays (..., N), for callers that use the axes apart (no stacking)."""
    p = np.asarray(pose, dtype=np.float64)
    c, s = np.cos(p[..., 2])[..., None], np.sin(p[..., 2])[..., None]
    dx = points_odom[..., 0] - p[..., 0, None]
    dy = points_odom[..., 1] - p[..., 1, None]
    return c * dx + s * dy, -s * dx + c * dy


def to_body(points_odom: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(..., N, 2) odom-frame points -> the body frame of `pose` (..., 3) (x, y, theta in odom)."""
    return np.stack(body_axes(points_odom, pose), axis=-1)


def stack_grids(points_odom: np.ndarray, pose: np.ndarray, spec: ObservationSpec) -> np.ndarray:
    """(..., K, N, 2) odom-frame points of the last K scans (NaN-padded, oldest first) and the current pose
    (..., 3) -> (..., K, H, W) grids, all in the current base_link frame. Vectorised over any batch shape, so
    the trainer can build a whole batch of robots in one call."""
    p = np.asarray(pose, dtype=np.float64)[..., None, :]  # broadcast over K
    return rasterize(to_body(np.asarray(points_odom, dtype=np.float64), p), spec)


class MapStack:
    """The last K scans as odom-frame points. Until K scans have arrived, the oldest one fills the gaps."""

    def __init__(self, spec: ObservationSpec) -> None:
        self.spec = spec
        self._scans: deque[np.ndarray] = deque(maxlen=spec.frames)
        self._stacked: tuple[np.ndarray, np.ndarray] | None = None  # (points, frame row offset) until an add

    def __len__(self) -> int:
        return len(self._scans)

    def add(self, points_odom: np.ndarray) -> None:
        pts = np.asarray(points_odom, dtype=np.float64).reshape(-1, 2)
        self._scans.append(pts[~np.isnan(pts).any(axis=1)])  # NaN rows never mark a cell
        self._stacked = None

    def grids(self, pose: np.ndarray) -> np.ndarray:
        """(K, H, W) occupancy in the base_link frame of `pose` (x, y, theta in odom); zeros when empty.

        `stack_grids` cell for cell, on the K frames' valid points concatenated (one transform and one
        scatter for the stack, no NaN padding to a common length)."""
        spec = self.spec
        grid = np.zeros(spec.frames * spec.grid_h * spec.grid_w, dtype=np.float32)
        if self._scans:
            if self._stacked is None:
                frames = [self._scans[0]] * (spec.frames - len(self._scans)) + list(self._scans)
                offset = np.repeat(np.arange(spec.frames) * spec.grid_h, [len(f) for f in frames])
                self._stacked = np.concatenate(frames), offset
            pts, offset = self._stacked
            bx, by = body_axes(pts, pose)
            i = np.floor((bx - spec.x_min) / spec.resolution)
            j = np.floor((by - spec.y_min) / spec.resolution)
            inside = (i >= 0) & (i < spec.grid_h) & (j >= 0) & (j < spec.grid_w)
            cell = (offset[inside] + i[inside].astype(np.int64)) * spec.grid_w
            grid[cell + j[inside].astype(np.int64)] = 1.0
        return grid.reshape(spec.frames, spec.grid_h, spec.grid_w)
