"""`World`: one simulated world, the single-world face of `BatchWorld` (B = 1), with message-level sensors."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from msgs.messages import LaserScan, WheelState
from sim_hil.world.batch import BatchWorld
from sim_hil.world.crowd import SocialForceParams
from sim_hil.world.geometry import StaticMap
from sim_hil.world.raycast import scan_batch
from sim_hil.world.specs import RobotSpec

# m: the wall `scan_ranges_target_behind_wall` puts between each lidar and the target: wider than any body the
# tracker takes for the target (tracker.max_width, 0.8 m), and no wider, for a wider wall hides more of the
# people around the target (docs/decisions/0001-occluded-target-behind-a-wall.md)
WALL_WIDTH = 1.0

if TYPE_CHECKING:
    from sim_hil.scenarios.model import Scenario


@dataclass(frozen=True, slots=True, eq=False)
class StepInfo:
    collided: np.ndarray  # (R,) bool: robot i collided during this step
    kinds: np.ndarray  # (R, 4) bool, columns in sim_hil.world.KINDS order
    collision_kinds: list  # (robot_index, kind) with kind in {"obstacle", "pedestrian", "robot", "target"}


class World:
    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        n_robots: int | None = None,
        robot_spec: RobotSpec | None = None,
        crowd: SocialForceParams | None = None,
    ):
        self.batch = BatchWorld([scenario], seed=seed, n_robots=n_robots, robot_spec=robot_spec, crowd=crowd)
        self.scenario = scenario
        self.dt = self.batch.dt
        self.n_robots = self.batch.n_robots
        self.robot_spec = self.batch.robot_spec

    def reset(self, scenario: Scenario | None = None) -> None:
        """A new episode, drawn from the same generators (so episode k after seed s is reproducible)."""
        self.batch.reset(0, scenario)
        self.scenario = self.batch.scenario(0)

    def step(self, commands) -> StepInfo:
        commands = np.asarray(commands, dtype=np.float64).reshape(1, self.n_robots, 2)
        info = self.batch.step(commands)
        return StepInfo(info.collided[0], info.kinds[0], [(i, k) for _, i, k in info.collision_kinds])

    @property
    def time(self) -> float:
        return float(self.batch.time[0])

    @property
    def step_count(self) -> int:
        return int(self.batch.step_count[0])

    # ----- sensors ----------------------------------------------------------------------------------------
    def scan_ranges(self) -> np.ndarray:
        """(R, beams) float32 ranges of every robot's lidar now (inf = no return)."""
        return self.batch.scan_ranges()[0]

    def scan_ranges_target_behind_wall(self, width: float = WALL_WIDTH) -> np.ndarray:
        """`scan_ranges` with the target behind a wall: each lidar sees, in place of the target, a flat wall
        `width` wide, square to its line of sight to the target's centre and touching the target's near side
        (so it hides the target from that lidar wherever the robot goes). A beam the wall stops returns from
        it, with the noise the world drew for the beam (none where the beam had no return; a dropout stays a
        dropout); the others are unchanged. Only the lidars see the walls: the target still walks and
        collides, but a robot would have to pass through the wall it sees to touch it."""
        lidar = self.robot_spec.lidar
        sensors = self.batch.sensor_poses()[0]
        target = self.target_pose[:2]
        away = target - sensors[:, :2]
        away /= np.maximum(np.hypot(*away.T), 1e-9)[:, None]
        middle = target - self.target_radius * away
        along = 0.5 * width * np.stack([-away[:, 1], away[:, 0]], axis=1)
        walls = np.concatenate([middle - along, middle + along], axis=1)  # (R, 4), robot i's wall in row i
        # each lidar against its own wall only (one world each on the raycaster's batch axis); the rest of the
        # scene is in the world's noise-free ranges
        R = len(sensors)
        to_wall = scan_batch(sensors[:, None], walls[:, None], np.ones(R), np.zeros((R, 0, 3)), np.zeros(R),
                             np.zeros((R, 0)), lidar.angle_min, lidar.angle_increment, lidar.beams,
                             lidar.range_max)[:, 0]
        seen = self.batch.scan_ranges_noise_free()[0]
        ranges = self.scan_ranges().copy()
        wall = to_wall < seen
        # each beam's noise as the world drew it (inf: a dropout, which stays one)
        noise = np.subtract(ranges, seen, out=np.zeros_like(ranges), where=np.isfinite(seen))
        ranges[wall] = to_wall[wall] + noise[wall]
        ranges[(ranges < lidar.range_min) | (ranges > lidar.range_max)] = np.inf
        return ranges

    def scan(self, i: int, ranges: np.ndarray | None = None) -> LaserScan:
        """Robot i's lidar at `time`, in its `laser` frame (mount: robot_spec.lidar.mount). `ranges`: (R,
        beams) to use instead of `scan_ranges()` (`scan_ranges_target_behind_wall()`)."""
        return self.scans(ranges, robots=(i,))[0]

    def scans(self, ranges: np.ndarray | None = None, robots: Sequence[int] | None = None) -> list[LaserScan]:
        """`scan(i, ranges)` for every robot i in `robots` (default: all, in order), the shared header made
        once."""
        lidar = self.robot_spec.lidar
        rows = self.scan_ranges() if ranges is None else ranges
        header = dict(
            stamp=self.time,
            angle_min=lidar.angle_min,
            angle_increment=lidar.angle_increment,
            range_min=lidar.range_min,
            range_max=lidar.range_max,
            time_increment=0.0,
            scan_time=1.0 / lidar.rate_hz,
            frame_id="laser",
        )
        robots = range(self.n_robots) if robots is None else robots
        return [LaserScan(ranges=rows[i].copy(), **header) for i in robots]

    def wheel_state(self, i: int) -> WheelState:
        b = self.batch
        return WheelState(
            self.time,
            float(b.wheel_positions[0, i, 0]),
            float(b.wheel_positions[0, i, 1]),
            float(b.wheel_velocities[0, i, 0]),
            float(b.wheel_velocities[0, i, 1]),
        )

    def wheel_states(self) -> list[WheelState]:
        """`wheel_state(i)` of every robot, in order."""
        return self.batch.wheel_states()[0]

    # ----- ground truth -----------------------------------------------------------------------------------
    @property
    def robot_poses(self) -> np.ndarray:
        return self.batch.robot_poses[0].copy()

    @property
    def robot_velocities(self) -> np.ndarray:
        return self.batch.robot_velocities[0].copy()

    @property
    def target_pose(self) -> np.ndarray:
        return self.batch.target_pose[0]

    @property
    def target_velocity(self) -> np.ndarray:
        return self.batch.target_velocity[0]

    @property
    def target_radius(self) -> float:
        return float(self.batch.agent_radius[0, 0])

    @property
    def pedestrian_positions(self) -> np.ndarray:
        return self.batch.pedestrians(0)[0]

    @property
    def pedestrian_velocities(self) -> np.ndarray:
        return self.batch.pedestrians(0)[1]

    @property
    def pedestrian_radius(self) -> np.ndarray:
        """(P,) radii."""
        return self.batch.pedestrians(0)[2]

    @property
    def scripted_robot_positions(self) -> np.ndarray:
        return self.batch.scripted_robots(0)[0]

    @property
    def static_map(self) -> StaticMap:
        return self.batch.static_map(0)

    def static_distance(self, points) -> np.ndarray:
        """(N, 2) points -> (N,) distance to the nearest static geometry (walls, boxes, pillars)."""
        return self.static_map.distance(points)

    def line_of_sight(self, p, q) -> bool:
        """True when no static geometry and no pedestrian lies between p and q."""
        return self.batch.line_of_sight(0, p, q)
