"""The real-time world's record of where the target truly was, by UNIX time (what stamped messages are judged
against)."""

import numpy as np

from sim_hil.scenarios import load_scenario
from sim_hil.sil.world_runner import WorldRunner
from sim_hil.world import World


class StillRig:
    """A robot whose motor controllers command nothing; it drops the world's sensor readings."""

    class _Scans:
        def update(self, ranges) -> None:
            pass

    scans = _Scans()

    def body_command(self) -> tuple[float, float]:
        return 0.0, 0.0

    def measured(self, *readings) -> None:
        pass


def test_truth_at_gives_the_step_nearest_a_stamp_and_knows_only_the_kept_trail():
    world = World(load_scenario("crowd"), seed=0, n_robots=2)
    runner = WorldRunner(world, [StillRig(), StillRig()])
    assert runner.truth_at(0.0) is None  # nothing kept before the first step
    path, poses = [], []
    for _ in range(30):
        runner.step()
        path.append(world.target_pose[:2].copy())
        poses.append(world.robot_poses.copy())
    stamps = np.array([row[0] for row in runner.trail])
    assert len(stamps) == 30 and np.all(np.diff(stamps) >= 0)
    assert np.linalg.norm(path[-1] - path[0]) > 0.1, "the target did not walk: every step would look alike"
    target, robots = runner.truth_at(stamps[10])
    k = int(np.flatnonzero(stamps == stamps[10])[0])  # steps within one clock tick share a stamp
    assert np.allclose(target, path[k]) and np.allclose(robots, poses[k])
    assert robots.shape == (2, 3)
    assert runner.truth_at(stamps[0] - 1.0) is None
    assert runner.truth_at(stamps[-1] + 1.0) is None
