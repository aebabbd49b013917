"""The local-planner evaluation (the paper's Table II) and the robot-side sensing it shares with training.

`BatchSensing` is what each simulated robot computes from its own sensors, for every robot of a `BatchWorld`
at once, with the onboard code: encoder odometry (`onboard.odometry`), each scan's beams taken into the odom
frame (`onboard.perception.beams_to_odom`), the K-scan map stack (`stack_grids`), the goal history in the
current base_link frame, and the observation (`onboard.observation.build_observation`). The trainer
(`models.env`) and this evaluation both use it, so a policy is scored on exactly the numbers it was trained
on.

`evaluate_local` runs the scenes `passing`, `crossing` and `random`: one robot catches a forward-moving target
while scripted robots come head-on, across, or from random directions. An episode succeeds when the robot
comes within the scene's `catch_distance` of the target before the scene's duration ends, without any
collision. The robot's goal each step is the target's true position, measured relative to the robot as its
tracker would. No safety governor: this scores the planner alone. The planner is any object with `act(views)
-> (N, 2) (v, w)`; this module never imports `models` (DESIGN.md: sim_hil does not depend on the trainer).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from msgs.messages import LaserScan
from onboard.classical_planner import DwaConfig, DynamicWindowPlanner
from onboard.observation import ObservationSpec, build_observation
from onboard.odometry import DiffDriveOdometry, OdometryConfig
from onboard.perception import beams_to_odom, scan_to_points, stack_grids, to_body
from onboard.policy import OnnxPolicy, action_to_command
from sim_hil.scenarios import Scenario, load_scenario
from sim_hil.world import BatchWorld, RobotSpec

LOCAL_SCENES = ("passing", "crossing", "random")


@dataclass(frozen=True, slots=True, eq=False)
class RobotViews:
    """What N robots know this step (N = worlds x robots, world-major).

    obs: the policy input, batched: maps (N, 1, K, H, W), goals (N, L, 2), velocity (N, 2)
    points: N arrays (n_i, 2) of the latest scan's returns in base_link (for the classical planner)
    goal: (N, 2) newest goal in base_link, metres; velocity: (N, 2) odometry (v, w)
    clearance: (N,) distance from the robot centre to the nearest scan return, metres (inf: none)
    """

    obs: dict[str, np.ndarray]
    points: list[np.ndarray]
    goal: np.ndarray
    velocity: np.ndarray
    clearance: np.ndarray


class LocalPlanner(Protocol):
    def act(self, views: RobotViews) -> np.ndarray:
        """(N, 2) commands (v, w) for the N robots in `views`."""
        ...


class BatchSensing:
    """Odometry, map stacks and goal histories of all robots of a `BatchWorld`, in each robot's odom frame.

    Each robot's odom frame starts at its spawn pose (`anchors`). A goal is measured relative to the robot's
    true pose, as its target tracker measures the target, and stored in the odom frame through the odometry
    pose: the goal history and the map stack then move with the robot's own odometry, noise included, while
    the slow drift of a 40-s run does not turn a catch scene into a dead-reckoning test. The world's encoders
    and lidar are read at the same instant (both after `step`), so the odometry pose is the pose at scan time.
    """

    def __init__(self, spec: ObservationSpec, robot_spec: RobotSpec, n_worlds: int, n_robots: int) -> None:
        self.spec, self.robot_spec = spec, robot_spec
        self.B, self.R = n_worlds, n_robots
        lidar = robot_spec.lidar
        self.mount = lidar.mount
        self.odom_cfg = OdometryConfig(wheel_radius=robot_spec.wheel_radius,
                                       track_width=robot_spec.track_width)
        self.odometry = [[DiffDriveOdometry(self.odom_cfg) for _ in range(n_robots)] for _ in range(n_worlds)]
        self.anchors = np.zeros((n_worlds, n_robots, 3))
        self.pose = np.zeros((n_worlds, n_robots, 3))  # odom frame
        self.velocity = np.zeros((n_worlds, n_robots, 2))
        self.scans = np.full((n_worlds, n_robots, spec.frames, lidar.beams, 2), np.nan)
        self.goals = np.zeros((n_worlds, n_robots, spec.goal_history, 2))  # odom frame, oldest first
        self.points: list[list[np.ndarray]] = [[np.zeros((0, 2))] * n_robots for _ in range(n_worlds)]
        self.clearance = np.full((n_worlds, n_robots), np.inf)
        self._fresh = np.ones((n_worlds, n_robots), dtype=bool)  # map stack / goal history to be filled

    def reset_world(self, b: int, spawn_poses: np.ndarray) -> None:
        """New episode in world b: fresh odometry anchored at the spawn poses (R, 3)."""
        self.odometry[b] = [DiffDriveOdometry(self.odom_cfg) for _ in range(self.R)]
        self.anchors[b] = spawn_poses
        self.pose[b] = 0.0
        self.velocity[b] = 0.0
        self.goals[b] = np.nan
        self._fresh[b] = True

    def reset_robot(self, b: int, i: int, pose: np.ndarray) -> None:
        """Robot i of world b was placed at `pose` (world frame): fresh odometry anchored there, map stack and
        goal history refilled at the next `sense` / `push_goals`."""
        self.odometry[b][i] = DiffDriveOdometry(self.odom_cfg)
        self.anchors[b, i] = pose
        self.pose[b, i] = 0.0
        self.velocity[b, i] = 0.0
        self.goals[b, i] = np.nan
        self._fresh[b, i] = True

    def restart_goal(self, b: int, i: int) -> None:
        """Robot i of world b gets a new goal: its history restarts, filled at the next `push_goals`."""
        self.goals[b, i] = np.nan

    def sense(self, world: BatchWorld, worlds=None) -> None:
        """Read encoders and lidar of every robot after a world step, or of the `worlds` (indices) just
        reset."""
        lidar = self.robot_spec.lidar
        ranges = world.scan_ranges()
        states = world.wheel_states()
        for b in range(self.B) if worlds is None else worlds:
            for i in range(self.R):
                odo = self.odometry[b][i]
                odom = odo.update(states[b][i])
                if odom is not None:
                    self.pose[b, i] = (odom.pose.x, odom.pose.y, odom.pose.theta)
                    self.velocity[b, i] = (odom.v, odom.w)
                scan = LaserScan(float(world.time[b]), lidar.angle_min, lidar.angle_increment,
                                 lidar.range_min, lidar.range_max, ranges[b, i])
                beams = beams_to_odom(scan, self.mount, self.pose[b, i])
                if self._fresh[b, i]:  # onboard.perception.MapStack: the first scan fills the missing frames
                    self.scans[b, i] = beams
                else:
                    self.scans[b, i, :-1] = self.scans[b, i, 1:]
                    self.scans[b, i, -1] = beams
                pts = scan_to_points(scan, self.mount)
                self.points[b][i] = pts
                self.clearance[b, i] = np.sqrt((pts ** 2).sum(axis=1).min()) if len(pts) else np.inf
                self._fresh[b, i] = False

    def world_to_odom(self, xy_world: np.ndarray, true_poses: np.ndarray) -> np.ndarray:
        """(B, R, 2) world points -> each robot's odom frame: measured relative to the robot's true pose (as
        its target tracker measures the target) and placed through its odometry pose."""
        rel = to_body(np.asarray(xy_world, dtype=np.float64)[:, :, None, :], true_poses)[:, :, 0, :]
        c, s = np.cos(self.pose[..., 2]), np.sin(self.pose[..., 2])
        return np.stack([self.pose[..., 0] + c * rel[..., 0] - s * rel[..., 1],
                         self.pose[..., 1] + s * rel[..., 0] + c * rel[..., 1]], axis=-1)

    def push_goals(self, goals_world: np.ndarray, true_poses: np.ndarray,
                   only: np.ndarray | None = None) -> None:
        """This step's goals (B, R, 2, world frame) into the histories (a fresh history is filled with them);
        `true_poses` (B, R, 3): the robots' poses in the world. `only` (B, R) bool: fill just the fresh
        histories of these robots, leaving the others as they are (a new goal within the same step)."""
        g = self.world_to_odom(goals_world, true_poses)
        restart = np.isnan(self.goals[..., -1, 0])
        if only is None:
            self.goals[:, :, :-1] = self.goals[:, :, 1:]
            self.goals[:, :, -1] = g
        else:
            restart &= only
        self.goals[restart] = g[restart][:, None, :]  # onboard.core: the oldest goal fills the history

    def views(self) -> RobotViews:
        """Every robot's view from its map stack, goal history and odometry."""
        n = self.B * self.R
        maps = stack_grids(self.scans.reshape(n, *self.scans.shape[2:]), self.pose.reshape(n, 3), self.spec)
        goals_body = to_body(self.goals.reshape(n, self.spec.goal_history, 2), self.pose.reshape(n, 3))
        velocity = self.velocity.reshape(n, 2)
        obs = build_observation(self.spec, maps, goals_body, velocity)
        points = [p for row in self.points for p in row]
        return RobotViews(obs, points, goals_body[:, -1], velocity.copy(), self.clearance.reshape(n).copy())


class ClassicalPlanner:
    """The dynamic-window baseline (`onboard.classical_planner`) on the latest scan and the newest goal."""

    def __init__(self, cfg: DwaConfig | None = None) -> None:
        self.planner = DynamicWindowPlanner(cfg or DwaConfig())

    def act(self, views: RobotViews) -> np.ndarray:
        return np.array([self.planner.plan(p, g, (v[0], v[1]))
                         for p, g, v in zip(views.points, views.goal, views.velocity, strict=True)])


class OnnxPlanner:
    """An exported policy run by the robot's runtime (`onboard.policy.OnnxPolicy`), batched over robots."""

    def __init__(self, path, spec: ObservationSpec) -> None:
        self.policy = OnnxPolicy(path, spec)
        self.spec = spec

    def act(self, views: RobotViews) -> np.ndarray:
        return action_to_command(self.policy.raw(views.obs), self.spec)


@dataclass(frozen=True, slots=True)
class SceneResult:
    episodes: int
    successes: int
    collisions: int  # episodes that ended in a collision
    timeouts: int  # episodes that ran out of time without catching the target
    catch_times: tuple[float, ...]  # seconds, successful episodes only

    def as_dict(self) -> dict:
        return {"success_rate": self.successes / self.episodes if self.episodes else 0.0,
                "avg_time_s": float(np.mean(self.catch_times)) if self.catch_times else None,
                "collisions": self.collisions, "timeouts": self.timeouts, "episodes": self.episodes}


def run_scene(scenario: Scenario, planner: LocalPlanner, episodes: int, seed: int,
              spec: ObservationSpec | None = None, progress=None) -> SceneResult:
    """`episodes` seeded episodes of one catch scene, all worlds stepped together (world b: seed's child b).

    The robot under test is robot 0; an episode ends at its first collision, at the catch, or at the duration.
    `progress`: optional callable(steps_done) for a progress bar.
    """
    spec = spec or ObservationSpec()
    world = BatchWorld([scenario] * episodes, seed=seed, n_robots=1)
    sensing = BatchSensing(spec, world.robot_spec, episodes, 1)
    for b in range(episodes):
        sensing.reset_world(b, world.robot_poses[b])
    sensing.sense(world)
    catch = scenario.success.catch_distance
    running = np.ones(episodes, dtype=bool)
    collided = np.zeros(episodes, dtype=bool)
    caught_at = np.full(episodes, np.nan)
    for step in range(scenario.steps):
        sensing.push_goals(world.target_pose[:, None, :2], world.robot_poses)
        views = sensing.views()
        cmd = np.where(running[:, None], planner.act(views), 0.0)
        info = world.step(cmd.reshape(episodes, 1, 2))
        sensing.sense(world)
        hit = info.collided[:, 0] & running
        collided |= hit
        running &= ~hit
        dist = np.linalg.norm(world.robot_poses[:, 0, :2] - world.target_pose[:, :2], axis=1)
        caught = running & (dist <= catch)
        caught_at[caught] = (step + 1) * world.dt
        running &= ~caught
        if progress is not None:
            progress(1)
        if not running.any():
            break
    ok = np.isfinite(caught_at)
    return SceneResult(episodes, int(ok.sum()), int(collided.sum()), int((~ok & ~collided).sum()),
                       tuple(float(t) for t in caught_at[ok]))


def evaluate_local(planner: LocalPlanner, episodes: int, seed: int, spec: ObservationSpec | None = None,
                   scenes: tuple[str, ...] = LOCAL_SCENES, progress=None) -> dict[str, dict]:
    """{scene: SceneResult.as_dict()} over the local-planner scenes, `episodes` each, seeds from `seed`."""
    return {name: run_scene(load_scenario(name), planner, episodes, seed, spec, progress).as_dict()
            for name in scenes}
