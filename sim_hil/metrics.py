"""Episode metrics of the paper's Tables I-III, on plain arrays so that hand-built trajectories can be
checked.

Shapes: T samples (one per control step, taken after the step), R robots, P pedestrians; static geometry as
segments (S, 4) and solid circles (C, 3), as in `sim_hil.world.StaticMap`. The definitions are repeated in
docs/evaluation.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_hil.world.batch import KINDS
from sim_hil.world.geometry import StaticMap, segment_hits_circles, segments_cross, static_distance
from sim_hil.world.recording import EpisodeRecord
from sim_hil.world.specs import LidarSpec, RobotSpec

COMFORT_BAND = (0.5, 3.0)  # m, the comfortable following distance


def following_mask(
    robots: np.ndarray,
    target: np.ndarray,
    static: StaticMap,
    lidar: LidarSpec,
    pedestrians: np.ndarray | None = None,
    pedestrian_radius=0.25,
    robot_radius: float | None = None,
    band: tuple[float, float] = COMFORT_BAND,
) -> np.ndarray:
    """(T, R) bool: robot i keeps following at step t.

    It does when all of these hold: the target's centre lies inside the lidar's field of view (bearing from
    the lidar, mounted at `lidar.mount`, within +-fov/2) and range (lidar-to-target distance <= range_max);
    the segment from the lidar to the target's centre crosses no static geometry, no pedestrian and, when
    `robot_radius` is given, no other robot's body; and the robot-centre-to-target-centre distance lies in
    `band`.

    robots (T, R, 3), target (T, 2) or (T, 3), pedestrians (T, P, 2), pedestrian_radius float or (P,).
    """
    robots = np.asarray(robots, dtype=np.float64)
    T, R = robots.shape[:2]
    tgt = np.asarray(target, dtype=np.float64)[:, :2]
    m = lidar.mount
    c, s = np.cos(robots[..., 2]), np.sin(robots[..., 2])
    sensor = np.stack([robots[..., 0] + c * m.x - s * m.y, robots[..., 1] + s * m.x + c * m.y], axis=-1)
    to_target = tgt[:, None, :] - sensor
    sensor_range = np.linalg.norm(to_target, axis=-1)
    bearing = np.arctan2(to_target[..., 1], to_target[..., 0]) - (robots[..., 2] + m.theta)
    bearing = (bearing + math.pi) % (2.0 * math.pi) - math.pi
    in_fov = np.ones((T, R), dtype=bool) if lidar.full_circle else np.abs(bearing) <= 0.5 * lidar.fov + 1e-12
    distance = np.linalg.norm(tgt[:, None, :] - robots[..., :2], axis=-1)
    ok = in_fov & (sensor_range <= lidar.range_max) & (distance >= band[0]) & (distance <= band[1])

    p = sensor.reshape(-1, 2)
    q = np.repeat(tgt, R, axis=0)
    blocked = segments_cross(p, q, static.segments)
    if len(static.circles):
        blocked |= segment_hits_circles(p, q, static.circles[:, :2], static.circles[:, 2])
    if pedestrians is not None and np.shape(pedestrians)[1]:
        peds = np.repeat(np.asarray(pedestrians, dtype=np.float64), R, axis=0)
        radii = np.broadcast_to(np.asarray(pedestrian_radius, dtype=np.float64), peds.shape[:2])
        blocked |= segment_hits_circles(p, q, peds, radii)
    if robot_radius is not None and R > 1:
        others = np.repeat(robots[..., :2], R, axis=0)  # (T*R, R, 2): all robots, for each viewer
        radii = np.where(np.tile(np.eye(R, dtype=bool), (T, 1)), 0.0, robot_radius)
        blocked |= segment_hits_circles(p, q, others, radii)
    return ok & ~blocked.reshape(T, R)


@dataclass(frozen=True, slots=True, eq=False)
class FollowingScore:
    """team: 100 x (steps where at least one robot follows) / all steps. per_robot: 100 x each robot's
    following steps / all steps, (R,). per_robot_mean: the mean of per_robot."""

    team: float
    per_robot: np.ndarray
    per_robot_mean: float


def following_score(mask: np.ndarray) -> FollowingScore:
    """The paper's Following Score = m / N x 100 from a (T, R) following mask."""
    mask = np.asarray(mask, dtype=bool)
    per_robot = 100.0 * mask.mean(axis=0)
    return FollowingScore(float(100.0 * mask.any(axis=1).mean()), per_robot, float(per_robot.mean()))


def obstacle_clearance(
    robots: np.ndarray,
    static: StaticMap,
    pedestrians: np.ndarray | None = None,
    pedestrian_radius=0.25,
    robot_radius: float = 0.0,
) -> np.ndarray:
    """(T, R) distance from each robot to its closest obstacle: the nearest static surface or pedestrian body
    surface, measured from the robot's centre, minus `robot_radius` (give it for body-to-body gaps)."""
    robots = np.asarray(robots, dtype=np.float64)
    T, R = robots.shape[:2]
    xy = robots[..., :2].reshape(-1, 2)
    best = static_distance(xy, static.segments, static.circles).reshape(T, R)
    if pedestrians is not None and np.shape(pedestrians)[1]:
        peds = np.asarray(pedestrians, dtype=np.float64)
        d = np.linalg.norm(robots[:, :, None, :2] - peds[:, None, :, :], axis=-1)
        d = d - np.broadcast_to(np.asarray(pedestrian_radius, dtype=np.float64), (peds.shape[1],))
        best = np.minimum(best, np.maximum(d, 0.0).min(axis=-1))
    return best - robot_radius


@dataclass(frozen=True, slots=True, eq=False)
class AverageDistance:
    """per_robot (R,): each robot's clearance averaged over the episode; mean: their mean (the table's
    value)."""

    per_robot: np.ndarray
    mean: float


def average_obstacle_distance(clearance: np.ndarray) -> AverageDistance:
    per_robot = np.asarray(clearance, dtype=np.float64).mean(axis=0)
    return AverageDistance(per_robot, float(per_robot.mean()))


def collision_counts(collisions: np.ndarray) -> dict[str, int]:
    """Collision events by kind from (T, R, 4) contact flags (columns in KINDS order): an event is a step
    where a robot touches that kind of thing and did not at the step before (a robot held against a wall for
    ten steps is one event). Also "total" and "robots_collided" (robots with at least one event)."""
    c = np.asarray(collisions, dtype=bool)
    before = np.concatenate([np.zeros_like(c[:1]), c[:-1]], axis=0)
    events = c & ~before
    out = {kind: int(events[..., k].sum()) for k, kind in enumerate(KINDS)}
    out["total"] = int(events.sum())
    out["robots_collided"] = int(events.any(axis=(0, 2)).sum())
    return out


def longest_lost_time(team_following: np.ndarray, dt: float) -> float:
    """Longest run of consecutive steps in which no robot follows, in seconds."""
    longest = run = 0
    for f in np.asarray(team_following, dtype=bool):
        run = 0 if f else run + 1
        longest = max(longest, run)
    return longest * dt


def follow_success(
    team_following: np.ndarray, collisions: np.ndarray, dt: float, max_lost_time: float
) -> bool:
    """Formation scenes (Table II): no robot collides with anything during the episode, and the team never
    goes longer than `max_lost_time` without at least one robot following the target."""
    return (
        not np.asarray(collisions, dtype=bool).any()
        and longest_lost_time(team_following, dt) <= max_lost_time + 1e-9
    )


def catch_outcome(
    robots: np.ndarray, target: np.ndarray, collisions: np.ndarray, times: np.ndarray, catch_distance: float
) -> tuple[bool, float]:
    """Local-planner scenes (Table I): success when some robot's centre comes within `catch_distance` of the
    target's centre, with no collision of any robot up to and including that step. Returns (success, time):
    time is that step's time in seconds, or nan when the target was never caught."""
    robots = np.asarray(robots, dtype=np.float64)
    d = np.linalg.norm(robots[..., :2] - np.asarray(target, dtype=np.float64)[:, None, :2], axis=-1)
    caught = np.nonzero((d <= catch_distance).any(axis=1))[0]
    if len(caught) == 0:
        return False, math.nan
    k = int(caught[0])
    return not bool(np.asarray(collisions, dtype=bool)[: k + 1].any()), float(times[k])


def episode_metrics(
    rec: EpisodeRecord,
    static: StaticMap,
    spec: RobotSpec,
    success_kind: str = "follow",
    catch_distance: float = 1.0,
    max_lost_time: float = 3.0,
    band: tuple[float, float] = COMFORT_BAND,
) -> dict:
    """Every metric of one recorded episode, as a JSON-ready dict."""
    mask = following_mask(
        rec.robots, rec.target, static, spec.lidar, rec.pedestrians, rec.pedestrian_radius, spec.radius, band
    )
    score = following_score(mask)
    clearance = average_obstacle_distance(
        obstacle_clearance(rec.robots, static, rec.pedestrians, rec.pedestrian_radius, spec.radius)
    )
    dt = float(rec.times[1] - rec.times[0]) if len(rec.times) > 1 else float(rec.times[0])
    if success_kind == "catch":
        success, time = catch_outcome(rec.robots, rec.target, rec.collisions, rec.times, catch_distance)
    else:
        success, time = (
            follow_success(mask.any(axis=1), rec.collisions, dt, max_lost_time),
            float(rec.times[-1]),
        )
    return {
        "following_score": score.team,
        "following_score_per_robot": score.per_robot.tolist(),
        "following_score_per_robot_mean": score.per_robot_mean,
        "average_distance": clearance.mean,
        "average_distance_per_robot": clearance.per_robot.tolist(),
        "collisions": collision_counts(rec.collisions),
        "success": bool(success),
        "time": time,
    }
