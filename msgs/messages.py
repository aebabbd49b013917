"""Message dataclasses. Plain data, SI units, numpy arrays for bulk data, no behaviour beyond small accessors.

Messages holding arrays use eq=False: compare them through `msgs.wire.encode` or field by field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from msgs.geometry import Pose2D


def _empty(dtype=np.float32, shape=(0,)) -> np.ndarray:
    return np.zeros(shape, dtype=dtype)


@dataclass(frozen=True, slots=True, eq=False)
class LaserScan:
    """Mirrors sensor_msgs/LaserScan. Beam i points at angle_min + i * angle_increment in `frame_id`.

    An invalid return (no echo, out of range) is `inf`, never 0. `stamp` is the time of the first beam.
    """

    stamp: float
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray  # (N,) float32, metres
    intensities: np.ndarray = field(default_factory=_empty)  # (N,) or (0,)
    time_increment: float = 0.0  # seconds between beams
    scan_time: float = 0.1  # seconds between scans
    frame_id: str = "laser"

    @property
    def angle_max(self) -> float:
        return self.angle_min + (len(self.ranges) - 1) * self.angle_increment

    def angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


@dataclass(frozen=True, slots=True)
class WheelState:
    """Both wheels after the per-wheel sign: positive means the robot moves forward. rad and rad/s."""

    stamp: float
    left_position: float
    right_position: float
    left_velocity: float
    right_velocity: float


@dataclass(frozen=True, slots=True)
class Odometry:
    """Pose in the robot's `odom` frame and body velocity (v forward m/s, w yaw rad/s)."""

    stamp: float
    pose: Pose2D
    v: float
    w: float


class TargetStatus(IntEnum):
    NONE = 0  # no target designated
    TRACKING = 1  # measured this cycle
    OCCLUDED = 2  # predicted only, within the lost timeout
    LOST = 3  # no measurement for longer than the lost timeout


@dataclass(frozen=True, slots=True, eq=False)
class TargetEstimate:
    """Constant-velocity target state [x, y, vx, vy] with its 4x4 covariance, in `frame_id`."""

    stamp: float
    x: float
    y: float
    vx: float
    vy: float
    covariance: np.ndarray  # (4, 4) float64
    status: TargetStatus
    frame_id: str = "fleet"

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)


class RobotMode(IntEnum):
    IDLE = 0  # started, no target yet
    FOLLOW_PLAN = 1  # driving to the coordinator's goal
    FOLLOW_LOCAL = 2  # plan stale: driving to the local fallback goal
    STOPPED = 3  # safety governor holds zero (reason in RobotReport.safety_reason)
    ESTOP = 4  # latched e-stop until release
    FAULT = 5  # hardware fault, axes idle until re-armed


@dataclass(frozen=True, slots=True, eq=False)
class RobotReport:
    """What a robot tells the coordinator each cycle. Poses and points are in the fleet frame."""

    robot_id: str
    stamp: float
    pose: Pose2D
    v: float
    w: float
    mode: RobotMode
    target: TargetEstimate | None
    scan_points: np.ndarray  # (N, 2) float32, fleet frame, decimated
    safety_reason: str = ""
    faults: tuple[str, ...] = ()
    rearms: int = 0  # motor watchdog trips the robot recovered from by itself since it started
    estopped: bool = False  # a fleet ESTOP is latched (it may hide behind mode FAULT; see mode_text)

    @property
    def mode_text(self) -> str:
        """The mode with every latched condition: "ESTOP+FAULT" for a faulted robot the fleet e-stopped."""
        if self.estopped and self.mode is not RobotMode.ESTOP:
            return f"ESTOP+{self.mode.name}"
        return self.mode.name


@dataclass(frozen=True, slots=True, eq=False)
class FormationPlan:
    """One goal per robot in the fleet frame. goals[i] belongs to robot_ids[i]. robot_positions: where every
    robot the coordinator hears from is at `stamp` (planned or not, in no particular order; its last report
    carried forward): bodies a robot's tracker must not take for the target."""

    stamp: float
    seq: int
    mode: str  # "potential" | "fixed" | "single"
    target: TargetEstimate
    robot_ids: tuple[str, ...]
    goals: np.ndarray  # (N, 2) float64
    robot_positions: np.ndarray = field(default_factory=lambda: _empty(np.float64, (0, 2)))  # (K, 2)
    epoch: int = 0  # u64

    def goal_for(self, robot_id: str) -> np.ndarray | None:
        try:
            return self.goals[self.robot_ids.index(robot_id)]
        except ValueError:
            return None


class CommandKind(IntEnum):
    ESTOP = 1
    RELEASE = 2
    DESIGNATE_TARGET = 3


@dataclass(frozen=True, slots=True)
class FleetCommand:
    """A command to one robot (`robot_id`) or to all (`robot_id == ""`).

    x, y: fleet frame, used by DESIGNATE_TARGET."""

    stamp: float
    kind: CommandKind
    robot_id: str = ""
    x: float = 0.0
    y: float = 0.0
