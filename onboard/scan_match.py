"""Heading correction from the lidar: each scan is matched to a keyframe scan, and the odometry's heading is
turned by what the match finds (wheel odometry drifts in heading; decision record 0004).

The match is point-to-line ICP (Censi 2008's metric; nearest neighbours from scipy's cKDTree, each keyframe
point's line through its neighbours in beam order, damped Gauss-Newton on rotation and shift), trimmed: only
the `keep` fraction of the best-fitting pairs counts, and none farther apart than `max_pair_distance`, so
pedestrians who moved between the two scans do not pull on it.

Only the rotation is applied, about the robot: along a corridor the translation is not observable, while the
walls' directions always fix the heading. A match is used only when enough pairs fit (`min_pairs`,
`max_rms`) and its rotation is small (`max_rotation`); a bad match leaves the odometry as it was. The
keyframe is the last corrected scan that lay `keyframe_distance` or `keyframe_angle` from the one before.

`iterations` Gauss-Newton steps per scan, `keyframe_iterations` for a scan that becomes the keyframe: what
one match leaves the next takes up, but a keyframe's error is handed on to every match against it (decision
record 0005 has the measurements).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from msgs.config import param
from msgs.geometry import Pose2D

_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


@dataclass(frozen=True, slots=True)
class ScanMatchConfig:
    enabled: bool = param(True, "correct the odometry's heading by matching scans")
    iterations: int = param(
        2, "ICP iterations per scan, at most (what one scan's match leaves, the next one's takes up)", lo=1,
        hi=100,
    )
    keyframe_iterations: int = param(
        4, "ICP iterations, at most, for a scan that becomes the keyframe (its match's error is handed on to "
        "every match against it)", lo=1, hi=100,
    )
    tolerance: float = param(
        1e-4, "iterations stop once a step turns less than this (rad) and shifts less (m)", lo=0.0, hi=0.1
    )
    keep: float = param(0.8, "fraction of the closest pairs an iteration fits (trimmed ICP)", lo=0.1, hi=1.0)
    max_pair_distance: float = param(
        0.3, "pairs farther apart than this are not fitted", "m", lo=0.01, hi=5.0
    )
    min_pairs: int = param(60, "a match needs at least this many fitted pairs", lo=3, hi=10000)
    max_rms: float = param(
        0.05,
        "a match whose fitted pairs are farther apart (rms) than this is not used",
        "m",
        lo=0.001,
        hi=1.0,
    )
    max_rotation: float = param(
        0.05, "a match that turns the heading by more than this is not used", "rad", lo=0.001, hi=1.0
    )
    keyframe_distance: float = param(
        2.0, "a new keyframe after the robot moved this far from the last", "m", lo=0.0, hi=10.0
    )
    keyframe_angle: float = param(1.0, "or turned this much", "rad", lo=0.0, hi=math.pi)
    max_neighbour_gap: float = param(
        0.3, "a keyframe return whose neighbours in beam order lie farther than this has no line", "m",
        lo=0.01, hi=5.0,
    )
    damping: float = param(
        1e-3, "Levenberg damping of each Gauss-Newton step: holds the shift along a corridor, which no "
        "wall constrains", lo=0.0, hi=10.0,
    )
    max_range: float = param(
        10.0, "returns farther than this are not matched (range noise, sparse walls)", "m", lo=0.1, hi=100.0
    )


@dataclass(frozen=True, slots=True)
class Match:
    rotation: float  # rad, to turn the scan (and the robot) about the robot's position
    pairs: int
    rms: float


class ScanMatcher:
    """`correct(points, robot)`: odom-frame points of one scan and the robot's (x, y, theta) when it was
    taken; returns the accepted `Match` (None: no keyframe yet, or the match was not good enough)."""

    def __init__(self, cfg: ScanMatchConfig) -> None:
        self.cfg = cfg
        self._tree: cKDTree | None = None
        self._normals = np.zeros((0, 2))
        self._key_pose: np.ndarray | None = None
        self.accepted = 0
        self.rejected = 0

    def correct(self, points: np.ndarray, robot: np.ndarray) -> Match | None:
        c = self.cfg
        if not c.enabled:
            return None
        robot = np.asarray(robot, dtype=np.float64)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(pts).all():
            pts = pts[np.isfinite(pts).all(axis=1)]
        local = pts - robot[:2]  # about the robot: the rotation applied is the fitted one
        near = np.hypot(local[:, 0], local[:, 1]) <= c.max_range
        if not near.all():
            local = local[near]
        if self._tree is None:
            self._keyframe(local, robot)
            return None
        match = self._icp(local, robot)
        if match is None:
            self.rejected += 1
            if self._moved(robot):
                self._keyframe(local, robot)
            return None
        self.accepted += 1
        turned = robot.copy()
        turned[2] += match.rotation
        if self._moved(turned):
            self._keyframe(Pose2D(0.0, 0.0, match.rotation).apply(local), turned)
        return match

    def _moved(self, robot: np.ndarray, turn: float = 0.0) -> bool:
        """Whether `robot`, its heading turned by `turn`, lies far enough from the keyframe for a new one."""
        k = self._key_pose
        return (
            math.hypot(robot[0] - k[0], robot[1] - k[1]) >= self.cfg.keyframe_distance
            or abs(math.remainder(robot[2] + turn - k[2], 2.0 * math.pi)) >= self.cfg.keyframe_angle
        )

    def _keyframe(self, local: np.ndarray, robot: np.ndarray) -> None:
        """Keep the scan (beam order; `local` is about `robot`'s position) in the odom frame as the reference,
        each return with the unit normal of the line through its two neighbours."""
        pts = local + robot[:2]
        if len(pts) < 3:
            return
        step = np.diff(pts, axis=0)
        gap = np.hypot(step[:, 0], step[:, 1])
        tangent = pts[2:] - pts[:-2]
        length = np.hypot(tangent[:, 0], tangent[:, 1])
        ok = (gap[:-1] <= self.cfg.max_neighbour_gap) & (gap[1:] <= self.cfg.max_neighbour_gap) & (length > 0)
        if ok.sum() < self.cfg.min_pairs:
            return
        self._tree = cKDTree(pts[1:-1][ok])
        self._normals = np.stack([-tangent[ok, 1], tangent[ok, 0]], axis=-1) / length[ok, None]
        self._key_pose = robot.copy()

    def _icp(self, local: np.ndarray, robot: np.ndarray) -> Match | None:
        c = self.cfg
        if len(local) < c.min_pairs:
            return None
        tree, normals = self._tree, self._normals
        data = tree.data
        lx, ly = local[:, 0], local[:, 1]
        rx, ry = robot[0], robot[1]
        angle, sx, sy = 0.0, 0.0, 0.0
        residual = np.zeros(0)
        # the scan turned about the robot, and moved into the odom frame, written in place each iteration:
        # Pose2D(0, 0, angle).apply(local) + robot + shift, the same numbers without the temporaries
        turned = np.empty_like(local)
        moved = np.empty_like(local)
        tx, ty, mx, my = turned[:, 0], turned[:, 1], moved[:, 0], moved[:, 1]
        for it in range(max(c.iterations, c.keyframe_iterations)):
            if it == c.iterations and not self._moved(robot, angle):
                break  # the further iterations are for a scan that becomes the keyframe
            ca, sa = math.cos(angle), math.sin(angle)
            np.multiply(lx, ca, out=tx)
            tx -= sa * ly
            np.multiply(lx, sa, out=ty)
            ty += ca * ly
            np.add(tx, rx, out=mx)
            mx += sx
            np.add(ty, ry, out=my)
            my += sy
            d, j = tree.query(moved, distance_upper_bound=c.max_pair_distance)
            pick = np.flatnonzero(d < math.inf)
            if len(pick) < c.min_pairs:
                return None
            j = j[pick]
            n = normals[j]
            r = np.einsum("ij,ij->i", moved[pick] - data[j], n)
            size = np.abs(r)
            k = max(int(c.keep * len(size)) - 1, 0)
            fit = np.flatnonzero(size <= np.partition(size, k)[k])
            n, r, arm = n[fit], r[fit], turned[pick[fit]]
            # d(residual) / d(angle, shift): the normal against the point's arm turned by 90 degrees, and n
            jac = np.empty((len(fit), 3))
            jac[:, 0] = n[:, 1] * arm[:, 0] - n[:, 0] * arm[:, 1]
            jac[:, 1:] = n
            s0, s1, s2 = np.linalg.solve(jac.T @ jac + c.damping * len(r) * _EYE3, -jac.T @ r).tolist()
            angle += s0
            sx += s1
            sy += s2
            residual = r
            if abs(s0) < c.tolerance and abs(s1) + abs(s2) < c.tolerance:
                break
        rms = float(np.sqrt(np.mean(residual**2)))
        good = math.isfinite(angle) and len(residual) >= c.min_pairs and rms <= c.max_rms  # False on NaN
        if not good or abs(angle) > c.max_rotation:
            return None
        return Match(angle, len(residual), rms)
