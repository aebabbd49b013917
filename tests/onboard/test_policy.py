import numpy as np
import onnx
import pytest

from onboard.observation import (
    ObservationSpec,
    build_observation,
    spec_from_dict,
    spec_from_json,
    spec_to_dict,
    spec_to_json,
)
from onboard.policy import OnnxPolicy, PolicySpecError, action_to_command


def test_spec_round_trips_through_dict_and_json():
    spec = ObservationSpec(frames=4, resolution=0.1)
    assert spec_from_dict(spec_to_dict(spec)) == spec
    assert spec_from_json(spec_to_json(spec)) == spec


def test_spec_from_dict_names_unknown_keys():
    d = spec_to_dict(ObservationSpec())
    d["colour"] = 3
    with pytest.raises(ValueError, match="colour"):
        spec_from_dict(d)


def test_output_mapping_hits_the_exact_range_ends():
    spec = ObservationSpec()
    cmd = action_to_command(np.array([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [5.0, -7.0]]), spec)
    assert cmd[0, 0] == 0.0 and cmd[0, 1] == -1.5
    assert cmd[1, 0] == 0.7 and cmd[1, 1] == 1.5
    assert cmd[2, 0] == pytest.approx(0.35) and cmd[2, 1] == 0.0
    assert cmd[3, 0] == 0.7 and cmd[3, 1] == -1.5  # out-of-range outputs saturate, never exceed


def test_policy_refuses_a_model_built_for_another_spec(other_spec_onnx):
    with pytest.raises(PolicySpecError, match="grid_h: 64 != 40"):
        OnnxPolicy(other_spec_onnx, ObservationSpec())


def test_policy_refuses_a_model_without_a_spec(actor_onnx, tmp_path):
    proto = onnx.load(str(actor_onnx))
    del proto.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save(proto, str(bare))
    with pytest.raises(PolicySpecError, match="no 'observation_spec'"):
        OnnxPolicy(bare, ObservationSpec())


def test_policy_accepts_its_own_spec_and_acts_inside_the_ranges(actor_onnx):
    spec = ObservationSpec()
    policy = OnnxPolicy(actor_onnx, spec)
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = build_observation(
            spec, rng.random((3, 40, 40)) > 0.9, rng.normal(0, 3, (8, 2)), rng.uniform([0, -1.5], [0.7, 1.5])
        )
        v, w = policy.act(obs)
        assert 0.0 <= v <= 0.7 and -1.5 <= w <= 1.5


def test_a_batch_of_observations_acts_as_each_observation_alone(actor_onnx):
    spec = ObservationSpec()
    policy = OnnxPolicy(actor_onnx, spec)
    rng = np.random.default_rng(1)
    observations = [
        build_observation(
            spec, rng.random((3, 40, 40)) > 0.9, rng.normal(0, 3, (8, 2)), rng.uniform([0, -1.5], [0.7, 1.5])
        )
        for _ in range(3)
    ]
    alone = [policy.act(o) for o in observations]
    np.testing.assert_allclose(policy.act_many(observations), alone, atol=1e-6)
    assert policy.act_many([]) == []


def test_onnx_matches_torch_on_the_same_weights(actor_onnx):
    import torch

    from models.networks import Actor

    spec = ObservationSpec()
    torch.manual_seed(1)
    model = Actor(spec).eval()
    rng = np.random.default_rng(1)
    obs = build_observation(
        spec,
        rng.random((2, 3, 40, 40)) > 0.8,
        rng.normal(0, 2, (2, 8, 2)),
        rng.uniform([0, -1.5], [0.7, 1.5], (2, 2)),
    )
    with torch.inference_mode():
        ref = model(*(torch.from_numpy(obs[k]) for k in ("maps", "goals", "velocity"))).numpy()
    out = OnnxPolicy(actor_onnx, spec).raw(obs)
    np.testing.assert_allclose(out, ref, atol=1e-5)


def test_observation_is_normalised_to_unit_interval():
    spec = ObservationSpec()
    obs = build_observation(
        spec, np.ones((3, 40, 40)), np.array([[-100.0, 100.0]] * 8), np.array([0.7, -1.5])
    )
    assert obs["maps"].shape == (1, 3, 40, 40)
    assert obs["goals"].min() == 0.0 and obs["goals"].max() == 1.0
    np.testing.assert_array_equal(obs["velocity"], [1.0, 0.0])
    centre = build_observation(spec, np.zeros((3, 40, 40)), np.zeros((8, 2)), np.array([0.35, 0.0]))
    np.testing.assert_allclose(centre["goals"], 0.5)
    np.testing.assert_allclose(centre["velocity"], 0.5)


def test_acting_on_one_observation_maps_the_network_output_exactly(actor_onnx):
    spec = ObservationSpec()
    policy = OnnxPolicy(actor_onnx, spec)
    rng = np.random.default_rng(2)
    for _ in range(10):
        obs = build_observation(
            spec, rng.random((3, 40, 40)) > 0.9, rng.normal(0, 3, (8, 2)), rng.uniform([0, -1.5], [0.7, 1.5])
        )
        expected = action_to_command(policy.raw({k: v[None] for k, v in obs.items()})[0], spec)
        assert policy.act(obs) == (float(expected[0]), float(expected[1]))
