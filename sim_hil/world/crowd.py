"""Crowd motion: the social force model (Helbing & Molnar 1995, Phys. Rev. E 51(5)) for pedestrians and the target.

Why not RVO2 through `pyrvo`: it steps one world at a time through a Python loop of agents, while the batch
world steps B worlds at once; this model is a handful of (B, A, *) numpy operations per step. Social force alone
lets bodies touch under pressure, so each step ends with a projection that separates overlapping agents and
pushes agents out of walls: pedestrians and the target never interpenetrate each other or static geometry.
Robots are repulsors the agents see (like people see a robot) but are not projected against, so a robot that
drives into a person is reported as colliding.

Shapes: B worlds, A agents, S segments, pillars (B, C, 3) and bodies (B, K, 3) as cx, cy, r, all padded; a padded
agent, pillar or body has radius 0 and is ignored; a padded segment lies far away.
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
    projection_iterations: int = 3


def _closest_on_segments(pos: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(B, A, 2), (B, S, 4) -> (B, A, S, 2) vector from the closest segment point to each agent."""
    a = segments[:, None, :, 0:2]
    d = segments[:, None, :, 2:4] - a
    rel = pos[:, :, None, :] - a
    t = np.clip(np.sum(rel * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-12), 0.0, 1.0)
    return rel - t[..., None] * d


def _anisotropic(n_from_other: np.ndarray, heading: np.ndarray, lam: float) -> np.ndarray:
    # w = lam + (1 - lam) (1 + cos phi) / 2, phi between the agent's heading and the direction to the other.
    cos_phi = -np.sum(n_from_other * heading[:, :, None, :], axis=-1)
    return lam + (1.0 - lam) * 0.5 * (1.0 + cos_phi)


def social_force_step(pos: np.ndarray, vel: np.ndarray, goal: np.ndarray, v_pref: np.ndarray, radius: np.ndarray,
                      segments: np.ndarray, pillars: np.ndarray, bodies: np.ndarray, dt: float,
                      p: SocialForceParams = SocialForceParams()) -> tuple[np.ndarray, np.ndarray]:
    """One step: (B, A, 2) positions and velocities -> new positions and velocities. Speeds stay <= v_pref."""
    active = radius > 0
    to_goal = goal - pos
    dist_goal = np.linalg.norm(to_goal, axis=-1)
    e_goal = to_goal / np.maximum(dist_goal, 1e-9)[..., None]
    desired_speed = v_pref * np.clip(dist_goal / p.arrive_distance, 0.0, 1.0)
    force = (desired_speed[..., None] * e_goal - vel) / p.tau

    speed = np.linalg.norm(vel, axis=-1)
    heading = np.where((speed > 1e-6)[..., None], vel / np.maximum(speed, 1e-9)[..., None], e_goal)

    # Agent-agent repulsion, exponential in the gap between the bodies.
    rel = pos[:, :, None, :] - pos[:, None, :, :]
    d = np.linalg.norm(rel, axis=-1)
    n = rel / np.maximum(d, 1e-9)[..., None]
    gap = d - (radius[:, :, None] + radius[:, None, :])
    pair = active[:, :, None] & active[:, None, :] & ~np.eye(pos.shape[1], dtype=bool)[None]
    mag = np.where(pair, p.agent_strength * np.exp(-gap / p.agent_range), 0.0)
    mag *= _anisotropic(n, heading, p.anisotropy)
    force += np.sum(mag[..., None] * n, axis=2)

    # Circles: static pillars and robot bodies, same law as agents.
    circles = np.concatenate([pillars, bodies], axis=1)
    if circles.shape[1]:
        rel_c = pos[:, :, None, :] - circles[:, None, :, 0:2]
        d_c = np.linalg.norm(rel_c, axis=-1)
        n_c = rel_c / np.maximum(d_c, 1e-9)[..., None]
        gap_c = d_c - circles[:, None, :, 2] - radius[:, :, None]
        mag_c = np.where(circles[:, None, :, 2] > 0, p.agent_strength * np.exp(-gap_c / p.agent_range), 0.0)
        mag_c *= _anisotropic(n_c, heading, p.anisotropy)
        force += np.sum(mag_c[..., None] * n_c, axis=2)

    # Walls: from the closest point of every segment.
    if segments.shape[1]:
        rel_w = _closest_on_segments(pos, segments)
        d_w = np.linalg.norm(rel_w, axis=-1)
        n_w = rel_w / np.maximum(d_w, 1e-9)[..., None]
        mag_w = p.wall_strength * np.exp(-(d_w - radius[:, :, None]) / p.wall_range)
        force += np.sum(mag_w[..., None] * n_w, axis=2)

    accel = np.linalg.norm(force, axis=-1)
    force *= (np.minimum(1.0, p.accel_max / np.maximum(accel, 1e-9)))[..., None]
    new_vel = vel + force * dt
    new_speed = np.linalg.norm(new_vel, axis=-1)
    new_vel *= np.minimum(1.0, v_pref / np.maximum(new_speed, 1e-9))[..., None]
    new_vel[~active] = 0.0
    new_pos = pos + new_vel * dt
    new_pos = _project(new_pos, radius, active, segments, pillars, p.projection_iterations)
    # The velocity is what the agent actually did, projection included.
    return new_pos, np.where(active[..., None], (new_pos - pos) / dt, 0.0)


def _project(pos, radius, active, segments, pillars, iterations) -> np.ndarray:
    """Separate overlapping agents and push agents out of walls and static pillars (robots excluded)."""
    pair = active[:, :, None] & active[:, None, :] & ~np.eye(pos.shape[1], dtype=bool)[None]
    for _ in range(iterations):
        rel = pos[:, :, None, :] - pos[:, None, :, :]
        d = np.linalg.norm(rel, axis=-1)
        # Half the overlap each, plus a hair so that touching bodies end apart.
        overlap = np.maximum(np.where(pair, radius[:, :, None] + radius[:, None, :] - d, 0.0), 0.0)
        push = np.where(overlap > 0, 0.5 * overlap + 5e-4, 0.0)
        rel_w = _closest_on_segments(pos, segments)
        d_w = np.linalg.norm(rel_w, axis=-1)
        push_w = np.where(active[:, :, None], np.maximum(radius[:, :, None] + 1e-3 - d_w, 0.0), 0.0)
        rel_c = pos[:, :, None, :] - pillars[:, None, :, 0:2]
        d_c = np.linalg.norm(rel_c, axis=-1)
        push_c = np.where(active[:, :, None] & (pillars[:, None, :, 2] > 0),
                          np.maximum(pillars[:, None, :, 2] + radius[:, :, None] + 1e-3 - d_c, 0.0), 0.0)
        if not (push.any() or push_w.any() or push_c.any()):
            break
        pos = pos + np.sum(push[..., None] * rel / np.maximum(d, 1e-9)[..., None], axis=2)
        pos = pos + np.sum(push_w[..., None] * rel_w / np.maximum(d_w, 1e-9)[..., None], axis=2)
        pos = pos + np.sum(push_c[..., None] * rel_c / np.maximum(d_c, 1e-9)[..., None], axis=2)
    return pos
