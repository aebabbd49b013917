"""Shared fixtures: a small randomly initialised actor (3D-CNN + LSTM) exported under the policy contract."""

import warnings

import pytest

from onboard.observation import ObservationSpec

torch = pytest.importorskip("torch")


def _export(tmp_path_factory, name: str, metadata_spec: ObservationSpec | None):
    from onboard.reference_actor import build_actor, export_actor

    spec = ObservationSpec()
    path = tmp_path_factory.mktemp("models") / name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch's exporter warns about the LSTM batch size; the batch is 1 here
        export_actor(build_actor(spec, seed=1), spec, path, metadata_spec=metadata_spec)
    return path


@pytest.fixture(scope="session")
def actor_onnx(tmp_path_factory):
    return _export(tmp_path_factory, "actor.onnx", None)


@pytest.fixture(scope="session")
def other_spec_onnx(tmp_path_factory):
    """Same network, but its metadata says it was trained for 64 x 64 maps at 0.1 m."""
    return _export(tmp_path_factory, "other.onnx", ObservationSpec(grid_h=64, grid_w=64, resolution=0.1))
