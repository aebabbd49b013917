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
    shape = (grid.cells, grid.cells)
    # Each point's F_ra and keep-apart disc are added as small precomputed stamps on full-grid arrays, so a
    # point costs a window of the grid, not a pass over it.
    ally_stamp, apart_stamp = _ally_and_apart(field.cfg, grid.resolution)
    hold_stamp = _hold_stamp(cfg.hold_radius, cfg.hold_weight, grid.resolution)
    bonus = np.zeros(shape)
    for p in () if previous is None else np.asarray(previous, dtype=np.float64).reshape(-1, 2):
        _apply(bonus, hold_stamp, _cell(grid, p), np.maximum)
    penalty = np.zeros(shape)  # F_ra of the points chosen so far, inf within `separation` of them
    chosen: list[int] = []
    for candidates in ((state.band_idx, state.band_cost, state.band_admissible), None):
        if len(chosen) >= n:
            break
        idx, cost, admissible = candidates if candidates is not None else field.fallback(state)
        score = np.full(shape, np.inf)
        score.flat[idx[admissible]] = cost[admissible] - bonus.flat[idx[admissible]]
        score += penalty
        while len(chosen) < n:
            k = int(np.argmin(score))
            if not np.isfinite(score.flat[k]):
                break
            chosen.append(k)
            ij = divmod(k, grid.cells)
            for target in (score, penalty):
                _apply(target, ally_stamp, ij, np.add)
                _apply(target, apart_stamp, ij, np.add)
    return grid.flat_to_xy(np.array(chosen, dtype=np.int64)).reshape(-1, 2)


# The stamps depend on frozen configs alone: memoised (read-only arrays) instead of rebuilt every plan.
@lru_cache(maxsize=16)
def _ally_and_apart(cfg: FieldConfig, res: float) -> tuple[np.ndarray, np.ndarray]:
    """F_ra's stamp and the keep-apart stamp."""
    ally = _stamp(cfg.ally_radius, res, lambda d: ally_repulsion(d, cfg, res))
    apart = _stamp(cfg.separation, res, lambda d: np.where(d < cfg.separation, np.inf, 0.0))
    for a in (ally, apart):
        a.setflags(write=False)
    return ally, apart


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


def _cell(grid, p: np.ndarray) -> tuple[int, int]:
    return tuple(np.floor((np.asarray(p) + grid.half) / grid.resolution).astype(int))


def _apply(target: np.ndarray, stamp: np.ndarray, ij: tuple[int, int], op) -> None:
    """In place: target[window around ij] = op(target[window], stamp[matching part]), clipped to the grid."""
    h = stamp.shape[0] // 2
    i, j = ij
    n0, n1 = target.shape
    i0, i1, j0, j1 = max(i - h, 0), min(i + h + 1, n0), max(j - h, 0), min(j + h + 1, n1)
    if i0 >= i1 or j0 >= j1:
        return
    window = target[i0:i1, j0:j1]
    window[...] = op(window, stamp[i0 - i + h:i1 - i + h, j0 - j + h:j1 - j + h])
