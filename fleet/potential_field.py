"""The target-centred potential field F = F_ro + F_ra + F_a and where a robot may stand.

- F_ro, obstacle repulsion: inversely proportional to the distance to the closest obstacle, from a Euclidean
  distance transform of the target-centred map (scipy.ndimage.distance_transform_edt), computed once per
  plan.
- F_a, target attraction: proportional to the squared difference between the distance to the target and the
  comfortable following distance (the paper's "second order of the distance", centred on where a follower
  should be rather than on the target itself, which is kept out).
- F_ra, ally repulsion: the same inverse shape around each formation point already chosen; it is added
  point by point by `fleet.formation`, over a window of `ally_radius`.

Admissible cells are free (at least robot radius + margin from every obstacle), inside the comfortable band,
out of the keep-out disc around the target and out of the cone ahead of its motion, connected through free
space (scipy.ndimage.label) to the target or to a robot of the formation, and, when the caller says how
(`seen`), seen free by some lidar.

Why a robot seeds the connectivity too: a robot standing in the doorway the target just walked through is in
the map (another robot's view of its body, shifted by the two robots' odometry drift, is not cleared), and it
cuts the target off from the room behind it. With the target alone as seed, the whole band behind the target
was unreachable and the formation spilled into the corridor ahead and into the interior of its walls, where a
grazing ray had leaked (fast fleet, `corridor` seed 42: goals 3-4 m ahead of the target and 2 m inside the
wall, and one robot drove into the wall beside the entrance). Space a robot stands in is space it can drive
in.
Costs are evaluated only over the comfort annulus, the only place a goal is normally chosen; the whole grid
is evaluated on demand (fallback, plots)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from fleet.target_map import GridSpec
from msgs.config import param


@dataclass(frozen=True, slots=True)
class FieldConfig:
    robot_radius: float = param(0.2, "robot body radius", "m", lo=0.01, hi=2.0)
    safety_margin: float = param(0.1, "clearance kept beyond the robot radius from every obstacle", "m",
                                 lo=0.0, hi=2.0)
    target_radius: float = param(0.3, "target body radius (a person: shoulders)", "m", lo=0.0, hi=2.0)
    comfort_min: float = param(0.5, "inner radius of the comfortable following band", "m", lo=0.0, hi=20.0)
    comfort_max: float = param(3.0, "outer radius of the comfortable following band", "m", lo=0.1, hi=20.0)
    comfort_distance: float = param(1.2, "preferred distance to the target: minimum of F_a", "m",
                                    lo=0.0, hi=20.0)
    cone_half_angle: float = param(math.radians(60.0), "half angle of the keep-clear cone ahead of the "
                                   "moving target", "rad", lo=0.0, hi=math.pi)
    cone_length: float = param(3.5, "length of the keep-clear cone ahead of the moving target", "m",
                               lo=0.0, hi=20.0)
    cone_min_speed: float = param(0.1, "target speed above which the cone ahead is kept clear", "m/s",
                                  lo=0.0, hi=5.0)
    w_obstacle: float = param(1.0, "F_ro gain: cost w / d at distance d (m) from the closest obstacle", "m",
                              lo=0.0)
    w_attract: float = param(1.0, "F_a gain: cost w * (r - comfort_distance)^2", "1/m^2", lo=0.0)
    w_ally: float = param(1.0, "F_ra gain: cost w * (1/d - 1/ally_radius) near a chosen point", "m", lo=0.0)
    ally_radius: float = param(2.5, "reach of the ally repulsion F_ra", "m", lo=0.1, hi=20.0)
    separation: float = param(0.6, "smallest distance between two formation points", "m", lo=0.0, hi=10.0)

    @property
    def clearance(self) -> float:
        return self.robot_radius + self.safety_margin

    @property
    def inner_radius(self) -> float:
        """Keep-out around the target: the band's inner edge, never closer than the two bodies + margin."""
        return max(self.comfort_min, self.target_radius + self.clearance)


def ally_repulsion(distance: np.ndarray, cfg: FieldConfig, resolution: float) -> np.ndarray:
    """`PotentialField.ally_cost` for a config and grid resolution."""
    d = np.maximum(distance, 0.5 * resolution)
    reach = cfg.ally_radius
    return np.where(d < reach, cfg.w_ally * (1.0 / d - 1.0 / reach), 0.0)


@dataclass(frozen=True, slots=True)
class FieldState:
    """One plan's field. `band_*` arrays describe the comfort-annulus cells, in the order of `band_idx`."""

    grid: GridSpec
    distance: np.ndarray  # (cells, cells) metres to the closest obstacle, inf without obstacles
    reachable: np.ndarray  # (cells, cells) bool: free and connected to the target through free space
    moving: bool  # whether the cone ahead is kept clear
    band_idx: np.ndarray  # (K,) flat indices
    band_cost: np.ndarray  # (K,) F_ro + F_a
    band_admissible: np.ndarray  # (K,) bool
    seen: Callable[[np.ndarray], np.ndarray] | None  # (K, 2) target-frame points -> (K,) seen free


class PotentialField:
    """Static geometry of the field for one grid and config, precomputed once; `evaluate` per plan."""

    def __init__(self, grid: GridSpec, cfg: FieldConfig) -> None:
        if cfg.comfort_max <= cfg.inner_radius:
            raise ValueError(f"comfort_max {cfg.comfort_max} m must exceed the keep-out {cfg.inner_radius} m")
        self.grid = grid
        self.cfg = cfg
        x, y = grid.centres()
        self._r = np.hypot(x, y).ravel()
        self._in_cone = ((np.abs(np.arctan2(y, x)) <= cfg.cone_half_angle)
                         & (np.hypot(x, y) <= cfg.cone_length)).ravel()
        self._outside_keepout = self._r >= cfg.inner_radius
        self._attract = cfg.w_attract * (self._r - cfg.comfort_distance) ** 2
        self.band_idx = np.flatnonzero(self._outside_keepout & (self._r <= cfg.comfort_max))
        self._off_band = np.ones(grid.cells * grid.cells, dtype=bool)
        self._off_band[self.band_idx] = False
        self._band_cone = self._in_cone[self.band_idx]
        self._band_attract = self._attract[self.band_idx]
        # The fallback's cells, everything outside the keep-out, and where the band's lie among them.
        self._outside_idx = np.flatnonzero(self._outside_keepout)
        self._outside_cone = self._in_cone[self._outside_idx]
        self._outside_attract = self._attract[self._outside_idx]
        self._band_in_outside = np.searchsorted(self._outside_idx, self.band_idx)
        self._outside_off_band = self._off_band[self._outside_idx]
        self._centres = x[:, 0]  # cell centres along either axis (the grid is square), target frame
        # Free cells this close to the target seed the connectivity check: the target stands among them.
        self._seed_idx = np.flatnonzero(self._r <= cfg.inner_radius + grid.resolution)
        reach = int(math.ceil((cfg.clearance + grid.resolution) / grid.resolution))
        di, dj = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1), indexing="ij")
        near = np.hypot(di, dj) * grid.resolution <= cfg.clearance + grid.resolution
        self._robot_offsets = np.stack([di[near], dj[near]], axis=-1)  # cells around a robot's own cell
        # A cell centre may lie up to half a diagonal from the obstacle point that marked its neighbour.
        self._cell_slack = grid.resolution * math.sqrt(0.5)

    def evaluate(self, occupancy: np.ndarray, moving: bool,
                 seen: Callable[[np.ndarray], np.ndarray] | None = None,
                 robots: np.ndarray | None = None) -> FieldState:
        """The field of one plan. `seen`: whether target-frame points were seen free (None: all were).
        `robots`: (N, 2) target-frame positions of the formation's robots; free space around each is
        reachable as the target's is."""
        obstacle = occupancy > 0.0
        if obstacle.any():
            distance = ndimage.distance_transform_edt(~obstacle) * self.grid.resolution
        else:
            distance = np.full(obstacle.shape, np.inf)
        free = distance - self._cell_slack > self.cfg.clearance
        labels, _ = ndimage.label(free)
        flat_labels = labels.ravel()
        seeds = np.unique(flat_labels[self._seeds(robots)])
        seeds = seeds[seeds > 0]
        # a lookup table over the labels: np.isin sorts the whole grid for a handful of seed labels
        in_seeds = np.zeros(flat_labels.max() + 1, dtype=bool)
        in_seeds[seeds] = True
        reachable = in_seeds[labels]
        idx = self.band_idx
        admissible = reachable.ravel()[idx] & ~(moving & self._band_cone)
        if seen is not None:
            admissible[admissible] = seen(self.grid.flat_to_xy(idx[admissible]))
        return FieldState(self.grid, distance, reachable, moving, idx,
                          self.obstacle_cost(distance.ravel()[idx]) + self._band_attract, admissible, seen)

    def _seeds(self, robots: np.ndarray | None) -> np.ndarray:
        """Flat indices of the cells whose free-space components are reachable: around the target and
        within `clearance` + one cell of each robot (its own cell is not free when it stands near a wall)."""
        if robots is None or not len(robots):
            return self._seed_idx
        offsets = self._robot_offsets
        ij = np.floor((np.asarray(robots, dtype=np.float64).reshape(-1, 2) + self.grid.half)
                      / self.grid.resolution).astype(np.int64)
        cells = (ij[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
        n = self.grid.cells
        cells = cells[((cells >= 0) & (cells < n)).all(axis=1)]
        return np.concatenate([self._seed_idx, cells[:, 0] * n + cells[:, 1]])

    def obstacle_cost(self, distance: np.ndarray) -> np.ndarray:
        """F_ro at the given distances (m) from the closest obstacle."""
        return self.cfg.w_obstacle / np.maximum(distance, 0.5 * self.grid.resolution)

    def ally_cost(self, distance: np.ndarray) -> np.ndarray:
        """F_ra at the given distances (m) from a chosen point: F_ro's shape, zero from `ally_radius` on."""
        return ally_repulsion(distance, self.cfg, self.grid.resolution)

    def fallback(self, state: FieldState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(idx, cost, admissible) over every cell outside the keep-out: where to look if the band is full."""
        idx = self._outside_idx
        admissible = state.reachable.ravel()[idx] & ~(state.moving & self._outside_cone)
        if state.seen is not None:
            # The band's cells were judged in `evaluate` (whether a point was seen free does not depend on
            # the other points asked about with it); only the cells beyond it are asked about.
            admissible[self._band_in_outside] = state.band_admissible
            rest = admissible & self._outside_off_band
            admissible[rest] = state.seen(self.grid.flat_to_xy(idx[rest]))
        cost = self.obstacle_cost(state.distance.ravel()[idx]) + self._outside_attract
        return idx, cost, admissible

    def cost_grid(self, state: FieldState, points: np.ndarray | None = None) -> np.ndarray:
        """(cells, cells) F = F_ro + F_a (+ F_ra of `points`, target frame) over the whole grid, NaN where a
        goal may not be placed; for plots and the recording."""
        cost = self.obstacle_cost(state.distance) + self._attract.reshape(state.distance.shape)
        c = self._centres
        reach = self.cfg.ally_radius + self.grid.resolution  # a cell's margin for rounding
        for p in () if points is None else np.asarray(points, dtype=np.float64).reshape(-1, 2):
            # F_ra is zero from ally_radius on: added over the cells within reach along both axes only.
            i0, i1 = np.searchsorted(c, [p[0] - reach, p[0] + reach])
            j0, j1 = np.searchsorted(c, [p[1] - reach, p[1] + reach])
            window = cost[i0:i1, j0:j1]
            window += self.ally_cost(np.hypot(c[i0:i1, None] - p[0], c[None, j0:j1] - p[1]))
        allowed = state.reachable.ravel() & self._outside_keepout & ~(state.moving & self._in_cone)
        if state.seen is not None:
            # The band's cells were judged in `evaluate`; whether a point was seen free does not depend on the
            # other points asked about with it.
            allowed[state.band_idx] = state.band_admissible
            rest = np.flatnonzero(allowed & self._off_band)
            allowed[rest] = state.seen(self.grid.flat_to_xy(rest))
        return np.where(allowed.reshape(cost.shape), cost, np.nan)
