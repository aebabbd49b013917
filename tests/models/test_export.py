"""The exported ONNX actor computes what the torch actor computes, and the robot's runtime accepts it."""

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from models.export import COMMAND_OUTPUT, export_onnx
from models.networks import Actor, NetworkConfig
from onboard.observation import ObservationSpec, build_observation
from onboard.policy import OnnxPolicy, PolicySpecError, action_to_command

SMALL = NetworkConfig(conv1=4, conv2=8, map_features=16, lstm_hidden=8, hidden=32)


def random_observations(spec: ObservationSpec, n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    maps = (rng.random((n, spec.frames, spec.grid_h, spec.grid_w)) < 0.08).astype(np.float32)
    goals = rng.uniform(-4.0, 4.0, (n, spec.goal_history, 2))
    velocity = np.stack([rng.uniform(0.0, 0.7, n), rng.uniform(-1.5, 1.5, n)], axis=1)
    return build_observation(spec, maps, goals, velocity)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    spec = ObservationSpec()
    torch.manual_seed(0)
    actor = Actor(spec, SMALL).eval()
    with torch.no_grad():  # a non-trivial output range: an untrained net sits near 0
        actor.head[-2].weight.mul_(20.0)
    path = export_onnx(actor, spec, tmp_path_factory.mktemp("onnx") / "policy.onnx",
                       {"seed": 7, "training_commit": "abc"})
    return spec, actor, path


def test_onnx_matches_torch_to_1e5_on_random_observations(exported):
    spec, actor, path = exported
    obs = random_observations(spec, 17, seed=1)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    action, command = session.run(["action", COMMAND_OUTPUT], obs)
    with torch.no_grad():
        ref = actor(*(torch.as_tensor(obs[k]) for k in ("maps", "goals", "velocity")))
        ref_cmd = actor.command(ref)
    assert action.shape == (17, 2)
    assert np.abs(ref.numpy()).max() > 0.3  # the comparison is not between two near-zero outputs
    np.testing.assert_allclose(action, ref.numpy(), atol=1e-5, rtol=0)
    np.testing.assert_allclose(command, ref_cmd.numpy(), atol=1e-5, rtol=0)


def test_command_output_is_the_robots_own_scaling_of_the_action(exported):
    spec, _, path = exported
    obs = random_observations(spec, 9, seed=2)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    action, command = session.run(["action", COMMAND_OUTPUT], obs)
    assert (action >= -1).all() and (action <= 1).all()
    np.testing.assert_allclose(command, action_to_command(action, spec), atol=1e-6)


def test_robot_runtime_loads_the_export_and_reads_its_metadata(exported):
    spec, actor, path = exported
    policy = OnnxPolicy(path, spec)
    obs = random_observations(spec, 1, seed=3)
    v, w = policy.act({k: x[0] for k, x in obs.items()})
    with torch.no_grad():
        ref = actor.command(actor(*(torch.as_tensor(obs[k]) for k in ("maps", "goals", "velocity"))))[0]
    assert abs(v - ref[0].item()) < 1e-5 and abs(w - ref[1].item()) < 1e-5
    meta = policy.session.get_modelmeta().custom_metadata_map
    assert json.loads(meta["seed"]) == 7 and meta["training_commit"] == "abc"
    assert json.loads(meta["action_high"]) == [0.7, 1.5]


def test_robot_refuses_the_export_under_another_spec(exported):
    _, _, path = exported
    with pytest.raises(PolicySpecError):
        OnnxPolicy(path, ObservationSpec(goal_history=4))


def test_the_shipped_model_meets_the_robot_contract_and_says_where_it_came_from():
    from models.cli import SHIPPED_MODEL

    spec = ObservationSpec()
    policy = OnnxPolicy(SHIPPED_MODEL, spec)
    obs = random_observations(spec, 32, seed=5)
    session = ort.InferenceSession(str(SHIPPED_MODEL), providers=["CPUExecutionProvider"])
    action, command = session.run(["action", COMMAND_OUTPUT], obs)
    assert (np.abs(action) <= 1).all()
    np.testing.assert_allclose(command, action_to_command(action, spec), atol=1e-5)
    np.testing.assert_allclose(policy.raw(obs), action)
    meta = policy.session.get_modelmeta().custom_metadata_map
    assert len(meta["training_commit"]) >= 40 and json.loads(meta["env_steps"]) > 0
    evaluation = json.loads(meta["evaluation"])
    assert set(evaluation["policy"]) == {"passing", "crossing", "random"}
    assert SHIPPED_MODEL.stat().st_size < 20e6
