"""The training environment: the paper's reward terms, terminations vs truncation, autoreset, the
interface."""

import numpy as np
import pytest

from models.env import EnvConfig, FollowEnv, RewardConfig, command_to_action, reward_terms
from onboard.observation import ObservationSpec
from onboard.policy import action_to_command

R = RewardConfig()


def one(d_prev, d_now, collided=False, clearance=np.inf):
    reward, arrived, lost, hit = reward_terms(R, np.array([d_prev]), np.array([d_now]), np.array([collided]),
                                              np.array([clearance]))
    return float(reward[0]), bool(arrived[0]), bool(lost[0]), bool(hit[0])


def test_approaching_earns_w1_times_progress_and_retreating_costs_it():
    r, arrived, lost, hit = one(2.0, 1.9)
    assert r == pytest.approx(R.w1 * 0.1) and r > 0 and not (arrived or lost or hit)
    assert one(2.0, 2.1)[0] == pytest.approx(-R.w1 * 0.1)


def test_collision_gives_r_collision_and_terminates():
    r, arrived, lost, hit = one(2.0, 2.0, collided=True, clearance=0.05)
    assert hit and r == pytest.approx(R.r_collision)


def test_arrival_inside_the_arrive_distance_gives_r_arrive():
    r, arrived, lost, hit = one(0.6, R.arrive_distance - 0.01)
    assert arrived and not lost and r == pytest.approx(R.r_arrive)


def test_goal_beyond_the_lost_distance_gives_r_lost():
    r, arrived, lost, hit = one(R.lost_distance - 0.05, R.lost_distance + 0.05)
    assert lost and not arrived and r == pytest.approx(R.r_lost)


def test_proximity_penalty_grows_linearly_inside_r_plus_r_prime_and_vanishes_outside():
    zone = R.safety_radius + R.safety_margin
    assert one(2.0, 2.0, clearance=zone + 0.01)[0] == 0.0
    assert one(2.0, 2.0, clearance=0.5 * zone)[0] == pytest.approx(R.w2 * 0.5)
    assert one(2.0, 2.0, clearance=0.0)[0] == pytest.approx(R.w2) and R.w2 < 0


def test_command_to_action_inverts_the_robots_action_scaling():
    spec = ObservationSpec()
    cmd = np.array([[0.0, -1.5], [0.35, 0.0], [0.7, 1.5], [0.1, 0.4]])
    np.testing.assert_allclose(action_to_command(command_to_action(cmd, spec), spec), cmd, atol=1e-12)


SMALL = EnvConfig(n_worlds=2, n_robots=2, obstacles=(1, 2), pedestrians=(0, 0), movers=(0, 0),
                  max_episode_steps=5, world_steps=50)


def test_a_standing_robot_is_truncated_at_the_time_limit_not_terminated():
    # goals start 1-3 m away and move at most 0.4 m/s: over 5 steps nobody arrives, nobody is lost
    env = FollowEnv(SMALL, seed=3)
    obs, _ = env.reset()
    assert env.observation_space["maps"].shape == (4, 1, 3, 40, 40)
    stop = command_to_action(np.zeros((4, 2)), env.spec)
    for k in range(5):
        obs, reward, terminated, truncated, infos = env.step(stop)
        assert not terminated.any()
        assert truncated.all() == (k == 4)
    assert infos["_final_obs"].all()
    assert (infos["episode_steps"] == 5).all()
    # the new episodes start with a new goal: the returned goal history differs from the final one
    assert not np.allclose(obs["goals"], infos["final_obs"]["goals"])
    assert env.observation_space.contains({k: v.astype(np.float32) for k, v in obs.items()})


def test_driving_into_things_collides_terminates_and_respawns_clear():
    env = FollowEnv(EnvConfig(n_worlds=2, n_robots=3, obstacles=(6, 8), pedestrians=(0, 0), movers=(0, 0),
                              max_episode_steps=400, world_steps=400), seed=5)
    env.reset()
    full = np.tile([1.0, 0.0], (6, 1))  # straight ahead at 0.7 m/s: the room walls stop every robot
    seen = 0
    for _ in range(200):
        _, reward, terminated, truncated, infos = env.step(full)
        hit = infos["collided"]
        assert (terminated[hit]).all() and not truncated[hit].any()
        assert (reward[hit] <= R.r_collision + R.w1 * 0.07 + 1e-6).all()
        seen += int(hit.sum())
        if hit.any():
            poses = env.world.robot_poses.reshape(-1, 3)
            d = env._static_clearance(poses[hit, :2], np.repeat(np.arange(2), 3)[hit])
            assert (d > 0.6).all()  # respawned clear of the walls
    assert seen > 0


def test_same_seed_same_rewards():
    def rollout():
        env = FollowEnv(SMALL, seed=11)
        env.reset()
        rng = np.random.default_rng(0)
        return np.concatenate([env.step(rng.uniform(-1, 1, (4, 2)))[1] for _ in range(20)])

    np.testing.assert_array_equal(rollout(), rollout())
