"""Formation points to robots: minimum total squared distance (scipy.optimize.linear_sum_assignment), a
hysteresis bonus for keeping last plan's slot, then local swaps that remove crossing paths (paper: "partial
adjustment can be done locally to avoid path crossings").

Why squared: robots in a file behind points in a file (a corridor) have the same total distance under every
assignment, so the plain sum cannot tell the robot at the front from the one at the back, and the hysteresis
bonus kept whatever slots they had: in the fast fleet (`corridor` seed 18) the last robot in the hall held
the slot next to the target while the robot at the front was sent to the slot 2.3 m behind it, and the team
fell out of the following band. Squared distance sends the front robot to the front point (swapping robots
a < b between points p < q costs 2 (b - a)(q - p) more), and straight paths to the minimum-squared
assignment keep the robots apart (Turpin, Michael and Kumar, "CAPT", 2014). The swaps take back any
crossing that the bonus made."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from msgs.config import param


@dataclass(frozen=True, slots=True)
class AssignmentConfig:
    keep_bonus: float = param(0.5, "squared distance a robot may save by giving up its last slot before it "
                                   "does (hysteresis)", "m^2", lo=0.0, hi=100.0)
    keep_radius: float = param(0.5, "a point this close to a robot's last slot counts as that slot", "m",
                               lo=0.0, hi=10.0)


def keep_bonus(previous: list[np.ndarray | None], points: np.ndarray, cfg: AssignmentConfig) -> np.ndarray:
    """(N, M) bonus: cfg.keep_bonus where point j lies within keep_radius of robot i's last slot (any frame,
    as long as both are in the same one)."""
    bonus = np.zeros((len(previous), len(points)))
    rows = [i for i, slot in enumerate(previous) if slot is not None]
    if rows and len(points):
        slots = np.array([previous[i] for i in rows], dtype=np.float64).reshape(-1, 2)
        near = np.hypot(points[None, :, 0] - slots[:, None, 0], points[None, :, 1] - slots[:, None, 1])
        bonus[rows] = np.where(near <= cfg.keep_radius, cfg.keep_bonus, 0.0)
    return bonus


def assign(robots: np.ndarray, points: np.ndarray, bonus: np.ndarray | None = None) -> np.ndarray:
    """(N,) index into `points` for each of the (N, 2) `robots`; -1: left without a point (M < N)."""
    robots = np.asarray(robots, dtype=np.float64).reshape(-1, 2)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(robots), -1, dtype=np.int64)
    if not len(robots) or not len(points):
        return out
    cost = cdist(robots, points, "sqeuclidean")
    if bonus is not None:
        cost = cost - bonus
    rows, cols = linear_sum_assignment(cost)
    out[rows] = cols
    return uncross(robots, points, out)


def uncross(robots: np.ndarray, points: np.ndarray, assignment: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Remove crossing paths, one swap of two robots' goals at a time, until none cross:
    - first a swap that costs no squared distance and leaves fewer crossings: where the minimum-squared
      assignment is not unique (robots or points in symmetric places), linear_sum_assignment may return a
      crossing optimum beside one that does not cross (hypothesis found one);
    - else the crossing pair whose swap shortens the total path most (each such swap shortens it, by the
      triangle inequality), which may cost squared distance.

    A swap changes two paths only, so what each swap of two crossing paths gains and which swaps are free
    are kept as (W, W) tables over the W assigned robots (`_Paths`) and updated in those two rows and
    columns: a swap costs O(W), not a pass over all W^2 / 2 pairs (at 100 robots the bench's plans take some
    70 swaps each, and the passes were 90 % of the plan's time). Ties go to the first pair in
    np.triu_indices order, as in a scan over all pairs."""
    out = assignment.copy()
    who = np.flatnonzero(out >= 0)
    w = len(who)
    if w < 2:
        return out
    paths = _Paths(robots[who], points, out[who], tol)
    for _ in range(w * w + 1):
        best = int(np.argmax(paths.gain))  # the first pair of the largest gain, -inf when none cross
        gain = paths.gain.flat[best]
        if gain == -np.inf:
            break
        k = paths.free_uncrossing_swap()
        if k is None:
            if gain < -tol:
                break
            k = divmod(best, w)
        paths.swap(*k)
    out[who] = paths.col
    return out


class _Paths:
    """W robots' straight paths to their points, with the (W, W) tables that a swap of two robots' points
    changes in their rows and columns only: `gain` (for i < j whose paths cross, how much shorter the two
    paths are swapped; -inf elsewhere) and `free` (swapping the points of i and j keeps the squared total,
    within tol; symmetric, True on the diagonal).

    Every entry is computed with the operations, in the order, of a pass over the pairs (i < j) with
    `segments_cross` and `np.linalg.norm`, so the same swaps are chosen to the last bit."""

    def __init__(self, robots: np.ndarray, points: np.ndarray, col: np.ndarray, tol: float) -> None:
        w = len(robots)
        self.tol = tol
        self.col = col.copy()
        # [robot; point] x and y of every path, (2, W) each: the rows of the tables take both ends at once
        self.ends_x = np.stack([robots[:, 0], points[self.col, 0]])
        self.ends_y = np.stack([robots[:, 1], points[self.col, 1]])
        self.rx, self.ry = self.ends_x[0], self.ends_y[0]  # views
        self.qx, self.qy = self.ends_x[1], self.ends_y[1]
        self.vx, self.vy = self.qx - self.rx, self.qy - self.ry  # each path's direction
        self.dist = _norm(points[None, :, :] - robots[:, None, :])  # (W, M) robot i to point c
        self.own = self.dist[np.arange(w), self.col]
        self.gain = np.full((w, w), -np.inf)
        self.free = np.ones((w, w), dtype=bool)
        self._update(np.arange(w))

    def crossings(self) -> int:
        return int(np.count_nonzero(np.isfinite(self.gain)))

    def swap(self, a: int, b: int) -> None:
        # element by element: two elements each, cheaper than fancy indexing
        for x in (self.col, self.qx, self.qy):
            x[a], x[b] = x[b], x[a]
        for i in (a, b):
            self.vx[i] = self.qx[i] - self.rx[i]
            self.vy[i] = self.qy[i] - self.ry[i]
            self.own[i] = self.dist[i, self.col[i]]
        self._update(np.array((a, b)))

    def _update(self, s: np.ndarray) -> None:
        """Rows and columns `s` of the tables, from the current paths."""
        rx, ry, qx, qy, vx, vy = self.rx, self.ry, self.qx, self.qy, self.vx, self.vy
        ux, uy = vx[s, None], vy[s, None]
        # segments_cross(a = path s, b = path j): j's ends about s's line (o1, o2), s's ends about j's line
        # (o3, o4). o1 and o2 are taken with r_s - r_j and r_s - q_j, which negates both exactly (IEEE
        # rounding is symmetric) and leaves their product as it was.
        from_x = rx[s, None] - self.ends_x[:, None, :]  # (2, S, W): r_s - r_j, r_s - q_j
        from_y = ry[s, None] - self.ends_y[:, None, :]
        o12 = ux * from_y - uy * from_x
        to_x = self.ends_x[:, s, None] - rx  # (2, S, W): r_s - r_j, q_s - r_j
        to_y = self.ends_y[:, s, None] - ry
        o34 = vx * to_y - vy * to_x
        cross = (o12[0] * o12[1] < 0.0) & (o34[0] * o34[1] < 0.0)  # (S, W)
        # a swap of s and j changes the squared total by 2 (q_s - q_j).(r_s - r_j)
        free = np.abs(2.0 * ((qx[s, None] - qx) * from_x[0] + (qy[s, None] - qy) * from_y[0])) <= self.tol
        self.free[s] = free
        self.free[:, s] = free.T
        own, dist, col = self.own, self.dist, self.col
        if len(s) == len(self.gain):  # every row: the pairs i < j, -inf below the diagonal
            both = own[s, None] + own  # own[s] + own[j] = own[j] + own[s] exactly
            as_first = both - dist[s[:, None], col] - dist[:, col[s]].T  # pair (s, j), s < j
            self.gain = np.where(np.triu(cross, k=1), as_first, -np.inf)
            return
        # Two rows: few of their pairs cross, so their gains are worked out one by one (float64 scalars, the
        # same operations as the table's) after the rows are cleared. The table holds pairs i < j only.
        for i in s:
            self.gain[i, i + 1:] = -np.inf
            self.gain[:i, i] = -np.inf
        for k, j in zip(*np.nonzero(cross), strict=True):
            i = s[k]
            mine_to, to_mine = dist[i, col[j]], dist[j, col[i]]  # i to j's point, j to i's point
            if i < j:
                self.gain[i, j] = own[i] + own[j] - mine_to - to_mine
            else:
                self.gain[j, i] = own[i] + own[j] - to_mine - mine_to

    def free_uncrossing_swap(self) -> tuple[int, int] | None:
        """The free pair (a < b) whose swap leaves the fewest crossings, if fewer than now; None if there is
        none. A swap changes only the crossings of a's and b's paths."""
        if np.count_nonzero(self.free) == len(self.free):  # the diagonal only
            return None
        crossings = self.crossings()
        rx, ry, qx, qy = self.rx, self.ry, self.qx, self.qy
        crossing = np.isfinite(self.gain)
        cross = crossing | crossing.T
        best, fewest = None, crossings
        for a, b in zip(*np.nonzero(np.triu(self.free, k=1)), strict=True):
            new_a = _cross(rx[a], ry[a], qx[b], qy[b], rx, ry, qx, qy)  # a's path to b's point
            new_b = _cross(rx[b], ry[b], qx[a], qy[a], rx, ry, qx, qy)
            new_a[[a, b]] = new_b[[a, b]] = False
            gone = int(np.count_nonzero(cross[a])) + int(np.count_nonzero(cross[b])) - int(cross[a, b])
            n = (crossings - gone + int(np.count_nonzero(new_a)) + int(np.count_nonzero(new_b))
                 + int(_cross(rx[a], ry[a], qx[b], qy[b], rx[b], ry[b], qx[a], qy[a])))
            if n < fewest:
                best, fewest = (int(a), int(b)), n
        return best


def _norm(v: np.ndarray) -> np.ndarray:
    """np.linalg.norm(v, axis=-1) of 2-vectors, the same sum of squares."""
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


def _cross(ax0, ay0, ax1, ay1, bx0, by0, bx1, by1):
    """`segments_cross` on coordinates taken apart: the same products and differences, no (K, 2) copies."""
    ux, uy, vx, vy = ax1 - ax0, ay1 - ay0, bx1 - bx0, by1 - by0
    o1 = ux * (by0 - ay0) - uy * (bx0 - ax0)
    o2 = ux * (by1 - ay0) - uy * (bx1 - ax0)
    o3 = vx * (ay0 - by0) - vy * (ax0 - bx0)
    o4 = vx * (ay1 - by0) - vy * (ax1 - bx0)
    return (o1 * o2 < 0.0) & (o3 * o4 < 0.0)


def segments_cross(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Whether segments a0-a1 and b0-b1 (each (K, 2)) cross properly: at one point inside both."""

    def orient(p, q, r):
        u, v = q - p, r - p
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    return ((orient(a0, a1, b0) * orient(a0, a1, b1) < 0.0)
            & (orient(b0, b1, a0) * orient(b0, b1, a1) < 0.0))
