"""What a scenario is: geometry, spawn poses, the target's route, the crowd, scripted robots, duration.

Plain frozen data. Anything random (pedestrian spawns, random movers) is drawn by the world from its seed, so
one scenario gives a different but reproducible episode per seed. The TOML form is in docs/scenarios.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from msgs.geometry import Pose2D
from sim_hil.world.geometry import Shape, StaticMap
from sim_hil.world.specs import RobotSpec

AFTER_LAST = ("stop", "loop", "random")
SUCCESS_KINDS = ("follow", "catch")


@dataclass(frozen=True, slots=True)
class Region:
    """An axis-aligned box, metres."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return np.array([rng.uniform(self.xmin, self.xmax), rng.uniform(self.ymin, self.ymax)])

    def shrunk(self, margin: float) -> Region:
        return Region(self.xmin + margin, self.ymin + margin, self.xmax - margin, self.ymax - margin)


@dataclass(frozen=True, slots=True)
class TargetSpec:
    """The person (or lead robot) being followed: walks its goals in order at `speed` (<= 0.4 m/s, the
    paper)."""

    start: Pose2D
    goals: tuple[tuple[float, float], ...] = ()
    speed: float = 0.3
    radius: float = 0.25
    after_last: str = "stop"  # "stop" | "loop" | "random" (random goals in goal_region, else in the bounds)
    goal_region: Region | None = None


@dataclass(frozen=True, slots=True)
class PedestrianSpec:
    count: int = 0
    spawn_regions: tuple[Region, ...] = ()
    goal_regions: tuple[Region, ...] = ()  # empty: the spawn regions
    speed: tuple[float, float] = (0.5, 1.2)  # preferred speed drawn uniformly per pedestrian, m/s
    radius: float = 0.25


@dataclass(frozen=True, slots=True)
class ScriptedRobot:
    """A robot that is not under test: drives its waypoints in straight lines at `speed`, yielding to the
    target, pedestrians and other scripted robots (sim_hil.world.movers), not to the robots under test."""

    start: tuple[float, float]
    waypoints: tuple[tuple[float, float], ...]
    speed: float = 0.5
    delay: float = 0.0  # s before it sets off
    radius: float = 0.2


@dataclass(frozen=True, slots=True)
class RandomMovers:
    """`count` scripted robots drawn per episode: each starts on the circle (center, radius) at a random angle
    and drives straight through a point within `spread` of the centre, on to the far side."""

    count: int = 0
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 5.0
    spread: float = 1.0
    speed: tuple[float, float] = (0.3, 0.6)
    delay: tuple[float, float] = (0.0, 5.0)
    body_radius: float = 0.2


@dataclass(frozen=True, slots=True)
class SuccessSpec:
    """How an episode succeeds: "follow" (formation scenes: no collision and the team never loses the target
    for longer than max_lost_time) or "catch" (local-planner scenes: the robot comes within catch_distance of
    the target before the duration ends, without a collision)."""

    kind: str = "follow"
    catch_distance: float = 1.0
    max_lost_time: float = 3.0


@dataclass(frozen=True, slots=True, eq=False)
class Scenario:
    name: str
    shapes: tuple[Shape, ...]
    robots: tuple[Pose2D, ...]
    target: TargetSpec
    bounds: Region
    duration: float = 30.0
    dt: float = 0.1
    description: str = ""
    robot_spec: RobotSpec = field(default_factory=RobotSpec)
    pedestrians: PedestrianSpec = field(default_factory=PedestrianSpec)
    scripted_robots: tuple[ScriptedRobot, ...] = ()
    random_movers: RandomMovers = field(default_factory=RandomMovers)
    success: SuccessSpec = field(default_factory=SuccessSpec)

    def static_map(self) -> StaticMap:
        return StaticMap.from_shapes(self.shapes)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))
