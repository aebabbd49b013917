"""The coordinator's pure core: all robots' reports in, one goal per robot out.

FleetCore.step(reports, now) runs target fusion, the target-centred map, the potential field, the iterative
formation and the assignment (or one of the paper's baselines instead of field and formation) and returns a
FormationPlan in the fleet frame. No clock, sockets or threads: the caller passes `now`.

Search: when no robot has seen the target for longer than the fusion's `lost_timeout`, the fused track is
LOST, and the coordinator keeps planning around the fused estimate (the plan's target carries status LOST:
a search plan; `event=search_begin` / `search_end` / `search_timeout` in the log) until the target has gone
unseen for `search_timeout`; then it publishes no plan, as it does for a track never seen. The estimate goes
on being predicted by the fusion's constant-velocity model (its covariance growing), not held: a person who
walks behind a wall mostly walks on, and the robots' own trackers coast with the same model; held at the
spot where the track went LOST, it would fall 1 m behind a person walking at 0.35 m/s within 3 s. (A robot
re-designates only on a TRACKING estimate, within a reach bounded by its covariance: onboard.target_tracker.)
The formation around the estimate puts the robots where the potential field's visibility term wants them:
with a clear line to the predicted target, round the occluder.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fleet.assignment import AssignmentConfig, assign, keep_bonus
from fleet.baselines import fixed_points, single_point
from fleet.formation import FormationConfig, choose_points
from fleet.fusion import FusionConfig, TargetFusion
from fleet.potential_field import FieldConfig, FieldState, PotentialField
from fleet.target_map import TargetMap, TargetMapConfig
from fleet.visibility import ScanProfiles
from msgs.config import param
from msgs.geometry import Pose2D
from msgs.messages import FormationPlan, RobotMode, RobotReport, TargetEstimate, TargetStatus

log = logging.getLogger(__name__)

MODES = ("potential", "fixed", "single")

# Robots in these modes cannot drive to a goal: they get none and stay in the map as obstacles.
_INACTIVE = (RobotMode.ESTOP, RobotMode.FAULT)


@dataclass(frozen=True, slots=True)
class FleetConfig:
    mode: str = param("potential", "formation planner: the potential field or a paper baseline",
                      choices=MODES)
    max_report_age: float = param(0.5, "reports older than this at plan time are ignored", "s", lo=0.0,
                                  hi=60.0)
    max_report_lead: float = param(0.2, "reports stamped this far after plan time (clock skew) are ignored",
                                   "s", lo=0.0, hi=60.0)
    search_timeout: float = param(
        10.0, "plans go on around the predicted target (a search, target status LOST) until no robot has "
        "seen it for this long; then no plan (at most fusion.lost_timeout: no search)", "s", lo=0.0, hi=120.0)
    restart_min_gap: float = param(
        0.45, "a LOST track is not restarted on an estimate closer than this to another robot's reported "
        "position: a robot's body and a person's are at least 0.2 + 0.25 m apart, centre to centre, and a "
        "lock on a robot's arc lies 0.3-0.4 m from its reported pose (fit offset, odometry drift)", "m",
        lo=0.0, hi=5.0)
    fusion: FusionConfig = param(FusionConfig(), "target fusion")
    map: TargetMapConfig = param(TargetMapConfig(), "target-centred obstacle map")
    field: FieldConfig = param(FieldConfig(), "potential field and admissible goals")
    formation: FormationConfig = param(FormationConfig(), "iterative formation")
    assignment: AssignmentConfig = param(AssignmentConfig(), "point-to-robot assignment")


@dataclass(frozen=True, slots=True, eq=False)
class PlanSnapshot:
    """What the last plan was made from, target frame, for plots and diagnostics."""

    target_pose: Pose2D  # fleet frame
    occupancy: np.ndarray  # (cells, cells)
    field: FieldState | None  # None in the baseline modes
    points: np.ndarray  # (M, 2) formation points, target frame, in the order chosen
    robots: np.ndarray  # (N, 2) robot positions, target frame, in plan order
    goals: np.ndarray  # (N, 2) goals, target frame, in plan order


class FleetCore:
    """The planner. `epoch` goes into every plan (msgs.messages.FormationPlan), `seq` counts them from 1."""

    def __init__(self, cfg: FleetConfig | None = None, epoch: int = 0) -> None:
        self.cfg = cfg if cfg is not None else FleetConfig()
        self.epoch = epoch
        self.mode = self.cfg.mode
        self.fusion = TargetFusion(self.cfg.fusion)
        self.map = TargetMap(self.cfg.map)
        self.field = PotentialField(self.map.grid, self.cfg.field)
        self.seq = 0
        self.last: PlanSnapshot | None = None
        self._heading: float | None = None
        self._slots: dict[str, np.ndarray] = {}  # robot id -> last formation point, target frame
        self._mapped: dict[str, float] = {}  # robot id -> stamp of its last report put in the map
        self.searching = False  # the last plan was a search plan (target LOST, within search_timeout)

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {list(MODES)}")
        self.mode = mode

    def step(self, reports: Sequence[RobotReport], now: float) -> FormationPlan | None:
        """The plan at `now`, or None when there is nothing to plan: no fresh report, or no target track
        (never seen, or unseen for longer than search_timeout)."""
        fresh = self._fresh(reports, now)
        estimates = [r.target for r in fresh]
        if self.fusion.lost(now):
            estimates = self._off_robots(fresh)
        target = self.fusion.step(estimates, now)
        if not fresh or target is None or not self._plannable(target, now):
            return None
        active = [r for r in fresh if r.mode not in _INACTIVE]
        robots = np.array([[r.pose.x, r.pose.y] for r in active]).reshape(-1, 2)
        target_pose = Pose2D(target.x, target.y, self._target_heading(target, robots))
        self._add_scans(fresh, robots, target)
        occupancy = self.map.occupancy(target_pose, now)
        to_target = target_pose.inverse()
        robots_t = to_target.apply(robots)

        state = None
        n = len(active)
        if self.mode == "potential":
            moving = target.speed >= self.cfg.field.cone_min_speed
            profiles = ScanProfiles.from_scans(np.array([[r.pose.x, r.pose.y] for r in fresh]),
                                               [r.scan_points for r in fresh])
            state = self.field.evaluate(occupancy, moving,
                                        lambda xy: profiles.seen_free(target_pose.apply(xy)), robots_t)
            previous = np.array([self._slots[r.robot_id] for r in active if r.robot_id in self._slots])
            points_t = choose_points(self.field, state, n, self.cfg.formation, previous)
        elif self.mode == "fixed":
            points_t = fixed_points(n, self.cfg.field.comfort_distance)
        else:
            points_t = single_point(self.cfg.field.comfort_distance)[:n]

        # Assignment in the target frame: the same distances as in the fleet frame, and the slots compare.
        slots = [self._slots.get(r.robot_id) for r in active]
        which = assign(robots_t, points_t, keep_bonus(slots, points_t, self.cfg.assignment))
        # A robot left without a point (the free space around the target is full) holds its position.
        goals_t = robots_t.copy()
        goals_t[which >= 0] = points_t[which[which >= 0]]
        if (which < 0).any():
            log.info("event=short_formation robots=%d points=%d", n, len(points_t))
        self._slots = {r.robot_id: goals_t[i] for i, r in enumerate(active) if which[i] >= 0}

        self.seq += 1
        self.last = PlanSnapshot(target_pose, occupancy, state, points_t, robots_t, goals_t)
        return FormationPlan(now, self.seq, self.mode, target, tuple(r.robot_id for r in active),
                             target_pose.apply(goals_t).reshape(-1, 2), _positions_at(fresh, now), self.epoch)

    def _plannable(self, target: TargetEstimate, now: float) -> bool:
        """Tracked, occluded, or LOST and searched for: unseen for at most search_timeout."""
        lost = target.status is TargetStatus.LOST
        unseen = now - self.fusion.last_measured
        if lost and unseen > self.cfg.search_timeout:
            if self.searching:
                log.warning("event=search_timeout unseen_s=%.2f x=%.2f y=%.2f", unseen, target.x, target.y)
            self.searching = False
            return False
        if lost and not self.searching:
            log.warning("event=search_begin unseen_s=%.2f x=%.2f y=%.2f", unseen, target.x, target.y)
        elif self.searching and not lost:
            log.warning("event=search_end status=%s x=%.2f y=%.2f", target.status.name, target.x, target.y)
        self.searching = lost
        return True

    def _off_robots(self, fresh: list[RobotReport]) -> list[TargetEstimate | None]:
        """The robots' estimates, less those closer than restart_min_gap to another robot's reported position.
        Used to restart a LOST track only: the restart takes any TRACKING estimate ungated, and a robot whose
        own track coasted long unseen takes the nearest target-sized body in its gate, in a search often a
        robot of the formation (seen in the fast fleet; in the SIL, 2026-12-16, one such lock lay 0.27 m from
        the robot's true centre, and the robots' drift adds to that)."""
        xy = np.array([[r.pose.x, r.pose.y] for r in fresh])
        reach = self.cfg.restart_min_gap
        out = []
        for i, r in enumerate(fresh):
            if r.target is None:
                out.append(None)
                continue
            d = np.hypot(*(xy - r.target.position).T)
            d[i] = np.inf
            inside = (d < reach).any()
            if inside and r.target.status is TargetStatus.TRACKING:
                log.info("event=restart_refused robot=%s x=%.2f y=%.2f inside=%s", r.robot_id, r.target.x,
                         r.target.y, fresh[int(np.argmin(d))].robot_id)
            out.append(None if inside else r.target)
        return out

    def _fresh(self, reports: Sequence[RobotReport], now: float) -> list[RobotReport]:
        """The newest report per robot, if recent, sorted by robot id."""
        newest: dict[str, RobotReport] = {}
        for r in reports:
            age = now - r.stamp
            if not (-self.cfg.max_report_lead <= age <= self.cfg.max_report_age) or not r.pose.is_finite():
                continue
            if r.robot_id not in newest or r.stamp > newest[r.robot_id].stamp:
                newest[r.robot_id] = r
        return [newest[k] for k in sorted(newest)]

    def _target_heading(self, target: TargetEstimate, robots: np.ndarray) -> float:
        """The fused heading; before the target first walks, pointing away from the robots, so that they
        start out behind it."""
        if self.fusion.heading is not None:
            self._heading = self.fusion.heading
        elif self._heading is None:
            away = target.position - (robots.mean(axis=0) if len(robots) else target.position)
            self._heading = math.atan2(away[1], away[0]) if np.hypot(*away) > 1e-6 else 0.0
        return self._heading

    def _add_scans(self, fresh: list[RobotReport], robots: np.ndarray, target: TargetEstimate) -> None:
        new = [r for r in fresh if self._mapped.get(r.robot_id) != r.stamp]
        self._mapped = {r.robot_id: r.stamp for r in fresh}
        if not new:
            return
        points = np.concatenate([np.asarray(r.scan_points).reshape(-1, 2) for r in new], dtype=np.float64)
        self.map.add(max(r.stamp for r in new), points, robots, self.cfg.field.robot_radius,
                     target.position, self.cfg.field.target_radius)


def _positions_at(reports: Sequence[RobotReport], now: float) -> np.ndarray:
    """(K, 2) every reporting robot's position at `now`, fleet frame: its report carried forward at its
    reported speed and heading (reports are at most `max_report_age` old)."""
    out = np.empty((len(reports), 2))
    for i, r in enumerate(reports):
        ahead = r.v * max(0.0, now - r.stamp)
        out[i] = (r.pose.x + ahead * math.cos(r.pose.theta), r.pose.y + ahead * math.sin(r.pose.theta))
    return out
