"""`BatchWorld`: B independent worlds stepped at once. Pure and seeded: no clock, no global random state.

Each world b draws from three generators spawned from SeedSequence(seed) -> child b: one for the dynamics
(pedestrian spawns and goals, random movers), one for the lidar, one for the encoders. Reading sensors
therefore never changes how the world moves, and the same seed gives the same episode bit for bit.

Every step: clamp the commands to the drive and acceleration limits, drive exact arcs, move the scripted
robots (yielding to the target, pedestrians and each other: `movers`), test every robot under test against
static geometry, pedestrians, other robots (under test and scripted) and the target, put back a robot that
collides (where it started the step, zero velocity; reported for that step), then move the pedestrians and the
target (social force, kept out of every robot's body). A robot under test's collisions are measured, never
prevented; the target, pedestrians and robots never walk into one another. A walker whose goal is not in
plain sight (a wall in the way) walks a route planned over the static map when the goal is set
(`routing.Router`), the social force taking it to the next waypoint in sight; one that walks straight at a
goal in sight walks exactly as the social force alone takes it. Random goals are drawn reachable.

Arrays are padded so that worlds with different scenarios share one shape: absent pedestrians, pillars and
scripted robots have radius 0; absent segments lie far away (FAR) and are skipped by count in the lidar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from msgs.messages import WheelState
from sim_hil.world.crowd import SocialForceParams, social_force_step
from sim_hil.world.geometry import StaticMap, segment_hits_circles, segments_cross
from sim_hil.world.kinematics import drive
from sim_hil.world.movers import MoverParams, mover_step
from sim_hil.world.raycast import scan_batch
from sim_hil.world.routing import Router, follow_routes, line_clear
from sim_hil.world.specs import RobotSpec

if TYPE_CHECKING:
    from sim_hil.scenarios.model import Scenario

KINDS = ("obstacle", "pedestrian", "robot", "target")
FAR = 1.0e6
GOAL_REACHED = 0.3  # m: a walker switches to its next goal inside this distance
STUCK_TIME = 20.0  # s: a pedestrian that has not reached its goal by then draws a new one
SPAWN_TRIES = 200
ROUTE_MARGIN = 0.05  # m: route cells keep the body this much clear of walls
ROUTE_SIGHT = 0.15  # m: a waypoint is in sight when the line to it keeps the body this much clear of walls
ROUTE_LOST = 0.0  # m: a walker whose line to its waypoint keeps the body less than this clear replans
KEEP_RIGHT = 0.4  # m: how far right of its waypoints a walker passes, room allowing (routing.follow_routes)


@dataclass(frozen=True, slots=True, eq=False)
class BatchStepInfo:
    collided: np.ndarray  # (B, R) bool
    kinds: np.ndarray  # (B, R, 4) bool, columns in KINDS order
    collision_kinds: list  # (world, robot, kind) for every True in `kinds`


@dataclass(slots=True)
class _Episode:
    """Per-world bookkeeping that is not an array: the scenario, the target route, goal regions."""

    scenario: Scenario
    static: StaticMap
    route: list
    route_index: int
    goal_regions: tuple
    target_region: object
    routers: dict  # body radius -> Router, built on first need, shared by the worlds of one scenario


class BatchWorld:
    def __init__(
        self,
        scenarios: list[Scenario],
        seed: int = 0,
        n_robots: int | None = None,
        robot_spec: RobotSpec | None = None,
        crowd: SocialForceParams | None = None,
        movers: MoverParams | None = None,
    ):
        if not scenarios:
            raise ValueError("BatchWorld needs at least one scenario")
        self.dt = float(scenarios[0].dt)
        if any(abs(s.dt - self.dt) > 1e-12 for s in scenarios):
            raise ValueError("all scenarios in a batch must share one dt")
        self.robot_spec = robot_spec or scenarios[0].robot_spec
        self.n_worlds = len(scenarios)
        self.n_robots = int(n_robots or len(scenarios[0].robots))
        self.crowd = crowd or SocialForceParams()
        self.movers = movers or MoverParams()
        children = np.random.SeedSequence(seed).spawn(self.n_worlds)
        self._rng_dyn, self._rng_lidar, self._rng_enc = [], [], []
        for child in children:
            dyn, lidar, enc = child.spawn(3)
            self._rng_dyn.append(np.random.default_rng(dyn))
            self._rng_lidar.append(np.random.default_rng(lidar))
            self._rng_enc.append(np.random.default_rng(enc))
        B, R = self.n_worlds, self.n_robots
        self._cap = {"S": 0, "C": 0, "P": 0, "M": 0, "W": 1, "V": 1}
        self.time = np.zeros(B)
        self.step_count = np.zeros(B, dtype=np.int64)
        self.robot_poses = np.zeros((B, R, 3))
        self.robot_velocities = np.zeros((B, R, 2))
        self.wheel_positions = np.zeros((B, R, 2))
        self.wheel_velocities = np.zeros((B, R, 2))
        self._wheel_scale = np.ones((B, R, 2))
        self._episodes: list[_Episode | None] = [None] * B
        self._alloc(*self._needs(scenarios))
        self._scan_cache: tuple[np.ndarray, np.ndarray] | None = None  # (noise-free, noisy) ranges
        self._lidar_draws: tuple[np.ndarray, np.ndarray] | None = None  # reused buffers: noise, dropout draws
        for b, sc in enumerate(scenarios):
            self.reset(b, sc)

    # ----- layout -----------------------------------------------------------------------------------------
    @staticmethod
    def _needs(scenarios) -> tuple[int, int, int, int, int]:
        S = C = P = M = 0
        W = 1
        for sc in scenarios:
            m = sc.static_map()
            S, C = max(S, len(m.segments)), max(C, len(m.circles))
            P = max(P, sc.pedestrians.count)
            M = max(M, len(sc.scripted_robots) + sc.random_movers.count)
            W = max([W, 2] + [len(r.waypoints) for r in sc.scripted_robots])
        return S, C, P, M, W

    def _alloc(self, S: int, C: int, P: int, M: int, W: int) -> None:
        """Grow the padded arrays to hold S segments, C pillars, P pedestrians, M movers of W waypoints."""
        B, cap = self.n_worlds, self._cap
        S, C, P, M, W = (
            max(S, cap["S"]),
            max(C, cap["C"]),
            max(P, cap["P"]),
            max(M, cap["M"]),
            max(W, cap["W"]),
        )
        if (S, C, P, M, W) == (cap["S"], cap["C"], cap["P"], cap["M"], cap["W"]) and hasattr(
            self, "segments"
        ):
            return

        def grow(name, shape, fill, dtype=np.float64):
            new = np.full(shape, fill, dtype=dtype)
            old = getattr(self, name, None)
            if old is not None:
                new[tuple(slice(0, n) for n in old.shape)] = old
            setattr(self, name, new)

        grow("segments", (B, S, 4), FAR)
        grow("n_segments", (B,), 0, np.int64)
        grow("pillars", (B, C, 3), 0.0)
        A = P + 1  # agent 0 is the target
        grow("agent_pos", (B, A, 2), FAR)
        grow("agent_vel", (B, A, 2), 0.0)
        grow("agent_goal", (B, A, 2), FAR)
        grow("agent_vpref", (B, A), 0.0)
        grow("agent_radius", (B, A), 0.0)
        grow("agent_goal_age", (B, A), 0.0)
        # each walker's route: waypoints (the last is agent_goal), how many, and the one it walks to
        grow("route_points", (B, A, cap["V"], 2), FAR)
        grow("route_room", (B, A, cap["V"]), 0.0)
        grow("route_len", (B, A), 0, np.int64)
        grow("route_index", (B, A), 0, np.int64)
        grow("route_blind", (B, A), False, bool)  # no route to the goal: walks straight at it, never replans
        grow("target_heading", (B,), 0.0)
        grow("mover_pos", (B, M, 2), FAR)
        grow("mover_vel", (B, M, 2), 0.0)
        grow("mover_radius", (B, M), 0.0)
        grow("mover_speed", (B, M), 0.0)
        grow("mover_delay", (B, M), 0.0)
        grow("mover_route", (B, M, W, 2), FAR)
        grow("mover_route_len", (B, M), 0, np.int64)
        grow("mover_route_index", (B, M), 0, np.int64)
        self._cap = {"S": S, "C": C, "P": P, "M": M, "W": W, "V": cap["V"]}

    # ----- episodes ---------------------------------------------------------------------------------------
    def reset(self, b: int, scenario: Scenario | None = None) -> None:
        """Start a new episode in world b (the same scenario unless one is given), drawing from its
        generators."""
        sc = scenario or self._episodes[b].scenario
        self._alloc(*self._needs([sc]))
        rng = self._rng_dyn[b]
        m = sc.static_map()
        self.segments[b] = FAR
        self.segments[b, : len(m.segments)] = m.segments
        self.n_segments[b] = len(m.segments)
        self.pillars[b] = 0.0
        self.pillars[b, : len(m.circles)] = m.circles
        self.time[b] = 0.0
        self.step_count[b] = 0

        spawns = spawn_poses(sc, self.n_robots, self.robot_spec.radius)
        self.robot_poses[b] = spawns
        self.robot_velocities[b] = 0.0
        self.wheel_positions[b] = 0.0
        self.wheel_velocities[b] = 0.0
        enc = self.robot_spec.encoders
        self._wheel_scale[b] = 1.0 + enc.radius_error_std * self._rng_enc[b].standard_normal(
            (self.n_robots, 2)
        )

        t = sc.target
        route = [np.array(g, dtype=np.float64) for g in t.goals]
        target_region = t.goal_region or sc.bounds.shrunk(t.radius + 0.2)
        ped = sc.pedestrians
        goal_regions = ped.goal_regions or ped.spawn_regions
        shared = next((e.routers for e in self._episodes if e is not None and e.scenario is sc), {})
        self._episodes[b] = _Episode(sc, m, route, 0, goal_regions, target_region, shared)
        self.agent_pos[b] = FAR
        self.agent_vel[b] = 0.0
        self.agent_goal[b] = FAR
        self.agent_vpref[b] = 0.0
        self.agent_radius[b] = 0.0
        self.agent_goal_age[b] = 0.0
        self.route_len[b] = 0
        self.agent_pos[b, 0] = (t.start.x, t.start.y)
        self.agent_vpref[b, 0] = t.speed
        self.agent_radius[b, 0] = t.radius
        self._set_goal(b, 0, route[0] if route else (t.start.x, t.start.y))
        self.target_heading[b] = t.start.theta

        placed = [np.array([t.start.x, t.start.y, t.radius])] + [
            np.array([*p[:2], self.robot_spec.radius]) for p in spawns
        ]
        placed += [np.array([*s.start, s.radius]) for s in sc.scripted_robots]
        for k in range(ped.count):
            region = ped.spawn_regions[k % len(ped.spawn_regions)]
            pos = _free_point(rng, region, ped.radius, m, placed)
            placed.append(np.array([*pos, ped.radius]))
            self.agent_pos[b, 1 + k] = pos
            self.agent_radius[b, 1 + k] = ped.radius
            goal = _free_point(
                rng, goal_regions[k % len(goal_regions)], ped.radius, m, [], self._reachable_from(b, 1 + k)
            )
            self.agent_vpref[b, 1 + k] = rng.uniform(*ped.speed)
            self._set_goal(b, 1 + k, goal)

        self.mover_pos[b] = FAR
        self.mover_vel[b] = 0.0
        self.mover_radius[b] = 0.0
        self.mover_speed[b] = 0.0
        self.mover_delay[b] = 0.0
        self.mover_route[b] = FAR
        self.mover_route_len[b] = 0
        self.mover_route_index[b] = 0
        movers = [(s.start, s.waypoints, s.speed, s.delay, s.radius) for s in sc.scripted_robots]
        rm = sc.random_movers
        for _ in range(rm.count):
            # A start clear of everybody placed so far (best effort, like the pedestrians' spawns).
            for _ in range(SPAWN_TRIES):
                a = rng.uniform(-math.pi, math.pi)
                start = (rm.center[0] + rm.radius * math.cos(a), rm.center[1] + rm.radius * math.sin(a))
                if _clear(m, np.array(start), rm.body_radius, placed):
                    break
            placed.append(np.array([*start, rm.body_radius]))
            through = np.array(rm.center) + rng.uniform(-rm.spread, rm.spread, 2)
            # Straight through `through` to the far side, but not out of the scene through its walls.
            inside = sc.bounds.shrunk(rm.body_radius + 0.2)
            end = np.array(start) + 2.0 * (through - np.array(start))
            end = (min(max(end[0], inside.xmin), inside.xmax), min(max(end[1], inside.ymin), inside.ymax))
            movers.append((start, (end,), rng.uniform(*rm.speed), rng.uniform(*rm.delay), rm.body_radius))
        for j, (start, waypoints, speed, delay, radius) in enumerate(movers):
            self.mover_pos[b, j] = start
            self.mover_route[b, j, : len(waypoints)] = waypoints
            self.mover_route_len[b, j] = len(waypoints)
            self.mover_speed[b, j] = speed
            self.mover_delay[b, j] = delay
            self.mover_radius[b, j] = radius

        self._scan_cache = None

    # ----- routes -----------------------------------------------------------------------------------------
    def _router(self, b: int, radius: float) -> Router:
        ep = self._episodes[b]
        router = ep.routers.get(radius)
        if router is None:
            sc, m = ep.scenario, ep.static
            corners = np.concatenate([
                np.array([[sc.bounds.xmin, sc.bounds.ymin], [sc.bounds.xmax, sc.bounds.ymax]]),
                m.segments.reshape(-1, 2),
                m.circles[:, :2] - m.circles[:, 2:],
                m.circles[:, :2] + m.circles[:, 2:],
            ])
            lo, hi = corners.min(axis=0) - 0.5, corners.max(axis=0) + 0.5
            router = ep.routers[radius] = Router(m, radius, (lo[0], lo[1], hi[0], hi[1]), margin=ROUTE_MARGIN,
                                                  sight=ROUTE_SIGHT)
        return router

    def _in_sight(self, b: int, p, q, clearance: float) -> bool:
        n = int(self.n_segments[b])
        return line_clear(float(p[0]), float(p[1]), float(q[0]), float(q[1]), self.segments[b], n,
                          self.pillars[b], clearance)

    def _reachable_from(self, b: int, a: int):
        """Whether walker a of world b, from where it stands now, can walk to a point: in plain sight, or by
        a route."""
        start, radius = self.agent_pos[b, a].copy(), float(self.agent_radius[b, a])

        def reachable(q) -> bool:
            return self._in_sight(b, start, q, radius) or self._router(b, radius).reachable(start, q)

        return reachable

    def _set_goal(self, b: int, a: int, goal) -> None:
        """Walker a's new goal, and its route there from where it stands."""
        self.agent_goal[b, a] = np.asarray(goal, dtype=np.float64)
        self._plan(b, a)

    def _plan(self, b: int, a: int) -> None:
        """Walker a's route to its goal from where it stands: just the goal where that is in sight."""
        start, goal, radius = self.agent_pos[b, a], self.agent_goal[b, a], float(self.agent_radius[b, a])
        path, room, blind = goal[None], np.zeros(1), False
        if radius > 0.0 and not self._in_sight(b, start, goal, radius):
            router = self._router(b, radius)
            route = router.route(start, goal)
            blind = route is None
            if not blind:
                path, room = route, router.room(route)
        if len(path) > self._cap["V"]:
            self._cap["V"] = len(path)
            grown = np.full(self.route_points.shape[:2] + (len(path), 2), FAR)
            grown[:, :, : self.route_points.shape[2]] = self.route_points
            grown_room = np.zeros(grown.shape[:3])
            grown_room[:, :, : self.route_room.shape[2]] = self.route_room
            self.route_points, self.route_room = grown, grown_room
        self.route_points[b, a, : len(path)] = path
        self.route_room[b, a, : len(path)] = room
        self.route_len[b, a] = len(path)
        self.route_index[b, a] = 0
        self.route_blind[b, a] = blind

    # ----- stepping ---------------------------------------------------------------------------------------
    def step(self, commands: np.ndarray) -> BatchStepInfo:
        """Advance every world by dt under commands (B, R, 2) of (v, w)."""
        spec, dt = self.robot_spec, self.dt
        commands = np.asarray(commands, dtype=np.float64).reshape(self.n_worlds, self.n_robots, 2)
        old_poses = self.robot_poses
        vel, poses = drive(
            commands, self.robot_velocities, old_poses, spec.v_max, spec.w_max, spec.a_max, spec.alpha_max, dt
        )
        self._step_movers()
        # Robots against the people where they stood, then the people: a robot whose motion ends inside a
        # person drove into them and is reported; one put back stands where it was clear of everybody; the
        # crowd then steps around the robots' final bodies, so a person never walks into a robot (standing,
        # turning or driving away), and a contact is always the robot's doing. The other order, crowd first,
        # either reports the people's steps as the robot's collisions or hides the robot's behind a
        # projection that moved the person out of its way.
        kinds = self._collisions(poses)
        collided = kinds.any(axis=-1)
        poses[collided] = old_poses[collided]
        vel[collided] = 0.0
        self._step_crowd(poses)
        # The wheels of a robot put back turned no ground: they measure the motion the robot made (a blocked
        # robot's motors stall), plus the modelled slip and noise, not a drive that never happened.
        self._step_encoders(vel)
        self.robot_poses, self.robot_velocities = poses, vel
        self.time += dt
        self.step_count += 1
        self._scan_cache = None
        hits = [(int(b), int(i), KINDS[k]) for b, i, k in zip(*np.nonzero(kinds), strict=True)]
        return BatchStepInfo(collided, kinds, hits)

    def _step_encoders(self, vel: np.ndarray) -> None:
        """Wheels turn by the ground travel over their true radius, plus slip; speeds carry white noise."""
        enc, spec = self.robot_spec.encoders, self.robot_spec
        # per world the slip, then the noise: one draw of both (a normal draw continues where the last ended)
        draws = np.empty((self.n_worlds, 2, self.n_robots, 2))
        for b, r in enumerate(self._rng_enc):
            r.standard_normal(out=draws[b])
        speeds = np.empty_like(self.wheel_velocities)
        _encoders_kernel(np.ascontiguousarray(vel), self._wheel_scale, draws, float(spec.wheel_radius),
                         float(spec.track_width), self.dt, float(enc.slip_std), float(enc.noise_std),
                         self.wheel_positions, speeds)
        self.wheel_velocities = speeds

    def _step_movers(self) -> None:
        if not self.mover_radius.shape[1]:
            return
        waiting = self.mover_delay > 0
        self.mover_delay = np.maximum(self.mover_delay - self.dt, 0.0)
        done = self.mover_route_index >= self.mover_route_len
        idx = np.minimum(self.mover_route_index, self.mover_route.shape[2] - 1)
        goal = np.take_along_axis(self.mover_route, idx[..., None, None], axis=2)[:, :, 0, :]
        moving = ~waiting & ~done & (self.mover_radius > 0)
        people = np.concatenate([self.agent_pos, self.agent_radius[..., None]], -1)
        pos, reached = mover_step(
            self.mover_pos,
            self.mover_radius,
            goal,
            self.mover_speed,
            moving,
            people,
            lambda xy: batch_static_distance(xy, self.segments, self.pillars),
            self.dt,
            self.movers,
        )
        self.mover_vel = (pos - self.mover_pos) / self.dt
        self.mover_pos = pos
        self.mover_route_index = self.mover_route_index + reached

    def _steer(self) -> np.ndarray:
        """(B, A, 2) the point each walker's social force walks to: its goal, or the next waypoint in sight
        on its route; a walker pushed out of sight of its waypoint plans again from where it is, and so does
        one whose goal was set from outside (`agent_goal` written directly)."""
        steer = np.empty_like(self.agent_goal)
        replan = np.empty(self.agent_radius.shape, dtype=bool)

        def follow(which):
            follow_routes(self.agent_pos, self.agent_radius, self.agent_goal, self.route_points,
                          self.route_room, self.route_len, self.route_index, self.route_blind, self.segments,
                          self.n_segments, self.pillars, self.crowd.arrive_distance, GOAL_REACHED,
                          ROUTE_SIGHT, ROUTE_LOST, KEEP_RIGHT, ROUTE_MARGIN, which, steer, replan)

        follow(np.ones(replan.shape, dtype=bool))
        if replan.any():
            again = replan.copy()
            for b, a in zip(*np.nonzero(again), strict=True):
                self._plan(int(b), int(a))
            follow(again)
        return steer

    def _step_crowd(self, robot_poses: np.ndarray) -> None:
        R = robot_poses.shape[1]
        bodies = np.empty((self.n_worlds, R + self.mover_pos.shape[1], 3))  # the robots, then the movers
        bodies[:, :R, :2] = robot_poses[..., :2]
        bodies[:, :R, 2] = self.robot_spec.radius
        bodies[:, R:, :2] = self.mover_pos
        bodies[:, R:, 2] = self.mover_radius
        pos, vel = social_force_step(
            self.agent_pos,
            self.agent_vel,
            self._steer(),
            self.agent_vpref,
            self.agent_radius,
            self.segments,
            self.pillars,
            bodies,
            self.dt,
            self.crowd,
        )
        self.agent_pos, self.agent_vel = pos, vel
        speed = np.linalg.norm(vel[:, 0], axis=-1)
        self.target_heading = np.where(
            speed > 1e-3, np.arctan2(vel[:, 0, 1], vel[:, 0, 0]), self.target_heading
        )
        due = np.empty(self.agent_radius.shape, dtype=bool)
        _goals_due_kernel(pos, self.agent_goal, self.agent_radius, self.agent_goal_age, self.dt, GOAL_REACHED,
                          STUCK_TIME, due)
        for b, a in zip(*np.nonzero(due), strict=True):
            self._next_goal(int(b), int(a))

    def _next_goal(self, b: int, a: int) -> None:
        ep, rng = self._episodes[b], self._rng_dyn[b]
        m = ep.static
        self.agent_goal_age[b, a] = 0.0
        reachable = self._reachable_from(b, a)
        if a > 0:
            region = ep.goal_regions[(a - 1) % len(ep.goal_regions)]
            self._set_goal(b, a, _free_point(rng, region, self.agent_radius[b, a], m, [], reachable))
            return
        after = ep.scenario.target.after_last
        if ep.route_index + 1 < len(ep.route):
            ep.route_index += 1
            self._set_goal(b, 0, ep.route[ep.route_index])
        elif after == "loop" and ep.route:
            ep.route_index = 0
            self._set_goal(b, 0, ep.route[0])
        elif after == "random":
            goal = _free_point(rng, ep.target_region, self.agent_radius[b, 0], m, [], reachable)
            self._set_goal(b, 0, goal)
        else:
            self._set_goal(b, 0, self.agent_pos[b, 0])
            self.agent_vpref[b, 0] = 0.0

    def _collisions(self, poses: np.ndarray) -> np.ndarray:
        """(B, R, 4) contact of each robot's body, at its new pose, with each kind of thing."""
        xy = np.ascontiguousarray(poses[..., :2])
        kinds = np.zeros(xy.shape[:2] + (4,), dtype=bool)
        static = np.empty(xy.shape[:2])
        _static_distance_kernel(xy, self.segments, self.pillars, static)
        _collisions_kernel(
            xy,
            float(self.robot_spec.radius),
            static,
            self.agent_pos,
            self.agent_radius,
            self.mover_pos,
            self.mover_radius,
            kinds,
        )
        return kinds

    # ----- sensors ----------------------------------------------------------------------------------------
    def sensor_poses(self) -> np.ndarray:
        """(B, R, 3) lidar poses in the world frame: robot pose composed with the mount."""
        m = self.robot_spec.lidar.mount
        out = np.empty(self.robot_poses.shape)
        poses = np.ascontiguousarray(self.robot_poses)
        _sensor_poses_kernel(poses, float(m.x), float(m.y), float(m.theta), out)
        return out

    def body_circles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Everything a lidar sees as a circle: (B, C, 3) circles, (B,) counts, (B, C) owning robot or -1."""
        B, R = self.n_worlds, self.n_robots
        C = self.pillars.shape[1] + self.agent_pos.shape[1] + self.mover_pos.shape[1] + R
        circles = np.empty((B, C, 3))
        _body_circles_kernel(self.pillars, self.agent_pos, self.agent_radius, self.mover_pos,
                             self.mover_radius, np.ascontiguousarray(self.robot_poses),
                             float(self.robot_spec.radius), circles)
        owner = np.full(circles.shape[:2], -1, dtype=np.int64)
        owner[:, -R:] = np.arange(R)
        return circles, np.full(B, C, dtype=np.int64), owner

    def scan_ranges(self) -> np.ndarray:
        """(B, R, beams) float32 ranges at the current time, inf = no return; noise and dropouts included.

        Computed once per step (the first call draws the noise) and the same array is returned until the next
        step or reset; do not write into it.
        """
        return self._scans()[1]

    def scan_ranges_noise_free(self) -> np.ndarray:
        """(B, R, beams) float32: the ranges `scan_ranges` drew its noise and dropouts on (cached alike)."""
        return self._scans()[0]

    def _scans(self) -> tuple[np.ndarray, np.ndarray]:
        if self._scan_cache is not None:
            return self._scan_cache
        lidar = self.robot_spec.lidar
        circles, n_circles, owner = self.body_circles()
        ranges = scan_batch(
            self.sensor_poses(),
            self.segments,
            self.n_segments,
            circles,
            n_circles,
            owner,
            lidar.angle_min,
            lidar.angle_increment,
            lidar.beams,
            lidar.range_max,
        )
        # Each world's draws come from its own generator, in its own order (noise, then dropouts); the
        # arithmetic on them is one pass over the whole batch.
        if self._lidar_draws is None or self._lidar_draws[0].shape != ranges.shape:
            self._lidar_draws = (np.empty_like(ranges), np.empty_like(ranges))
        noise, uniform = self._lidar_draws
        for b, rng in enumerate(self._rng_lidar):
            rng.standard_normal(dtype=np.float32, out=noise[b])
            rng.random(dtype=np.float32, out=uniform[b])
        noisy = np.empty_like(ranges)
        # float32 thresholds: numpy compares a float32 array with a Python float in float32 (NEP 50)
        f32 = np.float32
        _lidar_noise_kernel(ranges, noise, uniform, f32(lidar.noise_std), f32(lidar.dropout_prob),
                            f32(lidar.range_min), f32(lidar.range_max), noisy)
        self._scan_cache = (ranges, noisy)
        return self._scan_cache

    def wheel_states(self) -> list[list[WheelState]]:
        """[b][i] encoder reading of robot i in world b (cumulative wheel angles, rad; speeds, rad/s)."""
        # tolist: the same Python floats as float() of each element, in three conversions instead of 5 B R
        stamps, positions, speeds = (
            x.tolist() for x in (self.time, self.wheel_positions, self.wheel_velocities)
        )
        return [
            [WheelState(stamp, *position, *speed) for position, speed in zip(ps, vs, strict=True)]
            for stamp, ps, vs in zip(stamps, positions, speeds, strict=True)
        ]

    # ----- ground truth -----------------------------------------------------------------------------------
    @property
    def target_pose(self) -> np.ndarray:
        """(B, 3) x, y, heading."""
        return np.concatenate([self.agent_pos[:, 0], self.target_heading[:, None]], axis=-1)

    @property
    def target_velocity(self) -> np.ndarray:
        return self.agent_vel[:, 0].copy()

    @property
    def target_radius(self) -> np.ndarray:
        return self.agent_radius[:, 0].copy()

    def pedestrians(self, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World b's real pedestrians: positions (P, 2), velocities (P, 2), radii (P,)."""
        n = self._episodes[b].scenario.pedestrians.count
        return (
            self.agent_pos[b, 1 : 1 + n].copy(),
            self.agent_vel[b, 1 : 1 + n].copy(),
            self.agent_radius[b, 1 : 1 + n].copy(),
        )

    def scripted_robots(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """World b's scripted robots: positions (M, 2), radii (M,)."""
        real = self.mover_radius[b] > 0
        return self.mover_pos[b, real].copy(), self.mover_radius[b, real].copy()

    def scenario(self, b: int) -> Scenario:
        return self._episodes[b].scenario

    def static_map(self, b: int) -> StaticMap:
        return self._episodes[b].static

    def line_of_sight(self, b: int, p: np.ndarray, q: np.ndarray) -> bool:
        """No static geometry and no pedestrian crosses the segment p-q in world b."""
        p = np.asarray(p, dtype=np.float64).reshape(1, 2)
        q = np.asarray(q, dtype=np.float64).reshape(1, 2)
        segs = self.segments[b, : self.n_segments[b]]
        ped_pos, _, ped_r = self.pedestrians(b)
        pil = self.pillars[b][self.pillars[b, :, 2] > 0]
        blocked = (
            segments_cross(p, q, segs)[0]
            or segment_hits_circles(p, q, pil[:, :2], pil[:, 2])[0]
            or segment_hits_circles(p, q, ped_pos, ped_r)[0]
        )
        return not bool(blocked)


def batch_static_distance(xy: np.ndarray, segments: np.ndarray, pillars: np.ndarray) -> np.ndarray:
    """(B, N, 2) points, (B, S, 4), (B, C, 3) -> (B, N) distance to the nearest wall or pillar surface."""
    B = np.broadcast_shapes(xy.shape[:1], segments.shape[:1], pillars.shape[:1])[0]
    out = np.empty((B, xy.shape[1]))
    _static_distance_kernel(
        np.ascontiguousarray(np.broadcast_to(xy, (B,) + xy.shape[1:]), dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(segments, (B,) + segments.shape[1:]), dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(pillars, (B,) + pillars.shape[1:]), dtype=np.float64),
        out,
    )
    return out


# The kernels below compute what the array expressions they replaced computed, operation for operation in the
# same order (a sum over the trailing axis of 2 is (0 + a) + b, as numpy's reduction adds), so that a seeded
# episode stays the same to the last bit; numba only saves the temporaries and the passes over them.


@numba.njit(cache=True, error_model="numpy", inline="always")
def _segment_distance(px, py, ax, ay, bx, by, eps):
    """Distance from (px, py) to the segment a-b, in the numpy references' order of operations (`eps` is
    their guard against a zero-length segment: 1e-12 in batch_static_distance, 1e-18 in StaticMap)."""
    dx, dy = bx - ax, by - ay
    rx, ry = px - ax, py - ay
    t = ((0.0 + rx * dx) + ry * dy) / max((0.0 + dx * dx) + dy * dy, eps)
    t = t if t > 0.0 else 0.0
    t = t if t < 1.0 else 1.0
    cx, cy = rx - t * dx, ry - t * dy
    return math.sqrt((0.0 + cx * cx) + cy * cy)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _circle_distance(px, py, cx, cy, r):
    rx, ry = px - cx, py - cy
    d = math.sqrt((0.0 + rx * rx) + ry * ry) - r
    return d if d > 0.0 else 0.0


@numba.njit(cache=True, error_model="numpy")
def _static_distance_kernel(xy, segments, pillars, out):
    n_worlds, n_points, n_segs, n_pils = xy.shape[0], xy.shape[1], segments.shape[1], pillars.shape[1]
    for b in range(n_worlds):
        for i in range(n_points):
            px, py = xy[b, i, 0], xy[b, i, 1]
            best = np.inf
            for j in range(n_segs):
                s = segments[b, j]
                d = _segment_distance(px, py, s[0], s[1], s[2], s[3], 1e-12)
                if j == 0 or d < best:
                    best = d
            for j in range(n_pils):
                c = pillars[b, j]
                if c[2] > 0.0:  # radius 0: padding
                    best = min(best, _circle_distance(px, py, c[0], c[1], c[2]))
            out[b, i] = best


@numba.njit(cache=True, error_model="numpy")
def _point_static_distance(px, py, segments, circles):
    """`StaticMap.distance` of one point (pillars without the radius-0 padding of the batch arrays)."""
    best = np.inf
    for j in range(len(segments)):
        s = segments[j]
        d = _segment_distance(px, py, s[0], s[1], s[2], s[3], 1e-18)
        if j == 0 or d < best:
            best = d
    for j in range(len(circles)):
        best = min(best, _circle_distance(px, py, circles[j, 0], circles[j, 1], circles[j, 2]))
    return best


@numba.njit(cache=True, error_model="numpy")
def _collisions_kernel(xy, r, static, agent_pos, agent_radius, mover_pos, mover_radius, kinds):
    """kinds (B, R, 4) in KINDS order; static (B, R): distance to walls and pillars."""
    n_worlds, n_robots = xy.shape[0], xy.shape[1]
    for b in range(n_worlds):
        for i in range(n_robots):
            x, y = xy[b, i, 0], xy[b, i, 1]
            kinds[b, i, 0] = static[b, i] < r
            for a in range(1, agent_pos.shape[1]):
                ra = agent_radius[b, a]
                dx, dy = x - agent_pos[b, a, 0], y - agent_pos[b, a, 1]
                if math.sqrt((0.0 + dx * dx) + dy * dy) < r + ra and ra > 0.0:
                    kinds[b, i, 1] = True
                    break
            for j in range(n_robots):
                if j != i:
                    dx, dy = x - xy[b, j, 0], y - xy[b, j, 1]
                    if math.sqrt((0.0 + dx * dx) + dy * dy) < 2 * r:
                        kinds[b, i, 2] = True
                        break
            for j in range(mover_pos.shape[1]):
                rm = mover_radius[b, j]
                dx, dy = x - mover_pos[b, j, 0], y - mover_pos[b, j, 1]
                if math.sqrt((0.0 + dx * dx) + dy * dy) < r + rm and rm > 0.0:
                    kinds[b, i, 2] = True
                    break
            dx, dy = x - agent_pos[b, 0, 0], y - agent_pos[b, 0, 1]
            kinds[b, i, 3] = math.sqrt((0.0 + dx * dx) + dy * dy) < r + agent_radius[b, 0]


@numba.njit(cache=True, error_model="numpy")
def _sensor_poses_kernel(poses, mx, my, mtheta, out):
    for b in range(poses.shape[0]):
        for i in range(poses.shape[1]):
            x, y, th = poses[b, i, 0], poses[b, i, 1], poses[b, i, 2]
            c, s = math.cos(th), math.sin(th)
            out[b, i, 0], out[b, i, 1], out[b, i, 2] = x + c * mx - s * my, y + s * mx + c * my, th + mtheta


@numba.njit(cache=True, error_model="numpy")
def _body_circles_kernel(pillars, agent_pos, agent_radius, mover_pos, mover_radius, robot_poses, robot_radius,
                         out):
    """out (B, C, 3): the pillars, the walkers (target first), the movers, then the robots."""
    n_pillars, n_agents, n_movers = pillars.shape[1], agent_pos.shape[1], mover_pos.shape[1]
    walkers, movers, robots = n_pillars, n_pillars + n_agents, n_pillars + n_agents + n_movers
    for b in range(out.shape[0]):
        out[b, :walkers] = pillars[b]
        out[b, walkers:movers, :2] = agent_pos[b]
        out[b, walkers:movers, 2] = agent_radius[b]
        out[b, movers:robots, :2] = mover_pos[b]
        out[b, movers:robots, 2] = mover_radius[b]
        out[b, robots:, :2] = robot_poses[b, :, :2]
        out[b, robots:, 2] = robot_radius


@numba.njit(cache=True, error_model="numpy")
def _lidar_noise_kernel(ranges, noise, uniform, noise_std, dropout_prob, range_min, range_max, out):
    """out = ranges + noise_std * noise, inf where dropped (uniform < dropout_prob) or out of range; float32
    throughout, as the array expressions. All four arrays C-contiguous: `ravel` must give views."""
    flat_r, flat_n, flat_u, flat_o = ranges.ravel(), noise.ravel(), uniform.ravel(), out.ravel()
    for k in range(flat_r.size):
        r = flat_r[k] + noise_std * flat_n[k]
        flat_o[k] = np.inf if (flat_u[k] < dropout_prob) | (r < range_min) | (r > range_max) else r


@numba.njit(cache=True, error_model="numpy")
def _goals_due_kernel(pos, goal, radius, goal_age, dt, reached, stuck_time, due):
    """Every walker's goal ages by dt; due (B, A): it reached its goal, or a pedestrian (not the target,
    which keeps its route) had it longer than `stuck_time`."""
    for b in range(pos.shape[0]):
        for a in range(pos.shape[1]):
            goal_age[b, a] += dt
            dx, dy = goal[b, a, 0] - pos[b, a, 0], goal[b, a, 1] - pos[b, a, 1]
            near = math.sqrt(dx * dx + dy * dy) < reached
            due[b, a] = radius[b, a] > 0 and (near or (a > 0 and goal_age[b, a] > stuck_time))


@numba.njit(cache=True, error_model="numpy")
def _encoders_kernel(vel, scale, draws, wheel_radius, track_width, dt, slip_std, noise_std, positions,
                     speeds):
    """`kinematics.wheel_speeds(vel) * dt / scale` turned with slip (draws[:, 0]) into `positions`, and the
    speeds they measure with noise (draws[:, 1]), operation for operation as the array expressions."""
    half_track = 0.5 * track_width
    for b in range(vel.shape[0]):
        for i in range(vel.shape[1]):
            v, w = vel[b, i, 0], vel[b, i, 1]
            left, right = (v - half_track * w) / wheel_radius, (v + half_track * w) / wheel_radius
            for k, wheel in ((0, left), (1, right)):
                turned = wheel * dt / scale[b, i, k] * (1.0 + slip_std * draws[b, 0, i, k])
                positions[b, i, k] += turned
                speeds[b, i, k] = turned / dt + noise_std * draws[b, 1, i, k]


def _clear(m, pos: np.ndarray, radius: float, placed: list) -> bool:
    if _point_static_distance(float(pos[0]), float(pos[1]), m.segments, m.circles) < radius + 0.1:
        return False
    return all(np.hypot(*(pos - c[:2])) >= radius + c[2] + 0.1 for c in placed)


def _free_point(rng: np.random.Generator, region, radius: float, m, placed: list, accept=None) -> np.ndarray:
    """A uniform point in `region` clear of static geometry and of `placed` circles, and one that `accept`
    (point -> bool) accepts where it is given (best effort)."""
    pos = region.sample(rng)
    for _ in range(SPAWN_TRIES):
        if _clear(m, pos, radius, placed) and (accept is None or accept(pos)):
            return pos
        pos = region.sample(rng)
    return pos


def spawn_poses(sc: Scenario, n: int, radius: float) -> np.ndarray:
    """(n, 3) robot start poses: the scenario's, then extra robots placed on a grid behind the first spawn,
    each clear of walls, the target and earlier robots (deterministic, no random draw)."""
    poses = [np.array([p.x, p.y, p.theta]) for p in sc.robots[:n]]
    if len(poses) == n:
        return np.array(poses).reshape(n, 3)
    m = sc.static_map()
    first = poses[0]
    c, s = math.cos(first[2]), math.sin(first[2])
    placed = [np.array([sc.target.start.x, sc.target.start.y, sc.target.radius])]
    placed += [np.array([p[0], p[1], radius]) for p in poses]
    spacing = 2.0 * radius + 0.4
    for ring in range(1, 30):
        for back in range(0, ring + 1):
            for side in sorted(range(-ring, ring + 1), key=abs):
                if max(back, abs(side)) != ring or len(poses) == n:
                    continue
                dx, dy = -back * spacing, side * spacing
                pos = np.array([first[0] + c * dx - s * dy, first[1] + s * dx + c * dy])
                if _clear(m, pos, radius, placed):
                    poses.append(np.array([pos[0], pos[1], first[2]]))
                    placed.append(np.array([pos[0], pos[1], radius]))
        if len(poses) == n:
            return np.array(poses)
    raise ValueError(f"scenario {sc.name!r}: no free place for {n} robots")
