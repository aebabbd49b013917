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

import numpy as np

from fleet.potential_field import FieldState, PotentialField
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
    previous = np.zeros((0, 2)) if previous is None else np.asarray(previous, dtype=np.float64).reshape(-1, 2)
    chosen: list[np.ndarray] = []
    passes = [(state.band_idx, state.band_cost, state.band_admissible), None]
    for candidates in passes:
        if len(chosen) >= n:
            break
        idx, cost, admissible = candidates if candidates is not None else field.fallback(state)
        xy = field.grid.flat_to_xy(idx)
        cost = cost - _hold_bonus(xy, previous, cfg)
        admissible = admissible.copy()
        for p in chosen:
            _add_ally(field, xy, cost, admissible, p)
        while len(chosen) < n and admissible.any():
            k = int(np.argmin(np.where(admissible, cost, np.inf)))
            chosen.append(xy[k])
            _add_ally(field, xy, cost, admissible, xy[k])
    return np.array(chosen, dtype=np.float64).reshape(-1, 2)


def _add_ally(field: PotentialField, xy: np.ndarray, cost: np.ndarray, admissible: np.ndarray,
              p: np.ndarray) -> None:
    """In place: add point p's F_ra to `cost` and rule out the cells within `separation` of it."""
    d = np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1])
    near = d < field.cfg.ally_radius
    cost[near] += field.ally_cost(d[near])
    admissible &= d >= field.cfg.separation


def _hold_bonus(xy: np.ndarray, previous: np.ndarray, cfg: FormationConfig) -> np.ndarray:
    bonus = np.zeros(len(xy))
    for p in previous:
        d = np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1])
        bonus = np.maximum(bonus, cfg.hold_weight * np.clip(1.0 - d / cfg.hold_radius, 0.0, None))
    return bonus
