"""Shared fixtures: the training package's actor (3D-CNN + LSTM), randomly initialised, exported under the
policy contract by `models.export` (tests may use torch; `onboard` itself never does)."""

import warnings

import numpy as np
import pytest

from msgs.geometry import Pose2D
from onboard.core import OnboardConfig, OnboardCore
from onboard.observation import ObservationSpec
from onboard.odometry import OdometryConfig


def _export(tmp_path_factory, name: str, metadata_spec: ObservationSpec | None):
    torch = pytest.importorskip("torch")
    from models.export import export_onnx
    from models.networks import Actor
    from onboard.observation import spec_to_json
    from onboard.policy import SPEC_METADATA_KEY

    spec = ObservationSpec()
    path = tmp_path_factory.mktemp("models") / name
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore"
        )  # torch's exporter warns about the LSTM batch size; the batch is 1 here
        torch.manual_seed(1)
        meta = {SPEC_METADATA_KEY: spec_to_json(metadata_spec)} if metadata_spec else None
        export_onnx(Actor(spec), spec, path, metadata=meta)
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
