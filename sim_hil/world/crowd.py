"""Crowd motion: the social force model (Helbing & Molnar 1995, Phys. Rev. E 51(5)) for pedestrians and the
target.

Why not RVO2 through `pyrvo`: it steps one world at a time through a Python loop of agents, while the batch
world steps B worlds at once; this model is a handful of (B, A, *) array operations per step
(`social_force_step_numpy`, the reference), run as two numba passes per step (`social_force_step`, the same
numbers to the last bit, about 5x faster at 64 worlds, see "the fast path" below). Social force
alone lets bodies touch under pressure, so each step ends with a projection that separates overlapping agents
and pushes agents out of walls, pillars and bodies (the robots under test and the scripted robots): people
give a robot the same personal space they give each other and never walk into one; whether a robot under test
drove into a person is decided by the world before the crowd moves (`BatchWorld.step`). Where the
projection cannot make a step clear (an agent squeezed between a wall and a body), the agent keeps its place:
a pedestrian or the target never ends a step inside a body or another agent it was not already inside.

Head-on, the social force is symmetric and an agent walking straight at a body stops in front of it. People
step aside instead (two who meet keep right, like the scripted robots in `movers`): a fraction `sidestep`
of the repulsion from a circle ahead pushes sideways, to the side the agent already heads for, its right on a
tie.

Shapes: B worlds, A agents, S segments, pillars (B, C, 3) and bodies (B, K, 3) as cx, cy, r, all padded; a
padded agent, pillar or body has radius 0 and is ignored; a padded segment lies far away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True, slots=True)
class SocialForceParams:
    tau: float = 0.5  # s, relaxation time towards the desired velocity
    agent_strength: float = 2.0  # m/s^2, A in Helbing & Molnar
    agent_range: float = 0.3  # m, B
    wall_strength: float = 4.0  # m/s^2
    wall_range: float = 0.15  # m
    anisotropy: float = 0.4  # lambda: weight of interactions behind the agent
    accel_max: float = 3.0  # m/s^2, people do not jerk
    arrive_distance: float = 0.6  # m: slow down inside this distance of the goal
    sidestep: float = 0.5  # tangential share of the repulsion from a circle ahead (see the module docstring)
    # m: for pedestrians (agents 1..), the repulsion from a robot's body acts as if the body were this much
    # larger, so people walk past a machine with room to spare instead of brushing it; the projection still
    # uses the true body, so nobody is pushed aside by a robot that drives into them (that stays the robot's
    # collision). Agent 0, the target, is exempt: the person being followed walks its route next to its
    # followers and does not shy away from them.
    robot_clearance: float = 0.15
    projection_iterations: int = 3


def _wall_vectors(
    px: np.ndarray, py: np.ndarray, segments: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Agents (B, A) x and y, segments (B, S, 4) -> (B, A, S) x, y of the vector from each segment's closest
    point to each agent, and its length. Component-wise: reductions over a trailing axis of 2 are slow."""
    ax, ay = segments[:, None, :, 0], segments[:, None, :, 1]
    dx, dy = segments[:, None, :, 2] - ax, segments[:, None, :, 3] - ay
    rx, ry = px[:, :, None] - ax, py[:, :, None] - ay
    t = np.clip((rx * dx + ry * dy) / np.maximum(dx * dx + dy * dy, 1e-12), 0.0, 1.0)
    cx, cy = rx - t * dx, ry - t * dy
    return cx, cy, np.sqrt(cx * cx + cy * cy)


def _circle_vectors(px, py, cxs, cys):
    """(B, A) agents, (B, K) centres -> (B, A, K) x, y from each centre to each agent, and its length."""
    rx, ry = px[:, :, None] - cxs[:, None, :], py[:, :, None] - cys[:, None, :]
    return rx, ry, np.sqrt(rx * rx + ry * ry)


def _repulsion(rx, ry, d, gap, strength, reach, weight, hx, hy, lam, sidestep=0.0):
    """Sum over the last axis of strength * exp(-gap / reach) along the unit vector (rx, ry) / d, with the
    anisotropic weight lam + (1 - lam) (1 + cos phi) / 2 (phi: heading vs direction to the other); plus,
    for others ahead (cos phi > 0), `sidestep` * cos phi of that magnitude along the tangent the heading
    leans to."""
    inv = 1.0 / np.maximum(d, 1e-9)
    nx, ny = rx * inv, ry * inv
    cos_phi = -(nx * hx[..., None] + ny * hy[..., None])
    mag = weight * strength * np.exp(-gap / reach) * (lam + (1.0 - lam) * 0.5 * (1.0 + cos_phi))
    fx, fy = mag * nx, mag * ny
    if sidestep:
        # (-ny, nx): the normal turned +90 deg, which for an other dead ahead is the agent's right.
        lean = np.where(hx[..., None] * -ny + hy[..., None] * nx >= 0.0, 1.0, -1.0)
        side = sidestep * mag * np.maximum(cos_phi, 0.0) * lean
        fx, fy = fx - side * ny, fy + side * nx
    return np.sum(fx, axis=-1), np.sum(fy, axis=-1)


def social_force_step(
    pos: np.ndarray,
    vel: np.ndarray,
    goal: np.ndarray,
    v_pref: np.ndarray,
    radius: np.ndarray,
    segments: np.ndarray,
    pillars: np.ndarray,
    bodies: np.ndarray,
    dt: float,
    p: SocialForceParams = SocialForceParams(),
) -> tuple[np.ndarray, np.ndarray]:
    """One step: (B, A, 2) positions and velocities -> new positions and velocities. Speeds stay <= v_pref.
    `bodies` (robots) repel the agents and keep them out, like pillars."""
    f64 = np.float64
    pos, vel, goal = (np.ascontiguousarray(x, dtype=f64) for x in (pos, vel, goal))
    v_pref, radius = np.ascontiguousarray(v_pref, dtype=f64), np.ascontiguousarray(radius, dtype=f64)
    segments = _segment_table(np.ascontiguousarray(segments, dtype=f64))
    circles = np.ascontiguousarray(np.concatenate([pillars, bodies], axis=1), dtype=f64)
    B, A = radius.shape
    e_agents, e_circles, e_walls = np.empty((B, A, A)), np.empty((B, A, circles.shape[1])), np.empty(
        (B, A, segments.shape[2])
    )
    walls = np.empty((B, 3, A, segments.shape[2]))
    _exp_arguments(pos, radius, segments, circles, pillars.shape[1], p.agent_range, p.wall_range,
                   p.robot_clearance, e_agents, e_circles, e_walls, walls)
    for e in (e_agents, e_circles, e_walls):
        np.exp(e, out=e)
    new_pos, new_vel = np.empty_like(pos), np.empty_like(pos)
    _social_force_kernel(pos, vel, goal, v_pref, radius, segments, circles, e_agents, e_circles, e_walls,
                         walls, float(dt), p.tau, p.agent_strength, p.anisotropy, p.wall_strength,
                         p.accel_max, p.arrive_distance, p.sidestep, int(p.projection_iterations), new_pos,
                         new_vel)
    return new_pos, new_vel


def social_force_step_numpy(
    pos: np.ndarray,
    vel: np.ndarray,
    goal: np.ndarray,
    v_pref: np.ndarray,
    radius: np.ndarray,
    segments: np.ndarray,
    pillars: np.ndarray,
    bodies: np.ndarray,
    dt: float,
    p: SocialForceParams = SocialForceParams(),
) -> tuple[np.ndarray, np.ndarray]:
    """The reference for `social_force_step`, in plain numpy: the same numbers bit for bit, ~5x slower."""
    active = radius > 0
    px, py = pos[..., 0], pos[..., 1]
    vx, vy = vel[..., 0], vel[..., 1]
    gx, gy = goal[..., 0] - px, goal[..., 1] - py
    dist_goal = np.sqrt(gx * gx + gy * gy)
    inv_goal = 1.0 / np.maximum(dist_goal, 1e-9)
    ex, ey = gx * inv_goal, gy * inv_goal
    desired = v_pref * np.clip(dist_goal / p.arrive_distance, 0.0, 1.0)
    fx = (desired * ex - vx) / p.tau
    fy = (desired * ey - vy) / p.tau

    speed = np.sqrt(vx * vx + vy * vy)
    moving = speed > 1e-6
    inv_speed = 1.0 / np.maximum(speed, 1e-9)
    hx = np.where(moving, vx * inv_speed, ex)
    hy = np.where(moving, vy * inv_speed, ey)

    # Agent-agent repulsion, exponential in the gap between the bodies.
    rx, ry, d = _circle_vectors(px, py, px, py)
    pair = active[:, :, None] & active[:, None, :] & ~np.eye(pos.shape[1], dtype=bool)[None]
    gap = d - (radius[:, :, None] + radius[:, None, :])
    ax_, ay_ = _repulsion(rx, ry, d, gap, p.agent_strength, p.agent_range, pair, hx, hy, p.anisotropy)
    fx, fy = fx + ax_, fy + ay_

    # Circles: static pillars and robot bodies, same law as agents, plus the sidestep.
    circles = np.concatenate([pillars, bodies], axis=1)
    if circles.shape[1]:
        rx, ry, d = _circle_vectors(px, py, circles[..., 0], circles[..., 1])
        gap = d - circles[:, None, :, 2] - radius[:, :, None]
        gap[:, 1:, pillars.shape[1]:] -= p.robot_clearance
        real = circles[:, None, :, 2] > 0
        cx_, cy_ = _repulsion(
            rx, ry, d, gap, p.agent_strength, p.agent_range, real, hx, hy, p.anisotropy, p.sidestep
        )
        fx, fy = fx + cx_, fy + cy_

    # Walls: from the closest point of every segment, isotropic.
    if segments.shape[1]:
        rx, ry, d = _wall_vectors(px, py, segments)
        mag = p.wall_strength * np.exp(-(d - radius[:, :, None]) / p.wall_range) / np.maximum(d, 1e-9)
        fx, fy = fx + np.sum(mag * rx, axis=-1), fy + np.sum(mag * ry, axis=-1)

    accel = np.sqrt(fx * fx + fy * fy)
    scale = np.minimum(1.0, p.accel_max / np.maximum(accel, 1e-9))
    nvx, nvy = vx + fx * scale * dt, vy + fy * scale * dt
    new_speed = np.sqrt(nvx * nvx + nvy * nvy)
    scale = np.where(active, np.minimum(1.0, v_pref / np.maximum(new_speed, 1e-9)), 0.0)
    nvx, nvy = nvx * scale, nvy * scale
    nx, ny = _project(
        px + nvx * dt, py + nvy * dt, radius, active, segments, circles, p.projection_iterations
    )
    nx, ny = _keep_clear(px, py, nx, ny, radius, active, circles)
    new_pos = np.stack([nx, ny], axis=-1)
    # The velocity is what the agent actually did, projection included.
    return new_pos, np.where(active[..., None], (new_pos - pos) / dt, 0.0)


def _penetration(px, py, radius, active, circles):
    """(B, A) deepest overlap of each agent with another agent or a circle (<= 0: clear)."""
    pair = active[:, :, None] & active[:, None, :] & ~np.eye(px.shape[1], dtype=bool)[None]
    _, _, d = _circle_vectors(px, py, px, py)
    worst = np.where(pair, radius[:, :, None] + radius[:, None, :] - d, -np.inf).max(axis=-1)
    if circles.shape[1]:
        _, _, d = _circle_vectors(px, py, circles[..., 0], circles[..., 1])
        pen = np.where(circles[:, None, :, 2] > 0, circles[:, None, :, 2] + radius[:, :, None] - d, -np.inf)
        worst = np.maximum(worst, pen.max(axis=-1))
    return np.where(active, worst, -np.inf)


def _keep_clear(px, py, nx, ny, radius, active, circles):
    """Agents whose projected step still ends deeper inside another agent or a circle than they started keep
    their place; repeated, since one that stays can be in the way of another. The start is clear (the previous
    step ended clear, and a robot under test that moved into an agent was put back), so this ends with every
    agent clear, or no deeper in than it was: a best-effort spawn that overlaps does not freeze. Walls are
    left to the projection, which pushes out of them last. Only the worlds with an overlap are looked at again
    (a few per batch step)."""
    after = _penetration(nx, ny, radius, active, circles)
    rows = np.nonzero((after > 0.0).any(axis=-1))[0]
    if not len(rows):
        return nx, ny
    px, py, radius, active, circles = px[rows], py[rows], radius[rows], active[rows], circles[rows]
    sx, sy, after = nx[rows], ny[rows], after[rows]
    allowed = np.maximum(_penetration(px, py, radius, active, circles), 0.0) + 1e-9
    for _ in range(px.shape[1]):
        bad = after > allowed
        if not bad.any():
            break
        sx, sy = np.where(bad, px, sx), np.where(bad, py, sy)
        after = _penetration(sx, sy, radius, active, circles)
    nx, ny = nx.copy(), ny.copy()
    nx[rows], ny[rows] = sx, sy
    return nx, ny


def _project(px, py, radius, active, segments, pillars, iterations):
    """Separate overlapping agents (a few Jacobi sweeps, half the overlap each), then push agents out of
    pillars (static ones and bodies) and walls. Walls last: an agent never ends inside static geometry."""
    pair = active[:, :, None] & active[:, None, :] & ~np.eye(px.shape[1], dtype=bool)[None]
    reach = radius[:, :, None] + radius[:, None, :]
    for _ in range(iterations):
        rx, ry, d = _circle_vectors(px, py, px, py)
        overlap = np.where(pair, reach - d, 0.0)
        if not (overlap > 0).any():
            break
        # Plus a hair, so that bodies pushed apart end apart.
        push = np.where(overlap > 0, 0.5 * overlap + 5e-4, 0.0) / np.maximum(d, 1e-9)
        px = px + np.sum(push * rx, axis=-1)
        py = py + np.sum(push * ry, axis=-1)
    if pillars.shape[1]:
        rx, ry, d = _circle_vectors(px, py, pillars[..., 0], pillars[..., 1])
        need = pillars[:, None, :, 2] + radius[:, :, None] + 1e-3
        push = np.where(active[:, :, None] & (pillars[:, None, :, 2] > 0), np.maximum(need - d, 0.0), 0.0)
        push /= np.maximum(d, 1e-9)
        px, py = px + np.sum(push * rx, axis=-1), py + np.sum(push * ry, axis=-1)
    if segments.shape[1]:
        rx, ry, d = _wall_vectors(px, py, segments)
        push = np.where(active[:, :, None], np.maximum(radius[:, :, None] + 1e-3 - d, 0.0), 0.0)
        push /= np.maximum(d, 1e-9)
        px, py = px + np.sum(push * rx, axis=-1), py + np.sum(push * ry, axis=-1)
    return px, py


# ----- the fast path ----------------------------------------------------------------------------------------
# `social_force_step` computes exactly what `social_force_step_numpy` computes, to the last bit, in one pass
# per world instead of ~150 (B, A, *) temporaries: every product, quotient and root in the same order, every
# sum over the trailing axis in numpy's own pairwise order (`_pairwise_sum`), and every exponential by numpy
# itself (its SIMD exp differs from libm's in the last bit for a few per cent of arguments), on the arguments
# the first kernel writes out. The loops that numpy stopped batch-wide (projection sweeps, keep-clear rounds)
# stop per world here, and an agent too far from every wall for the projection to push it skips the walls:
# both would only have added exact zeros. error_model="numpy": a division needs no zero test (none divides by
# zero here), which lets the compiler keep the loops over walls free of branches.


@numba.njit(cache=True)
def _pairwise_sum(a, n):
    """sum(a[:n]) added in numpy's pairwise order (numpy/_core/src/umath/loops_utils.h.src)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
        r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
        i = 8
        m = n - n % 8
        while i < m:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(a[:n2], n2) + _pairwise_sum(a[n2:], n - n2)


@numba.njit(cache=True)
def _max(a, b):
    """np.maximum for non-NaN values."""
    return a if a > b else b


@numba.njit(cache=True)
def _min(a, b):
    return a if a < b else b


@numba.njit(cache=True)
def _clip01(t):
    return _min(_max(t, 0.0), 1.0)


@numba.njit(cache=True)
def _segment_table(segments):
    """(B, S, 4) -> (B, 5, S): x1, y1, ex, ey and max(|e|^2, 1e-12) of every segment, as `_wall_vectors` forms
    them; rows of one quantity, so that the loops over a world's walls run over contiguous memory."""
    B, S = segments.shape[0], segments.shape[1]
    table = np.empty((B, 5, S))
    for b in range(B):
        for s in range(S):
            ax, ay = segments[b, s, 0], segments[b, s, 1]
            dx, dy = segments[b, s, 2] - ax, segments[b, s, 3] - ay
            table[b, 0, s], table[b, 1, s], table[b, 2, s], table[b, 3, s] = ax, ay, dx, dy
            table[b, 4, s] = _max(dx * dx + dy * dy, 1e-12)
    return table


@numba.njit(cache=True, error_model="numpy")
def _exp_arguments(pos, radius, segments, circles, n_pillars, agent_range, wall_range, robot_clearance,
                   e_agents, e_circles, e_walls, walls):
    """The arguments of the three exponentials of the social force, at the agents' current positions.
    segments: `_segment_table`; walls (B, 3, A, S): the wall vectors (x, y, length), kept for the forces."""
    B, A, K, S = pos.shape[0], pos.shape[1], circles.shape[1], segments.shape[2]
    for b in range(B):
        for a in range(A):
            px, py, ra = pos[b, a, 0], pos[b, a, 1], radius[b, a]
            for j in range(A):
                rx, ry = px - pos[b, j, 0], py - pos[b, j, 1]
                d = math.sqrt(rx * rx + ry * ry)
                e_agents[b, a, j] = -(d - (ra + radius[b, j])) / agent_range
            for k in range(K):
                rx, ry = px - circles[b, k, 0], py - circles[b, k, 1]
                d = math.sqrt(rx * rx + ry * ry)
                gap = d - circles[b, k, 2] - ra
                if a >= 1 and k >= n_pillars:
                    gap -= robot_clearance
                e_circles[b, a, k] = -gap / agent_range
            wall = segments[b]
            ax, ay, dx, dy, den = wall[0], wall[1], wall[2], wall[3], wall[4]
            for s in range(S):
                rx, ry = px - ax[s], py - ay[s]
                t = _clip01((rx * dx[s] + ry * dy[s]) / den[s])
                cx, cy = rx - t * dx[s], ry - t * dy[s]
                d = math.sqrt(cx * cx + cy * cy)
                walls[b, 0, a, s], walls[b, 1, a, s], walls[b, 2, a, s] = cx, cy, d
                e_walls[b, a, s] = -(d - ra) / wall_range


@numba.njit(cache=True, error_model="numpy")
def _world_penetration(px, py, radius, circles, A, K):
    """(A,) deepest overlap of each agent of one world with another agent or a circle (-inf: inactive)."""
    out = np.empty(A)
    for a in range(A):
        worst = -np.inf
        ra = radius[a]
        for j in range(A):
            if ra > 0.0 and radius[j] > 0.0 and j != a:
                rx, ry = px[a] - px[j], py[a] - py[j]
                worst = _max(worst, (ra + radius[j]) - math.sqrt(rx * rx + ry * ry))
        if K:
            pen = -np.inf
            for k in range(K):
                rk = circles[k, 2]
                if rk > 0.0:
                    rx, ry = px[a] - circles[k, 0], py[a] - circles[k, 1]
                    pen = _max(pen, (rk + ra) - math.sqrt(rx * rx + ry * ry))
            worst = _max(worst, pen)
        out[a] = worst if ra > 0.0 else -np.inf
    return out


@numba.njit(cache=True, error_model="numpy")
def _world_forces(pos, vel, goal, v_pref, radius, circles, e_agents, e_circles, e_walls, walls, dt, tau,
                  agent_strength, lam, wall_strength, accel_max, arrive_distance, sidestep, qx, qy, near_wall,
                  tx, ty):
    """One world (pos (A, 2), walls (3, A, S), ...): the social force and the velocity step. The positions it
    gives go to (qx, qy), each agent's distance to its nearest wall to near_wall."""
    A, K, S = pos.shape[0], circles.shape[0], e_walls.shape[1]
    c_lam = (1.0 - lam) * 0.5
    for a in range(A):
        x, y, vx, vy, ra = pos[a, 0], pos[a, 1], vel[a, 0], vel[a, 1], radius[a]
        gx, gy = goal[a, 0] - x, goal[a, 1] - y
        dist_goal = math.sqrt(gx * gx + gy * gy)
        inv_goal = 1.0 / _max(dist_goal, 1e-9)
        ex, ey = gx * inv_goal, gy * inv_goal
        desired = v_pref[a] * _clip01(dist_goal / arrive_distance)
        fx = (desired * ex - vx) / tau
        fy = (desired * ey - vy) / tau
        speed = math.sqrt(vx * vx + vy * vy)
        inv_speed = 1.0 / _max(speed, 1e-9)
        if speed > 1e-6:
            hx, hy = vx * inv_speed, vy * inv_speed
        else:
            hx, hy = ex, ey
        for j in range(A):
            rx, ry = x - pos[j, 0], y - pos[j, 1]
            d = math.sqrt(rx * rx + ry * ry)
            inv = 1.0 / _max(d, 1e-9)
            nx, ny = rx * inv, ry * inv
            cos_phi = -(nx * hx + ny * hy)
            w = agent_strength if (ra > 0.0 and radius[j] > 0.0 and j != a) else 0.0
            mag = w * e_agents[a, j] * (lam + c_lam * (1.0 + cos_phi))
            tx[j], ty[j] = mag * nx, mag * ny
        fx, fy = fx + _pairwise_sum(tx, A), fy + _pairwise_sum(ty, A)
        if K:
            for k in range(K):
                rx, ry = x - circles[k, 0], y - circles[k, 1]
                d = math.sqrt(rx * rx + ry * ry)
                inv = 1.0 / _max(d, 1e-9)
                nx, ny = rx * inv, ry * inv
                cos_phi = -(nx * hx + ny * hy)
                w = agent_strength if circles[k, 2] > 0.0 else 0.0
                mag = w * e_circles[a, k] * (lam + c_lam * (1.0 + cos_phi))
                cfx, cfy = mag * nx, mag * ny
                if sidestep:
                    lean = 1.0 if hx * -ny + hy * nx >= 0.0 else -1.0
                    side = sidestep * mag * _max(cos_phi, 0.0) * lean
                    cfx, cfy = cfx - side * ny, cfy + side * nx
                tx[k], ty[k] = cfx, cfy
            fx, fy = fx + _pairwise_sum(tx, K), fy + _pairwise_sum(ty, K)
        if S:
            wcx, wcy, wd, ew = walls[0, a], walls[1, a], walls[2, a], e_walls[a]
            nearest = np.inf
            for s in range(S):
                mag = wall_strength * ew[s] / _max(wd[s], 1e-9)
                tx[s], ty[s] = mag * wcx[s], mag * wcy[s]
                nearest = min(nearest, wd[s])
            fx, fy = fx + _pairwise_sum(tx, S), fy + _pairwise_sum(ty, S)
            near_wall[a] = nearest
        accel = math.sqrt(fx * fx + fy * fy)
        scale = _min(1.0, accel_max / _max(accel, 1e-9))
        nvx, nvy = vx + fx * scale * dt, vy + fy * scale * dt
        new_speed = math.sqrt(nvx * nvx + nvy * nvy)
        scale = _min(1.0, v_pref[a] / _max(new_speed, 1e-9)) if ra > 0.0 else 0.0
        nvx, nvy = nvx * scale, nvy * scale
        qx[a], qy[a] = x + nvx * dt, y + nvy * dt


@numba.njit(cache=True, error_model="numpy")
def _world_project(pos, radius, segments, circles, iterations, near_wall, qx, qy, px, py, tx, ty):
    """One world's projection (`_project`) of the positions (qx, qy) in place: Jacobi sweeps between agents,
    then circles, then walls (segments: the world's (5, S) `_segment_table`)."""
    A, K, S = qx.shape[0], circles.shape[0], segments.shape[1]
    for _ in range(iterations):
        any_overlap = False
        for a in range(A):
            ra = radius[a]
            for j in range(A):
                rx, ry = qx[a] - qx[j], qy[a] - qy[j]
                d = math.sqrt(rx * rx + ry * ry)
                overlap = (ra + radius[j]) - d if (ra > 0.0 and radius[j] > 0.0 and j != a) else 0.0
                if overlap > 0:
                    any_overlap = True
                push = (0.5 * overlap + 5e-4 if overlap > 0 else 0.0) / _max(d, 1e-9)
                tx[j], ty[j] = push * rx, push * ry
            px[a], py[a] = qx[a] + _pairwise_sum(tx, A), qy[a] + _pairwise_sum(ty, A)
        if not any_overlap:
            break
        for a in range(A):
            qx[a], qy[a] = px[a], py[a]
    if K:
        for a in range(A):
            ra = radius[a]
            for k in range(K):
                rx, ry = qx[a] - circles[k, 0], qy[a] - circles[k, 1]
                d = math.sqrt(rx * rx + ry * ry)
                rk = circles[k, 2]
                push = _max(rk + ra + 1e-3 - d, 0.0) if (ra > 0.0 and rk > 0.0) else 0.0
                push /= _max(d, 1e-9)
                tx[k], ty[k] = push * rx, push * ry
            qx[a], qy[a] = qx[a] + _pairwise_sum(tx, K), qy[a] + _pairwise_sum(ty, K)
    if S:
        ax, ay, dx, dy, den = segments[0], segments[1], segments[2], segments[3], segments[4]
        for a in range(A):
            ra = radius[a]
            x, y = qx[a], qy[a]
            # A wall pushes only an agent closer than ra + 1 mm to it; the distance to a segment changes by no
            # more than the agent moved since `near_wall` was measured. Those it cannot push would add exact
            # zeros.
            mx, my = x - pos[a, 0], y - pos[a, 1]
            if ra <= 0.0 or near_wall[a] - math.sqrt(mx * mx + my * my) > ra + 1e-3 + 1e-9:
                continue
            for s in range(S):
                rx, ry = x - ax[s], y - ay[s]
                t = _clip01((rx * dx[s] + ry * dy[s]) / den[s])
                cx, cy = rx - t * dx[s], ry - t * dy[s]
                d = math.sqrt(cx * cx + cy * cy)
                push = _max(ra + 1e-3 - d, 0.0) / _max(d, 1e-9)
                tx[s], ty[s] = push * cx, push * cy
            qx[a], qy[a] = x + _pairwise_sum(tx, S), y + _pairwise_sum(ty, S)


@numba.njit(cache=True, error_model="numpy")
def _world_keep_clear(pos, radius, circles, qx, qy, px, py):
    """`_keep_clear` for one world, on (qx, qy) in place: agents that would end deeper in than they started
    keep their place (pos)."""
    A, K = qx.shape[0], circles.shape[0]
    after = _world_penetration(qx, qy, radius, circles, A, K)
    if not (after > 0.0).any():
        return
    for a in range(A):
        px[a], py[a] = pos[a, 0], pos[a, 1]
    allowed = np.maximum(_world_penetration(px, py, radius, circles, A, K), 0.0) + 1e-9
    for _ in range(A):
        bad = after > allowed
        if not bad.any():
            break
        for a in range(A):
            if bad[a]:
                qx[a], qy[a] = px[a], py[a]
        after = _world_penetration(qx, qy, radius, circles, A, K)


@numba.njit(cache=True, error_model="numpy")
def _social_force_kernel(pos, vel, goal, v_pref, radius, segments, circles, e_agents, e_circles, e_walls,
                         walls, dt, tau, agent_strength, lam, wall_strength, accel_max, arrive_distance,
                         sidestep, iterations, new_pos, new_vel):
    B, A, K, S = pos.shape[0], pos.shape[1], circles.shape[1], segments.shape[2]
    tx, ty = np.empty(max(A, K, S)), np.empty(max(A, K, S))
    px, py, qx, qy, near_wall = np.empty(A), np.empty(A), np.empty(A), np.empty(A), np.full(A, np.inf)
    for b in range(B):
        _world_forces(pos[b], vel[b], goal[b], v_pref[b], radius[b], circles[b], e_agents[b], e_circles[b],
                      e_walls[b], walls[b], dt, tau, agent_strength, lam, wall_strength, accel_max,
                      arrive_distance, sidestep, qx, qy, near_wall, tx, ty)
        _world_project(pos[b], radius[b], segments[b], circles[b], iterations, near_wall, qx, qy, px, py, tx,
                       ty)
        _world_keep_clear(pos[b], radius[b], circles[b], qx, qy, px, py)
        for a in range(A):
            new_pos[b, a, 0], new_pos[b, a, 1] = qx[a], qy[a]
            if radius[b, a] > 0.0:
                new_vel[b, a, 0] = (qx[a] - pos[b, a, 0]) / dt
                new_vel[b, a, 1] = (qy[a] - pos[b, a, 1]) / dt
            else:
                new_vel[b, a, 0] = 0.0
                new_vel[b, a, 1] = 0.0
