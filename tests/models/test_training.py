"""A few hundred steps of the real training path: env, buffer, updates, checkpoint, resume and export."""

import csv
import json

import numpy as np
import pytest
import torch

from models.buffer import ReplayBuffer
from models.cli import main
from models.td3 import Agent, load_config, td3_update
from onboard.observation import ObservationSpec
from onboard.policy import OnnxPolicy

TINY = """
name = "tiny"
seed = 3
total_steps = 150
random_steps = 20
demo_steps = 30
bc_updates = 20
critic_warmup = 10
buffer_size = 3000
batch_size = 16
updates_per_step = 1
eval_every = 100
eval_episodes = 1
checkpoint_every = 50
log_every = 25
[env]
n_worlds = 2
n_robots = 2
obstacles = [1, 3]
world_steps = 40
max_episode_steps = 20
[network]
conv1 = 2
conv2 = 4
map_features = 8
lstm_hidden = 4
hidden = 16
"""


def test_train_checkpoint_resume_export_end_to_end(tmp_path, capsys):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    runs = str(tmp_path / "runs")
    assert main(["train", "--config", str(config), "--runs", runs, "--total-steps", "100"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    run = tmp_path / "runs" / out["run"].split("/")[-1]
    assert out["steps"] == 100 and (run / "checkpoint.pt").exists() and (run / "curves.png").exists()
    first = torch.load(run / "checkpoint.pt", weights_only=False)
    assert first["env_steps"] == 100 * 4 and first["warm_started"]
    assert set(first["last_eval"]["scenes"]) == {"passing", "crossing", "random"}
    assert (run / "snapshots" / "step0000100.pt").exists()

    assert main(["resume", str(run), "--total-steps", "150"]) == 0
    resumed = torch.load(run / "checkpoint.pt", weights_only=False)
    assert resumed["t"] == 150 and resumed["n_updates"] > first["n_updates"]
    with (run / "metrics.csv").open() as f:
        steps = [int(r["step"]) for r in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[-1] == 150  # no duplicated rows after the resume
    # the resumed actor moved on from the checkpoint it started from
    a0, a1 = first["agent"]["actor"], resumed["agent"]["actor"]
    assert any(not torch.equal(a0[k], a1[k]) for k in a0)

    onnx_path = tmp_path / "policy.onnx"
    assert main(["export", str(run / "checkpoint.pt"), "--out", str(onnx_path)]) == 0
    policy = OnnxPolicy(onnx_path, ObservationSpec())
    meta = policy.session.get_modelmeta().custom_metadata_map
    assert json.loads(meta["seed"]) == 3 and json.loads(meta["env_steps"]) == 600
    assert meta["training_commit"] == (run / "commit.txt").read_text().strip()
    assert "passing" in json.loads(meta["evaluation"])["scenes"]


def test_buffer_round_trips_maps_bit_exactly_and_survives_save_load(tmp_path):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(10, (1, 3, 40, 40), (8, 2), seed=1)

    def obs(n):
        return {"maps": (rng.random((n, 1, 3, 40, 40)) < 0.1).astype(np.float32),
                "goals": rng.random((n, 8, 2)).astype(np.float32),
                "velocity": rng.random((n, 2)).astype(np.float32)}

    o, o2 = obs(4), obs(4)
    buf.add(o, np.ones((4, 2)), np.arange(4.0), o2, np.array([0, 1, 0, 1]), demo=True)
    np.testing.assert_array_equal(buf._unpack(buf.maps[:4]), o["maps"])
    np.testing.assert_array_equal(buf._unpack(buf.next_maps[:4]), o2["maps"])
    buf.save(tmp_path / "b.npz")
    other = ReplayBuffer(10, (1, 3, 40, 40), (8, 2), seed=99)
    other.load(tmp_path / "b.npz")
    assert other.size == 4 and (other.demo[:4] == 1).all()
    mine, theirs = buf.sample(6), other.sample(6)  # same contents and the same sampling stream
    for k, v in mine.items():
        np.testing.assert_array_equal(v, theirs[k])


def test_td3_target_bootstraps_on_truncation_but_not_on_termination():
    cfg = load_config_from_text(TINY)
    cfg = type(cfg)(**{**cfg.__dict__, "lr_critic": 0.0, "policy_noise": 0.0})  # the critic stays put
    agent = Agent(cfg, ObservationSpec())
    rng = np.random.default_rng(0)
    n = 8
    maps = np.zeros((n, 1, 3, 40, 40), np.float32)
    batch = {"maps": maps, "next_maps": maps, "goals": rng.random((n, 8, 2)).astype(np.float32),
             "next_goals": rng.random((n, 8, 2)).astype(np.float32), "velocity": np.zeros((n, 2), np.float32),
             "next_velocity": np.zeros((n, 2), np.float32), "actions": np.zeros((n, 2), np.float32),
             "rewards": np.zeros(n, np.float32), "terminated": np.array([1, 0] * 4, np.float32),
             "demo": np.zeros(n, np.float32)}
    # make the target critics' value large and positive: a bootstrapped target is then far from 0
    for q in (agent.qf1_target, agent.qf2_target):
        torch.nn.init.constant_(q.head[-1].bias, 50.0)
    losses = td3_update(agent, batch, cfg)

    def t(*keys):
        return tuple(torch.as_tensor(batch[k]) for k in keys)

    with torch.no_grad():
        pred = agent.qf1(*t("maps", "goals", "velocity"), torch.as_tensor(batch["actions"]))
        s2 = t("next_maps", "next_goals", "next_velocity")
        a2 = agent.actor_target(*s2)
        q2 = torch.min(agent.qf1_target(*s2, a2), agent.qf2_target(*s2, a2))
    y = (1.0 - torch.as_tensor(batch["terminated"])) * cfg.gamma * q2
    assert y[1] > 40 and y[0] == 0  # truncated rows bootstrap, terminated rows do not
    assert losses["losses/qf1"] == pytest.approx(torch.mean((pred - y) ** 2).item(), rel=1e-6)


def load_config_from_text(text):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.toml"
        p.write_text(text)
        return load_config(p)
