"""Routes for people over a scene's static map: through doors and round corners instead of straight at a goal.

`Router` grids the free space for one body radius: cells of `resolution` whose centres lie at least radius +
`margin` from every wall and pillar (exact distances to the map's segments and circles, so a 1 m door stays
1 m wide). A route is a shortest path over the 8-connected free cells, cells near walls costing more so that
people keep to the middle of a corridor; it is then pulled taut: a cell is kept as a waypoint only where the
straight line past it would come closer than radius + `sight` to the map (so a route keeps wide of a door
jamb). Reachability is the free cells' connected components (scipy.ndimage.label).

Hand-written numba kernels: the search is A* (scipy.sparse.csgraph has Dijkstra but no goal-directed search,
and one Dijkstra tree per goal cost ~10x more: a crowd draws several goals a second), and the line tests run
per walker per step (shapely, not a dependency, would make a Python object per query).
"""

from __future__ import annotations

import heapq
import math

import numba
import numpy as np
import scipy.ndimage as ndi

from sim_hil.world.geometry import StaticMap


@numba.njit(cache=True, error_model="numpy")
def _point_segment(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    t = ((px - ax) * dx + (py - ay) * dy) / max(dx * dx + dy * dy, 1e-18)
    t = min(max(t, 0.0), 1.0)
    cx, cy = px - ax - t * dx, py - ay - t * dy
    return math.sqrt(cx * cx + cy * cy)


@numba.njit(cache=True, error_model="numpy")
def _cross(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@numba.njit(cache=True, error_model="numpy")
def line_clear(px, py, qx, qy, segments, n_segments, circles, clearance):
    """Whether the segment p-q keeps at least `clearance` from the first `n_segments` walls (S, 4) and from
    the surfaces of the circles (C, 3; radius 0 is padding). Walls whose bounding box lies farther than that
    from the line's are skipped unmeasured."""
    x0, x1 = min(px, qx) - clearance, max(px, qx) + clearance
    y0, y1 = min(py, qy) - clearance, max(py, qy) + clearance
    for s in range(n_segments):
        ax, ay, bx, by = segments[s, 0], segments[s, 1], segments[s, 2], segments[s, 3]
        if max(ax, bx) < x0 or min(ax, bx) > x1 or max(ay, by) < y0 or min(ay, by) > y1:
            continue
        d1, d2 = _cross(px, py, qx, qy, ax, ay), _cross(px, py, qx, qy, bx, by)
        d3, d4 = _cross(ax, ay, bx, by, px, py), _cross(ax, ay, bx, by, qx, qy)
        if ((d1 > 0.0) != (d2 > 0.0)) and ((d3 > 0.0) != (d4 > 0.0)):
            return False
        if clearance <= 0.0:  # only a crossing counts
            continue
        d = min(min(_point_segment(px, py, ax, ay, bx, by), _point_segment(qx, qy, ax, ay, bx, by)),
                min(_point_segment(ax, ay, px, py, qx, qy), _point_segment(bx, by, px, py, qx, qy)))
        if d < clearance:
            return False
    for c in range(circles.shape[0]):
        r = circles[c, 2]
        if r > 0.0 and _point_segment(circles[c, 0], circles[c, 1], px, py, qx, qy) - r < clearance:
            return False
    return True


@numba.njit(cache=True, error_model="numpy")
def _grid_distance(x0, y0, resolution, ny, nx, segments, circles):
    """(ny, nx) distance from every cell centre to the nearest wall or circle surface."""
    out = np.empty((ny, nx))
    for i in range(ny):
        y = y0 + (i + 0.5) * resolution
        for j in range(nx):
            x = x0 + (j + 0.5) * resolution
            best = np.inf
            for s in range(segments.shape[0]):
                best = min(best, _point_segment(x, y, segments[s, 0], segments[s, 1], segments[s, 2],
                                                segments[s, 3]))
            for c in range(circles.shape[0]):
                best = min(best, max(math.hypot(x - circles[c, 0], y - circles[c, 1]) - circles[c, 2], 0.0))
            out[i, j] = best
    return out


@numba.njit(cache=True, error_model="numpy")
def _lookup(grid, x0, y0, resolution, points):
    """(N,) values of `grid` (ny, nx) in the cells of the points (N, 2); 0 outside it."""
    ny, nx = grid.shape
    out = np.zeros(points.shape[0])
    for k in range(points.shape[0]):
        j, i = math.floor((points[k, 0] - x0) / resolution), math.floor((points[k, 1] - y0) / resolution)
        if 0 <= i < ny and 0 <= j < nx:
            out[k] = grid[i, j]
    return out


@numba.njit(cache=True, error_model="numpy")
def _pull_taut(points, segments, circles, clearance):
    """Indices of the waypoints of the polyline `points` (n, 2) pulled taut: from each kept point, the last
    point of an unbroken run of points in sight (`line_clear` by `clearance`); the next point where none is.
    The last point is always kept."""
    n = points.shape[0]
    keep = np.empty(n, dtype=np.int64)
    k, i, S = 0, 0, segments.shape[0]
    while i < n - 1:
        j = i + 1
        while j + 1 < n and line_clear(points[i, 0], points[i, 1], points[j + 1, 0], points[j + 1, 1],
                                       segments, S, circles, clearance):
            j += 1
        keep[k] = j
        k += 1
        i = j
    return keep[:k]


@numba.njit(cache=True, error_model="numpy")
def follow_routes(pos, radius, goal, points, room, n_points, index, blind, segments, n_segments, circles,
                  arrive, reach, sight, lost, keep_right, margin, which, steer, replan):
    """One step along the routes of every agent of B worlds (pos (B, A, 2); points (B, A, W, 2) of which
    n_points (B, A) are real, room (B, A, W) each one's distance to the map; index (B, A) the waypoint walked
    to, updated in place; blind (B, A): no route exists, walk straight). An agent moves on to its next
    waypoint when that is in sight (line clearance >= radius + `sight`) or it is within `reach` of the
    current one. Only agents `which` (B, A) are looked at; one whose route does not end at its goal (B, A, 2)
    is told to replan.

    steer (B, A, 2): the point the social force walks to. The last waypoint (the goal) itself; another one
    moved to the right of the line to it by `keep_right`, or as far as its room leaves the body `margin`
    clear (people keep right: two who meet in a corridor pass instead of stopping nose to nose), and where
    closer than `arrive`, pushed out to `arrive` in its direction (people do not slow down at a corner).
    replan (B, A): the agent lost sight of its waypoint and of every later one, so the route must be planned
    again from where it is. Out of sight: for a waypoint on the way, the line to it comes closer than radius +
    `lost` to the map (walking it, the body would touch a wall); for the goal, a wall stands between."""
    B, A = pos.shape[0], pos.shape[1]
    for b in range(B):
        for a in range(A):
            n, r = n_points[b, a], radius[b, a]
            if not which[b, a]:
                continue
            replan[b, a] = False
            if n == 0 or r <= 0.0:
                continue
            if points[b, a, n - 1, 0] != goal[b, a, 0] or points[b, a, n - 1, 1] != goal[b, a, 1]:
                replan[b, a] = True
                continue
            x, y = pos[b, a, 0], pos[b, a, 1]
            i = index[b, a]
            while i + 1 < n:
                wx, wy = points[b, a, i, 0], points[b, a, i, 1]
                near = (wx - x) * (wx - x) + (wy - y) * (wy - y) < reach * reach
                nx, ny = points[b, a, i + 1, 0], points[b, a, i + 1, 1]
                if not near and not line_clear(x, y, nx, ny, segments[b], n_segments[b], circles[b],
                                               r + sight):
                    break
                i += 1
            index[b, a] = i
            gx, gy = points[b, a, i, 0], points[b, a, i, 1]
            steer[b, a, 0], steer[b, a, 1] = gx, gy
            need = r + lost if i + 1 < n else 0.0
            if not blind[b, a] and not line_clear(x, y, gx, gy, segments[b], n_segments[b], circles[b], need):
                # pushed out of sight of it: walk on to a later waypoint in sight, or plan again
                replan[b, a] = True
                for j in range(i + 1, n):
                    if line_clear(x, y, points[b, a, j, 0], points[b, a, j, 1], segments[b], n_segments[b],
                                  circles[b], r + lost if j + 1 < n else 0.0):
                        index[b, a], replan[b, a] = j, False
                        i, gx, gy = j, points[b, a, j, 0], points[b, a, j, 1]
                        steer[b, a, 0], steer[b, a, 1] = gx, gy
                        break
            d = math.sqrt((gx - x) * (gx - x) + (gy - y) * (gy - y))
            if i + 1 < n and d > 1e-9:
                ux, uy = (gx - x) / d, (gy - y) / d
                side = min(keep_right, max(room[b, a, i] - r - margin, 0.0))
                gx, gy = gx + side * uy, gy - side * ux
                d = math.sqrt((gx - x) * (gx - x) + (gy - y) * (gy - y))
                scale = arrive / d if d < arrive else 1.0
                steer[b, a, 0], steer[b, a, 1] = x + (gx - x) * scale, y + (gy - y) * scale


@numba.njit(cache=True)
def _astar(cost, start, goal, resolution, greed):
    """Cells (flat indices) of a cheap 8-connected path from cell `start` to cell `goal` over `cost` (ny, nx):
    per metre, inf where blocked; a step costs its length times the mean of its two cells' costs. Heuristic:
    `greed` x the octile distance at the least cost, 1 per metre (weighted A*: a path at most `greed` x the
    cheapest, for a fraction of the cells expanded; the taut pull straightens it). Empty where there is
    none."""
    ny, nx = cost.shape
    g = np.full(ny * nx, np.inf)
    came = np.full(ny * nx, -1, dtype=np.int64)
    closed = np.zeros(ny * nx, dtype=np.bool_)
    gi, gj = goal // nx, goal % nx
    diagonal = math.sqrt(2.0) - 2.0
    g[start] = 0.0
    heap = [(0.0, start)]
    while len(heap):
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        if u == goal:
            break
        closed[u] = True
        ui, uj = u // nx, u % nx
        for di in range(-1, 2):
            for dj in range(-1, 2):
                vi, vj = ui + di, uj + dj
                if (di == 0 and dj == 0) or vi < 0 or vi >= ny or vj < 0 or vj >= nx:
                    continue
                v = vi * nx + vj
                if closed[v] or cost[vi, vj] == np.inf:
                    continue
                step = resolution * (1.4142135623730951 if di != 0 and dj != 0 else 1.0)
                tentative = g[u] + step * 0.5 * (cost[ui, uj] + cost[vi, vj])
                if tentative < g[v]:
                    g[v], came[v] = tentative, u
                    a, b = abs(vi - gi), abs(vj - gj)
                    h = greed * resolution * (a + b + diagonal * min(a, b))
                    heapq.heappush(heap, (tentative + h, v))
    if came[goal] < 0 and goal != start:
        return np.empty(0, dtype=np.int64)
    n, c = 1, goal
    while c != start:
        c = came[c]
        n += 1
    path = np.empty(n, dtype=np.int64)
    c = goal
    for k in range(n - 1, -1, -1):
        path[k] = c
        c = came[c]
    return path


class Router:
    """Shortest routes for a body of `radius` over `static`, inside `extent` (xmin, ymin, xmax, ymax)."""

    def __init__(self, static: StaticMap, radius: float, extent: tuple[float, float, float, float],
                 resolution: float = 0.15, margin: float = 0.05, sight: float = 0.15, comfort: float = 0.5,
                 greed: float = 1.5):
        self.static, self.radius, self.resolution = static, radius, resolution
        self.margin, self.sight, self.greed = margin, sight, greed
        xmin, ymin, xmax, ymax = extent
        self.origin = np.array([xmin, ymin])
        self.shape = (max(1, int(math.ceil((ymax - ymin) / resolution))),
                      max(1, int(math.ceil((xmax - xmin) / resolution))))
        ny, nx = self.shape
        gx = xmin + (np.arange(nx) + 0.5) * resolution
        gy = ymin + (np.arange(ny) + 0.5) * resolution
        centres = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
        self.distance = _grid_distance(xmin, ymin, resolution, ny, nx, static.segments, static.circles)
        clearance = self.distance - radius
        self.free = clearance >= margin
        self._any_free = bool(self.free.any())
        # 8-connected components; a cell's nearest free cell stands in for a point on a blocked one
        self.labels, _ = ndi.label(self.free, structure=np.ones((3, 3)))
        _, nearest = ndi.distance_transform_edt(~self.free, return_indices=True)
        self._nearest = nearest[0] * nx + nearest[1]
        # per metre: 1, plus up to 1 more near walls (0 at `comfort` from them, 1 where the body would touch)
        self.cost = np.where(self.free, 1.0 + np.clip(1.0 - clearance / comfort, 0.0, 1.0), np.inf)
        self._centres = centres

    def room(self, points) -> np.ndarray:
        """(N, 2) points -> (N,) distance from each one's cell centre to the map (0 outside the grid)."""
        return _lookup(self.distance, self.origin[0], self.origin[1], self.resolution,
                       np.asarray(points, dtype=np.float64))

    def cell(self, p) -> int:
        """The free cell standing for point p (its own, or the nearest free one); -1 outside the grid or with
        no free cell at all."""
        j = math.floor((float(p[0]) - self.origin[0]) / self.resolution)
        i = math.floor((float(p[1]) - self.origin[1]) / self.resolution)
        ny, nx = self.shape
        if not (0 <= j < nx and 0 <= i < ny) or not self._any_free:
            return -1
        return int(self._nearest[i, j])

    def _cells(self, p, q) -> tuple[int, int] | None:
        """The cells standing for p and q where a body can walk from one to the other, else None."""
        a, b = self.cell(p), self.cell(q)
        nx = self.shape[1]
        if a < 0 or b < 0 or self.labels[a // nx, a % nx] != self.labels[b // nx, b % nx]:
            return None
        return a, b

    def reachable(self, p, q) -> bool:
        """Whether a body of `radius` at p can walk to q."""
        return self._cells(p, q) is not None

    def route(self, p, goal) -> np.ndarray | None:
        """(k, 2) waypoints from p to `goal`, the last one `goal` itself; None where it cannot be reached."""
        goal = np.asarray(goal, dtype=np.float64)
        cells = self._cells(p, goal)
        if cells is None:
            return None
        cells = _astar(self.cost, cells[0], cells[1], self.resolution, self.greed)
        start_point = np.asarray(p, dtype=np.float64)[None]
        points = np.concatenate([start_point, self._centres[cells[1:-1]], goal[None]])
        keep = _pull_taut(points, self.static.segments, self.static.circles, self.radius + self.sight)
        return points[keep]
