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
    for i, slot in enumerate(previous):
        if slot is not None and len(points):
            near = np.hypot(points[:, 0] - slot[0], points[:, 1] - slot[1]) <= cfg.keep_radius
            bonus[i, near] = cfg.keep_bonus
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
      triangle inequality), which may cost squared distance."""
    out = assignment.copy()
    who = np.flatnonzero(out >= 0)
    i, j = np.triu_indices(len(who), k=1)
    i, j = who[i], who[j]
    for _ in range(len(who) * len(who) + 1):
        a0, a1, b0, b1 = robots[i], points[out[i]], robots[j], points[out[j]]
        crossing = segments_cross(a0, a1, b0, b1)
        if not crossing.any():
            break
        k = _free_uncrossing_swap(robots, points, out, i, j, int(crossing.sum()), tol)
        if k is None:
            gain = (np.linalg.norm(a1 - a0, axis=1) + np.linalg.norm(b1 - b0, axis=1)
                    - np.linalg.norm(b1 - a0, axis=1) - np.linalg.norm(a1 - b0, axis=1))
            gain = np.where(crossing, gain, -np.inf)
            k = int(np.argmax(gain))
            if gain[k] < -tol:
                break
        out[i[k]], out[j[k]] = out[j[k]], out[i[k]]
    return out


def _free_uncrossing_swap(robots, points, out, i, j, crossings: int, tol: float) -> int | None:
    """The pair (index into i, j) whose swap keeps the squared total (it changes by 2 (a1 - b1).(a0 - b0))
    and leaves the fewest crossings, if fewer than `crossings`; None if there is none."""
    change = 2.0 * ((points[out[i]] - points[out[j]]) * (robots[i] - robots[j])).sum(axis=1)
    best, fewest = None, crossings
    for k in np.flatnonzero(np.abs(change) <= tol):
        trial = out.copy()
        trial[i[k]], trial[j[k]] = trial[j[k]], trial[i[k]]
        n = int(segments_cross(robots[i], points[trial[i]], robots[j], points[trial[j]]).sum())
        if n < fewest:
            best, fewest = int(k), n
    return best


def segments_cross(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Whether segments a0-a1 and b0-b1 (each (K, 2)) cross properly: at one point inside both."""

    def orient(p, q, r):
        u, v = q - p, r - p
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    return ((orient(a0, a1, b0) * orient(a0, a1, b1) < 0.0)
            & (orient(b0, b1, a0) * orient(b0, b1, a1) < 0.0))
