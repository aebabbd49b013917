"""Crowd motion: the social force model (Helbing & Molnar 1995, Phys. Rev. E 51(5)) for pedestrians and the
target.

Why not RVO2 through `pyrvo`: it steps one world at a time through a Python loop of agents, while the batch
world steps B worlds at once; this model is a handful of (B, A, *) numpy operations per step. Social force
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

from dataclasses import dataclass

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
