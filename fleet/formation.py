"""Iterative formation (paper section "Potential Field based Formation Control"): choose formation points one
at a time, each the lowest-cost admissible cell of the field, then add that point's ally repulsion F_ra and
keep the next points `separation` away from it, and choose again.

Points are chosen in the comfort annulus first; only when it is full are they sought anywhere reachable
outside the keep-out (still clear of obstacles and of the cone ahead). If even that is full the plan has fewer
points than robots and the caller decides what the rest do.

Hysteresis: last plan's points (in the target frame) lower the cost near them, so a formation that still fits
is chosen again and goals do not flap from one plan to the next as scan noise moves the field a little.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fleet.potential_field import FieldConfig, FieldState, PotentialField, ally_repulsion
from msgs.config import param


@dataclass(frozen=True, slots=True)
class FormationConfig:
    hold_weight: float = param(0.6, "cost taken off at last plan's formation points (hysteresis)", lo=0.0)
    hold_radius: float = param(0.5, "the hysteresis bonus falls linearly to zero at this distance", "m",
                               lo=0.01, hi=10.0)


def choose_points(field: PotentialField, state: FieldState, n: int, cfg: FormationConfig,
                  previous: np.ndarray | None = None) -> np.ndarray:
    """Up to `n` formation points (m, 2), target frame, in the order chosen. `previous`: (P, 2) last plan's
    points in the target frame, for hysteresis."""
    grid = field.grid
    # Each point's F_ra and keep-apart disc are added as one small precomputed stamp (the disc is 0 or inf,
    # so adding the two stamps first changes no sum), so a point costs a window of the grid, not a pass
    # over it.
    stamp = _penalty_stamp(field.cfg, grid.resolution)
    hold_stamp = _hold_stamp(cfg.hold_radius, cfg.hold_weight, grid.resolution)
    bonus = _hold_bonus(grid, previous, hold_stamp)
    chosen: list[tuple[int, int]] = []  # (i, j) cells
    for candidates in ((state.band_idx, state.band_cost, state.band_admissible), None):
        if len(chosen) >= n:
            break
        idx, cost, admissible = candidates if candidates is not None else field.fallback(state)
        cells = idx[admissible]
        if not len(cells):
            continue
        # Only the box around the candidate cells can hold a finite score; np.argmin over it takes the first
        # minimum in the same (row-major) order as over the whole grid.
        i, j = np.divmod(cells, grid.cells)
        i0, j0 = int(i.min()), int(j.min())
        score = np.full((int(i.max()) + 1 - i0, int(j.max()) + 1 - j0), np.inf)
        score[i - i0, j - j0] = cost[admissible] - bonus.flat[cells]
        if chosen:  # the points chosen in the band: their sum of F_ra (and keep-apart) added as one
            penalty = np.zeros(score.shape)
            for ci, cj in chosen:
                _apply(penalty, stamp, (ci - i0, cj - j0), np.add)
            score += penalty
        while len(chosen) < n:
            k = int(np.argmin(score))
            if not math.isfinite(score.flat[k]):
                break
            bi, bj = divmod(k, score.shape[1])
            chosen.append((i0 + bi, j0 + bj))
            _apply(score, stamp, (bi, bj), np.add)
    flat = np.array([i * grid.cells + j for i, j in chosen], dtype=np.int64)
    return grid.flat_to_xy(flat).reshape(-1, 2)


# The stamps depend on frozen configs alone: memoised (read-only arrays) instead of rebuilt every plan.
@lru_cache(maxsize=16)
def _penalty_stamp(cfg: FieldConfig, res: float) -> np.ndarray:
    """F_ra's stamp plus the keep-apart stamp (inf within `separation`), on the larger of their windows."""
    ally = _stamp(cfg.ally_radius, res, lambda d: ally_repulsion(d, cfg, res))
    apart = _stamp(cfg.separation, res, lambda d: np.where(d < cfg.separation, np.inf, 0.0))
    h = max(ally.shape[0], apart.shape[0]) // 2
    out = np.zeros((2 * h + 1, 2 * h + 1))
    for s in (ally, apart):
        _apply(out, s, (h, h), np.add)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=16)
def _hold_stamp(radius: float, weight: float, res: float) -> np.ndarray:
    stamp = _stamp(radius, res, lambda d: weight * np.clip(1.0 - d / radius, 0.0, None))
    stamp.setflags(write=False)
    return stamp


def _stamp(radius: float, res: float, fn) -> np.ndarray:
    """(2h+1, 2h+1) values of fn(distance from the centre cell) over the cells within `radius`."""
    h = int(np.ceil(radius / res))
    o = np.arange(-h, h + 1) * res
    return fn(np.hypot(*np.meshgrid(o, o, indexing="ij")))


def _hold_bonus(grid, previous: np.ndarray | None, stamp: np.ndarray) -> np.ndarray:
    """(cells, cells) the hysteresis bonus: at each cell the largest of the hold stamps centred on the cells
    of the `previous` points (a per-cell maximum, so all stamps go in at once)."""
    bonus = np.zeros((grid.cells, grid.cells))
    if previous is None or not len(previous):
        return bonus
    h = stamp.shape[0] // 2
    di, dj = np.nonzero(stamp > 0.0)
    values = stamp[di, dj]
    centres = np.array([_cell(grid, p) for p in np.asarray(previous, dtype=np.float64).reshape(-1, 2)])
    i = (centres[:, 0, None] + (di - h)).ravel()
    j = (centres[:, 1, None] + (dj - h)).ravel()
    inside = (i >= 0) & (i < grid.cells) & (j >= 0) & (j < grid.cells)
    np.maximum.at(bonus.ravel(), (i * grid.cells + j)[inside], np.tile(values, len(centres))[inside])
    return bonus


def _cell(grid, p: np.ndarray) -> tuple[int, int]:
    return (math.floor((float(p[0]) + grid.half) / grid.resolution),
            math.floor((float(p[1]) + grid.half) / grid.resolution))


def _apply(target: np.ndarray, stamp: np.ndarray, ij: tuple[int, int], op) -> None:
    """In place: target[window around ij] = op(target[window], stamp[matching part]), clipped to the grid."""
    h = stamp.shape[0] // 2
    i, j = ij
    n0, n1 = target.shape
    i0, i1, j0, j1 = max(i - h, 0), min(i + h + 1, n0), max(j - h, 0), min(j + h + 1, n1)
    if i0 >= i1 or j0 >= j1:
        return
    window = target[i0:i1, j0:j1]
    op(window, stamp[i0 - i + h:i1 - i + h, j0 - j + h:j1 - j + h], out=window)
