"""Which places some robot's lidar has actually seen to be free.

A scan's points mark obstacle surfaces only; space behind a wall looks as empty as the corridor in front of
it, and at grazing incidence the hits along a wall are so sparse that a distance transform leaks through the
gaps. A goal must therefore lie where a ray went past it: closer to some robot than that robot's scan
reaches in the goal's direction. Each robot's scan is reduced to a range profile over angular bins; a bin's
reach is the shortest range within `NEIGHBOURS` bins either side. Two bins (4 degrees at 180 bins) is one
spacing of a report's decimated scan (90 points per revolution): with only the adjacent bins, the empty bin
between two reported beams took the far one's range, and one long return next to a dropped beam (1 % of
beams) opened a window through a wall. Through such a window the formation once chose goals 2 m inside the
solid wall of `corridor` (fast fleet, seed 42, a grazing return 5.5 m off a drifting robot)."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

NEIGHBOURS = 2  # bins either side of a direction whose returns bound how far a scan saw in it
_BLOCK = 20_000  # points x robots that seen_free checks in one pass, once the nearest robot has left few


class ScanProfiles:
    """Range profiles of N robots' scans: (N, bins) metres, inf where a bin had no return (open space)."""

    def __init__(self, origins: np.ndarray, reach: np.ndarray) -> None:
        self.origins = origins
        self.reach = reach
        # np.hypot takes some 13 ns a point (no SIMD): a squared distance below reach^2 (1 - 1e-9) is in
        # reach, above reach^2 (1 + 1e-9) is not, as np.hypot would have it; np.hypot judges the rest.
        reach2 = reach * reach
        self._sure_in, self._sure_out = reach2 * (1.0 - 1e-9), reach2 * (1.0 + 1e-9)

    @staticmethod
    def from_scans(origins: np.ndarray, scans: list[np.ndarray], bins: int = 180) -> ScanProfiles:
        """`origins` (N, 2) robot positions and their scans' (M_i, 2) points, all in one frame."""
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        ranges = np.full((len(origins), bins), np.inf)
        scans = [np.asarray(pts).reshape(-1, 2) for pts in scans]
        counts = [len(pts) for pts in scans]
        if sum(counts):
            # All robots' points at once: each less its own robot's origin, binned into its robot's row.
            d = np.concatenate(scans, dtype=np.float64) - np.repeat(origins, counts, axis=0)
            dx, dy = d[:, 0], d[:, 1]
            row = np.repeat(np.arange(len(origins)) * bins, counts)
            np.minimum.at(ranges.ravel(), row + _bin(np.arctan2(dy, dx), bins), np.hypot(dx, dy))
        reach = ndimage.minimum_filter1d(ranges, size=2 * NEIGHBOURS + 1, axis=1, mode="wrap")
        return ScanProfiles(origins, reach)

    def seen_free(self, xy: np.ndarray) -> np.ndarray:
        """(K,) whether each (K, 2) point is nearer some robot than its scan reaches in that direction."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        seen = np.zeros(len(xy), dtype=bool)
        if not len(xy):
            return seen
        bins = self.reach.shape[1]
        # Contiguous columns, shrunk to the points still unseen after each robot: no (K, 2) gather per robot.
        x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
        # Nearest robots first: they see most of the points, and each later robot checks only the rest.
        order = np.argsort(np.hypot(self.origins[:, 0] - x.mean(), self.origins[:, 1] - y.mean()))
        todo = np.arange(len(xy))
        for k, i in enumerate(order):
            rest = order[k:]
            if k and len(todo) * len(rest) <= _BLOCK:
                # The few points left against all robots left at once: the same test, one pass.
                dx, dy = x[:, None] - self.origins[rest, 0], y[:, None] - self.origins[rest, 1]
                hit = self._within(dx, dy, rest[None, :], _bin(np.arctan2(dy, dx), bins)).any(axis=1)
                seen[todo[hit]] = True
                break
            dx, dy = x - self.origins[i, 0], y - self.origins[i, 1]
            hit = self._within(dx, dy, i, _bin(np.arctan2(dy, dx), bins))
            seen[todo[hit]] = True
            missed = ~hit
            todo, x, y = todo[missed], x[missed], y[missed]
            if not len(todo):
                break
        return seen


    def _within(self, dx: np.ndarray, dy: np.ndarray, robot, b: np.ndarray) -> np.ndarray:
        """np.hypot(dx, dy) < reach[robot, b], elementwise (robot and b broadcast with dx)."""
        d2 = dx * dx + dy * dy
        inside = d2 < self._sure_in[robot, b]
        unsure = ~inside & (d2 <= self._sure_out[robot, b])
        if unsure.any():
            robot = np.broadcast_to(robot, d2.shape)[unsure]
            inside[unsure] = np.hypot(dx[unsure], dy[unsure]) < self.reach[robot, b[unsure]]
        return inside


def _bin(angle: np.ndarray, bins: int) -> np.ndarray:
    return np.floor((angle + math.pi) * (bins / (2.0 * math.pi))).astype(np.int64) % bins
