"""Ground-truth trajectories of one episode, as plain arrays for `sim_hil.metrics` and `sim_hil.plot`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_hil.world.world import StepInfo, World


@dataclass(frozen=True, slots=True, eq=False)
class EpisodeRecord:
    """T samples, each taken after a step: times (T,), robots (T, R, 3), target (T, 3), pedestrians (T, P, 2),
    pedestrian_radius (P,), scripted (T, M, 2), collisions (T, R, 4) bool in sim_hil.world.KINDS order."""

    times: np.ndarray
    robots: np.ndarray
    target: np.ndarray
    pedestrians: np.ndarray
    pedestrian_radius: np.ndarray
    scripted: np.ndarray
    collisions: np.ndarray


class Recorder:
    """Call `add(world, info)` after every `world.step`; `record()` returns the arrays."""

    def __init__(self) -> None:
        self._rows: list[tuple] = []
        self._ped_radius = np.zeros(0)

    def add(self, world: World, info: StepInfo) -> None:
        self._ped_radius = world.pedestrian_radius
        self._rows.append(
            (
                world.time,
                world.robot_poses,
                world.target_pose.copy(),
                world.pedestrian_positions,
                world.scripted_robot_positions,
                info.kinds.copy(),
            )
        )

    def record(self) -> EpisodeRecord:
        if not self._rows:
            raise ValueError("nothing recorded")
        cols = list(zip(*self._rows, strict=True))
        return EpisodeRecord(
            np.array(cols[0]),
            np.stack(cols[1]),
            np.stack(cols[2]),
            np.stack(cols[3]),
            self._ped_radius,
            np.stack(cols[4]),
            np.stack(cols[5]),
        )
