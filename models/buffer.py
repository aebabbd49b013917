"""One replay buffer for all robots (the paper's D_env), in numpy, with the 0/1 map stacks bit-packed.

A map stack of 3 x 40 x 40 cells is 4800 float32s; packed it is 600 bytes, so a million transitions fit in
about 1.3 GB. Each transition also carries `demo` (1 when the action came from the classical planner), which
the behaviour-cloning term of the actor loss uses (`models.td3`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


class ReplayBuffer:
    def __init__(self, capacity: int, map_shape: tuple[int, ...], goal_shape: tuple[int, ...], seed: int = 0):
        self.capacity = capacity
        self.map_shape = tuple(map_shape)
        n_bits = int(np.prod(map_shape))
        self.n_bytes = (n_bits + 7) // 8
        self.maps = np.zeros((capacity, self.n_bytes), np.uint8)
        self.next_maps = np.zeros((capacity, self.n_bytes), np.uint8)
        self.goals = np.zeros((capacity, *goal_shape), np.float32)
        self.next_goals = np.zeros((capacity, *goal_shape), np.float32)
        self.velocity = np.zeros((capacity, 2), np.float32)
        self.next_velocity = np.zeros((capacity, 2), np.float32)
        self.actions = np.zeros((capacity, 2), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.demo = np.zeros(capacity, np.float32)
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def _pack(self, maps: np.ndarray) -> np.ndarray:
        return np.packbits(maps.reshape(len(maps), -1) > 0.5, axis=1)

    def _unpack(self, packed: np.ndarray) -> np.ndarray:
        bits = np.unpackbits(packed, axis=1, count=int(np.prod(self.map_shape)))
        return bits.reshape(len(packed), *self.map_shape).astype(np.float32)

    def add(self, obs: dict, actions: np.ndarray, rewards: np.ndarray, next_obs: dict, terminated: np.ndarray,
            demo: bool = False) -> None:
        """A batch of n transitions (one per robot); next_obs must be the *final* observation where an episode
        ended (not the next episode's first)."""
        n = len(actions)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.maps[idx] = self._pack(obs["maps"])
        self.next_maps[idx] = self._pack(next_obs["maps"])
        self.goals[idx], self.next_goals[idx] = obs["goals"], next_obs["goals"]
        self.velocity[idx], self.next_velocity[idx] = obs["velocity"], next_obs["velocity"]
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.terminated[idx] = terminated
        self.demo[idx] = float(demo)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample(self, batch_size: int) -> dict[str, np.ndarray]:
        i = self.rng.integers(0, self.size, batch_size)
        return {"maps": self._unpack(self.maps[i]), "goals": self.goals[i], "velocity": self.velocity[i],
                "next_maps": self._unpack(self.next_maps[i]), "next_goals": self.next_goals[i],
                "next_velocity": self.next_velocity[i], "actions": self.actions[i],
                "rewards": self.rewards[i],
                "terminated": self.terminated[i], "demo": self.demo[i]}

    FIELDS = ("maps", "next_maps", "goals", "next_goals", "velocity", "next_velocity", "actions", "rewards",
              "terminated", "demo")

    def save(self, path: Path) -> None:
        n = self.size
        np.savez(path, pos=self.pos, size=n, rng=np.array([json.dumps(self.rng.bit_generator.state)]),
                 **{f: getattr(self, f)[:n] for f in self.FIELDS})

    def load(self, path: Path) -> None:
        with np.load(path) as data:
            n = int(data["size"])
            for f in self.FIELDS:
                getattr(self, f)[:n] = data[f]
            self.size, self.pos = n, int(data["pos"])
            self.rng.bit_generator.state = json.loads(str(data["rng"][0]))
