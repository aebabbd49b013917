"""Scripted robots, driven the way a cautious operator drives them: along their waypoints, yielding to people
and to each other.

Every step each moving robot looks along a fan of headings around the direction to its waypoint (straight
first, then veering right before left, as two people who meet keep right). Per heading it finds how far it can
go before its body, grown by `clearance`, would touch the target, a pedestrian or another scripted robot (a
ray against inflated circles), brakes so that it could stop inside that free distance within `headway`
seconds, and takes the heading that makes the most progress towards its waypoint; where none makes progress
it waits. Between scripted robots the one listed first has the right of way: it keeps only a small clearance
from those listed after it, while they keep the full one from it, so that a knot of robots meeting in the
middle of a hall always has one that goes on. A last check undoes any move that would still end in contact,
so a scripted robot never drives into anybody. The robots under test are not looked at: the local-planner
scenes measure whether *their* planner avoids oncoming robots, and a scripted robot that got out of their way
would take that test away.

Shapes: B worlds, M movers (padded: radius 0 is absent), K other bodies as (B, K, 3) circles cx, cy, r.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class MoverParams:
    clearance: float = 0.25  # m kept free between a scripted robot's body and anybody else's
    yielded_clearance: float = 0.05  # m a robot with the right of way keeps from those that yield to it
    headway: float = 1.0  # s: a robot drives no faster than it could stop inside its free distance in this
    veer_angles: tuple[float, ...] = (0.0, -math.pi / 6, math.pi / 6, -math.pi / 3, math.pi / 3)  # rad


def _gap(pos: np.ndarray, radius: np.ndarray, bodies: np.ndarray) -> np.ndarray:
    """(B, M) smallest gap from each mover's body to the bodies or the other movers (negative: overlap)."""
    circles = np.concatenate([bodies, np.concatenate([pos, radius[..., None]], -1)], axis=1)
    d = np.hypot(pos[..., 0, None] - circles[:, None, :, 0], pos[..., 1, None] - circles[:, None, :, 1])
    gap = d - radius[..., None] - circles[:, None, :, 2]
    gap = np.where(circles[:, None, :, 2] > 0, gap, np.inf)
    M, K = radius.shape[1], bodies.shape[1]
    gap[:, np.arange(M), K + np.arange(M)] = np.inf  # not from itself
    return gap.min(axis=-1, initial=np.inf)


def mover_step(
    pos: np.ndarray,
    radius: np.ndarray,
    goal: np.ndarray,
    speed: np.ndarray,
    moving: np.ndarray,
    bodies: np.ndarray,
    static_distance: Callable[[np.ndarray], np.ndarray],
    dt: float,
    p: MoverParams = MoverParams(),
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the movers: positions (B, M, 2), radii, current waypoints (B, M, 2), cruise speeds and
    `moving` masks (B, M); `bodies` (B, K, 3) are the people to yield to; `static_distance` maps (B, N, 2)
    points to (B, N) distances to walls. Returns the new positions and (B, M) True where the waypoint is
    reached."""
    B, M = radius.shape
    to_goal = goal - pos
    dist = np.hypot(to_goal[..., 0], to_goal[..., 1])
    ex, ey = (to_goal / np.maximum(dist, 1e-12)[..., None]).transpose(2, 0, 1)
    ang = np.asarray(p.veer_angles)
    ca, sa = np.cos(ang), np.sin(ang)
    ux = ex[..., None] * ca - ey[..., None] * sa  # (B, M, H)
    uy = ex[..., None] * sa + ey[..., None] * ca

    # Everybody to yield to: the people, then the other movers (each mover excludes itself).
    others = np.concatenate([bodies, np.concatenate([pos, radius[..., None]], -1)], axis=1)
    K = others.shape[1]
    valid = np.broadcast_to(others[:, None, :, 2] > 0, (B, M, K)).copy()
    valid[:, np.arange(M), bodies.shape[1] + np.arange(M)] = False
    # clearance[i, k]: full from people and from movers listed before i, less from those listed after it
    clearance = np.full((M, K), p.clearance)
    clearance[:, bodies.shape[1] :][np.triu_indices(M, 1)] = p.yielded_clearance
    rx = others[:, None, :, 0] - pos[..., 0, None]  # (B, M, K)
    ry = others[:, None, :, 1] - pos[..., 1, None]
    along = rx[:, :, None, :] * ux[..., None] + ry[:, :, None, :] * uy[..., None]  # (B, M, H, K)
    lat = np.abs(rx[:, :, None, :] * uy[..., None] - ry[:, :, None, :] * ux[..., None])
    reach = (radius[..., None] + others[:, None, :, 2] + clearance)[:, :, None, :]
    blocks = valid[:, :, None, :] & (along > 0.0) & (lat < reach)
    ahead = along - np.sqrt(np.maximum(reach * reach - lat * lat, 0.0))
    free = np.maximum(np.where(blocks, ahead, np.inf).min(axis=-1), 0.0)  # (B, M, H)

    step = np.minimum(np.minimum(speed[..., None], free / p.headway) * dt, dist[..., None])
    cand = pos[:, :, None, :] + np.stack([ux, uy], axis=-1) * step[..., None]  # (B, M, H, 2)
    # Never closer to a wall than the body allows (a veer near a wall). A step changes the distance to a wall
    # by at most its length, so only robots that close to one need their candidates checked.
    near_now = static_distance(pos)
    into_wall = np.zeros(step.shape, dtype=bool)
    if (moving & (near_now - speed * dt < radius)).any():
        near_new = static_distance(cand.reshape(B, -1, 2)).reshape(B, M, -1)
        into_wall = (near_new < radius[..., None]) & (near_new < near_now[..., None])
    # Progress towards the waypoint; a hair of preference keeps the first-listed heading on ties.
    score = np.where(into_wall, -np.inf, step * ca) - 1e-9 * np.arange(len(ang))
    best = np.argmax(score, axis=-1)
    go = moving & (np.take_along_axis(score, best[..., None], -1)[..., 0] > 1e-12)
    chosen = np.take_along_axis(cand, best[..., None, None], axis=2)[:, :, 0, :]
    new = np.where(go[..., None], chosen, pos)
    # Whoever would still end in contact stays put (unless the move gets it out of a contact it was already
    # in); repeat, since one mover staying can block another.
    after = _gap(new, radius, bodies)
    if (go & (after < 0.0)).any():
        before = _gap(pos, radius, bodies)
        for _ in range(M):
            bad = go & (after < 0.0) & (after < before)
            if not bad.any():
                break
            new = np.where(bad[..., None], pos, new)
            go &= ~bad
            after = _gap(new, radius, bodies)
    reached = moving & (np.hypot(*(goal - new).transpose(2, 0, 1)) < 1e-9)
    return new, reached
