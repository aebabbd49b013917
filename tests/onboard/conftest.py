"""Shared fixtures: a small randomly initialised actor (3D-CNN + LSTM) exported under the policy contract."""

import warnings

import numpy as np
import pytest

from msgs.geometry import Pose2D
from onboard.core import OnboardConfig, OnboardCore
from onboard.observation import ObservationSpec
from onboard.odometry import OdometryConfig


def _export(tmp_path_factory, name: str, metadata_spec: ObservationSpec | None):
    pytest.importorskip("torch")
    from onboard.reference_actor import build_actor, export_actor

    spec = ObservationSpec()
    path = tmp_path_factory.mktemp("models") / name
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore"
        )  # torch's exporter warns about the LSTM batch size; the batch is 1 here
        export_actor(build_actor(spec, seed=1), spec, path, metadata_spec=metadata_spec)
    return path


@pytest.fixture(scope="session")
def actor_onnx(tmp_path_factory):
    return _export(tmp_path_factory, "actor.onnx", None)


@pytest.fixture(scope="session")
def other_spec_onnx(tmp_path_factory):
    """Same network, but its metadata says it was trained for 64 x 64 maps at 0.1 m."""
    return _export(tmp_path_factory, "other.onnx", ObservationSpec(grid_h=64, grid_w=64, resolution=0.1))


def core_for(world, robot: int = 0, **overrides) -> OnboardCore:
    """A core configured like the world's robot: its spawn pose as anchor, its lidar mount and wheels."""
    spec = world.robot_spec
    m = spec.lidar.mount
    cfg = OnboardConfig(
        anchor=tuple(float(x) for x in world.robot_poses[robot]),
        lidar_mount=(m.x, m.y, m.theta),
        odometry=OdometryConfig(wheel_radius=spec.wheel_radius, track_width=spec.track_width),
        **overrides,
    )
    return OnboardCore(cfg)


def scan_points_fleet(world, robot: int = 0) -> np.ndarray:
    """The robot's current valid returns in the fleet frame, through its true pose (ground truth)."""
    scan = world.scan(robot)
    ok = np.isfinite(scan.ranges)
    a, r = scan.angles()[ok], scan.ranges[ok].astype(np.float64)
    laser = Pose2D(*world.robot_poses[robot]).compose(world.robot_spec.lidar.mount)
    return laser.apply(np.stack([r * np.cos(a), r * np.sin(a)], axis=-1))


@pytest.fixture(scope="session")
def sim():
    """(core_for, scan_points_fleet) for tests that drive the core with the simulated world."""
    pytest.importorskip("sim_hil.world")
    return core_for, scan_points_fleet
