"""The world in real time: a thread steps `World` every `world.dt` of wall time, taking each robot's body
command from its emulated motor controllers and handing back its encoder readings and lidar ranges.

If a step is late (a loaded machine), the next one is not hurried: the world keeps its own time and the
runner counts the overruns, so a slow host shows as `late_steps`, never as a faster world.

`hide_target(True)` renders every lidar with a wall between it and the target (the `target-occlude` fault,
`World.scan_ranges_target_behind_wall`): the target stays in the world, walking and colliding as before, but
each lidar sees a wall in its place, square to its line to the target, until `hide_target(False)`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from sim_hil.sil.rig import RobotRig
from sim_hil.world import World
from sim_hil.world.recording import Recorder

log = logging.getLogger(__name__)

TRAIL_S = 60.0  # s of true poses kept for truth_at


@dataclass(frozen=True, slots=True)
class Contact:
    """The onset of a robot's contact with one kind of thing: world time, robot index, kind, the robot's
    speed and commanded speed just before, and for a pedestrian who closed the gap: the robot's speed towards
    the pedestrian and the pedestrian's towards the robot (m/s), so a robot standing still while a pedestrian
    walks into it reads robot_closing 0, other_closing > 0."""

    t: float
    robot: int
    kind: str
    v: float
    v_cmd: float
    robot_closing: float = float("nan")
    other_closing: float = float("nan")


class WorldRunner:
    def __init__(self, world: World, rigs: list[RobotRig]) -> None:
        if len(rigs) != world.n_robots:
            raise ValueError(f"{len(rigs)} rigs for {world.n_robots} robots")
        self.world = world
        self.rigs = rigs
        self.recorder = Recorder()
        self.lock = threading.Lock()  # held while stepping; hold it to read the world consistently
        self.late_steps = 0
        self.max_lateness = 0.0
        self.steps = 0
        self.contact_steps = 0  # recorded steps in which some robot touched something
        self.contacts: list[Contact] = []  # recorded contact onsets
        # (monotonic time, world time, seen): each change of "some robot has a clear line to the target" (none
        # while it is hidden)
        self.target_sight: list[tuple[float, float, bool]] = []
        self._touching: set[tuple[int, str]] = set()
        # (UNIX time, target x, y, then every robot's x, y, theta) after each step, the last TRAIL_S of them:
        # the truth a message stamped by the robots' and the coordinator's clocks (UNIX) is judged against
        self.trail: deque[np.ndarray] = deque(maxlen=round(TRAIL_S / world.dt))
        self.target_hidden = False  # set by hide_target; read by the world thread under the lock
        self._stop = threading.Event()
        self._recording = threading.Event()
        self._thread = threading.Thread(target=self._run, name="world", daemon=True)
        self._publish_sensors()

    def start(self) -> None:
        self._thread.start()

    def start_recording(self) -> None:
        """Record from the next step on (the metrics cover the run from here)."""
        self._recording.set()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)

    def hide_target(self, hidden: bool) -> None:
        """From the next step on, the lidars see the target (False) or not (True)."""
        with self.lock:
            self.target_hidden = hidden

    def _publish_sensors(self) -> None:
        w = self.world
        ranges = w.scan_ranges_target_behind_wall() if self.target_hidden else w.scan_ranges()
        for i, rig in enumerate(self.rigs):
            rig.scans.update(ranges[i])
            ws = w.wheel_state(i)
            rig.measured(ws.left_position, ws.right_position, ws.left_velocity, ws.right_velocity)

    def step(self) -> None:
        """One world step now (the thread's body; tests may call it directly)."""
        commands = np.array([rig.body_command() for rig in self.rigs])
        with self.lock:
            before = self._bodies()
            info = self.world.step(commands)
            if self._recording.is_set():
                self.recorder.add(self.world, info)
                self.contact_steps += bool(info.kinds.any())
                self._log_contacts(info.collision_kinds, before, commands)
                self._log_sight()
            w = self.world
            self.trail.append(np.concatenate(([time.time()], w.target_pose[:2], w.robot_poses.ravel())))
            self._publish_sensors()
        self.steps += 1

    def truth_at(self, unix_t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(target x, y; robots (R, 3)) as they truly were after the step nearest UNIX time unix_t (10 Hz: at
        1 m/s, 5 cm off at most); None where unix_t lies outside the kept trail."""
        with self.lock:
            if not self.trail:  # before the first step
                return None
            trail = np.array(self.trail)
        if not trail[0, 0] <= unix_t <= trail[-1, 0]:
            return None
        row = trail[int(np.argmin(np.abs(trail[:, 0] - unix_t)))]
        return row[1:3], row[3:].reshape(-1, 3)

    def _bodies(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        w = self.world
        return w.robot_poses, w.robot_velocities, w.pedestrian_positions, w.pedestrian_velocities

    def _log_contacts(self, hits: list, before: tuple, commands: np.ndarray) -> None:
        poses, vels, ped_pos, ped_vel = before
        touching = {(int(i), k) for i, k in hits}
        for i, kind in sorted(touching - self._touching):
            c = Contact(self.world.time, i, kind, float(vels[i, 0]), float(commands[i, 0]))
            if kind == "pedestrian" and len(ped_pos):
                gap = ped_pos - poses[i, :2]
                j = int(np.argmin(np.hypot(gap[:, 0], gap[:, 1])))
                u = gap[j] / max(float(np.hypot(*gap[j])), 1e-9)
                heading = np.array([np.cos(poses[i, 2]), np.sin(poses[i, 2])])
                robot_closing = float(vels[i, 0] * heading @ u)
                c = replace(c, robot_closing=robot_closing, other_closing=float(-ped_vel[j] @ u))
            self.contacts.append(c)
            log.warning(
                "sil event=contact t=%.2f robot=%d kind=%s v=%.2f v_cmd=%.2f robot_closing=%.2f "
                "other_closing=%.2f", c.t, i, kind, c.v, c.v_cmd, c.robot_closing, c.other_closing
            )
        self._touching = touching

    def _log_sight(self) -> None:
        w = self.world
        target = w.target_pose[:2]
        seen = not self.target_hidden and any(w.line_of_sight(p[:2], target) for p in w.robot_poses)
        if not self.target_sight or self.target_sight[-1][2] != seen:
            self.target_sight.append((time.monotonic(), w.time, seen))

    def longest_unseen(self) -> float:
        """The longest recorded stretch (world seconds) in which no robot had a clear line to the target."""
        longest, since = 0.0, None
        for _, t, seen in self.target_sight:
            if not seen and since is None:
                since = t
            elif seen and since is not None:
                longest, since = max(longest, t - since), None
        if since is not None:
            longest = max(longest, self.world.time - since)
        return longest

    def _run(self) -> None:
        dt = self.world.dt
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.step()
            next_t += dt
            lag = time.monotonic() - next_t
            if lag > 0.0:
                self.late_steps += 1
                self.max_lateness = max(self.max_lateness, lag)
                next_t = time.monotonic()  # do not hurry to catch up: the world keeps its own pace
            else:
                self._stop.wait(-lag)
