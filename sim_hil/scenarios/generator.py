"""A randomised scene per seed: a walled room with boxes, pillars, wall pieces and convex blocks of random
count, size and pose; a target walking random goals; robots spawned behind it; an optional crowd."""

from __future__ import annotations

import math

import numpy as np

from msgs.geometry import Pose2D
from sim_hil.scenarios.model import PedestrianSpec, Region, Scenario, SuccessSpec, TargetSpec
from sim_hil.world.geometry import Circle, Polygon, Rectangle, Segment, StaticMap

CLEARANCE = 1.0  # m kept free around the target's start and every robot spawn
TRIES = 500


def _random_shape(rng: np.random.Generator, center: np.ndarray):
    kind = rng.integers(4)
    c = (float(center[0]), float(center[1]))
    if kind == 0:
        return Rectangle(
            c,
            (float(rng.uniform(0.3, 1.6)), float(rng.uniform(0.3, 1.2))),
            float(rng.uniform(-math.pi, math.pi)),
        )
    if kind == 1:
        return Circle(c, float(rng.uniform(0.15, 0.5)))
    if kind == 2:
        a, half = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 1.5)
        d = half * np.array([math.cos(a), math.sin(a)])
        return Segment(tuple(center - d), tuple(center + d))
    n = int(rng.integers(3, 7))
    angles = np.sort(rng.uniform(-math.pi, math.pi, n))
    radii = rng.uniform(0.3, 0.8, n)
    # Sorted angles around a centre with positive radii make a star-shaped (simple) polygon.
    return Polygon(
        tuple(
            (float(c[0] + r * math.cos(t)), float(c[1] + r * math.sin(t)))
            for t, r in zip(angles, radii, strict=True)
        )
    )


def random_scenario(
    rng_seed: int,
    n_robots: int = 1,
    n_pedestrians: int = 0,
    n_obstacles: tuple[int, int] = (3, 8),
    size: tuple[float, float] = (12.0, 12.0),
    duration: float = 60.0,
) -> Scenario:
    """A new scene for `rng_seed` (the same seed gives the same scene). n_obstacles: inclusive count range."""
    rng = np.random.default_rng(rng_seed)
    w, h = size
    room = Region(-w / 2, -h / 2, w / 2, h / 2)
    inner = room.shrunk(1.0)
    heading = float(rng.uniform(-math.pi, math.pi))
    target_xy = inner.shrunk(1.0).sample(rng)
    robots = []
    for k in range(n_robots):
        back = 1.2 + 0.8 * (k // 3)
        side = 0.8 * ((k % 3) - 1)
        c, s = math.cos(heading), math.sin(heading)
        x = target_xy[0] - c * back - s * side
        y = target_xy[1] - s * back + c * side
        robots.append(
            Pose2D(
                float(np.clip(x, inner.xmin, inner.xmax)), float(np.clip(y, inner.ymin, inner.ymax)), heading
            )
        )
    keep_free = [target_xy] + [np.array([p.x, p.y]) for p in robots]

    shapes = [Rectangle((0.0, 0.0), (w, h))]
    count = int(rng.integers(n_obstacles[0], n_obstacles[1] + 1))
    for _ in range(count):
        for _ in range(TRIES):
            shape = _random_shape(rng, inner.sample(rng))
            m = StaticMap.from_shapes([shape])
            if m.distance(np.array(keep_free)).min() > CLEARANCE:
                shapes.append(shape)
                break
    m = StaticMap.from_shapes(shapes)
    goals = []
    for _ in range(4):
        g = inner.sample(rng)
        for _ in range(TRIES):
            if m.distance(g[None])[0] > 0.6:
                break
            g = inner.sample(rng)
        goals.append((float(g[0]), float(g[1])))
    target = TargetSpec(
        Pose2D(float(target_xy[0]), float(target_xy[1]), heading),
        tuple(goals),
        float(rng.uniform(0.2, 0.4)),
        after_last="random",
        goal_region=inner,
    )
    peds = PedestrianSpec(n_pedestrians, (inner,), (inner,)) if n_pedestrians else PedestrianSpec()
    return Scenario(
        name=f"random-{rng_seed}",
        shapes=tuple(shapes),
        robots=tuple(robots),
        target=target,
        bounds=room,
        duration=duration,
        description="randomised room",
        pedestrians=peds,
        success=SuccessSpec("follow"),
    )
