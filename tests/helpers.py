"""A tiny deterministic category env for testing episode bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class CountdownEnv(gym.Env):
    """Instance ``i`` succeeds (terminates) after ``success_after[i]`` steps; others time out.

    Observation: ``[steps taken, instance id, unique episode counter]``.
    The action is ignored. ``max_steps`` is enforced inside (truncation).
    """

    def __init__(self, instance_ids=(0, 1), success_after=None, max_steps=4, seed_offset=0):
        self.observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.action_space = spaces.Box(-1, 1, (1,), np.float32)
        self.ids = list(instance_ids)
        self.success_after = dict(success_after if success_after is not None else {0: 2})
        self.max_steps = max_steps
        self.episode = seed_offset * 1000
        self.next_instance = 0

    def instance_ids(self, split):
        return self.ids

    def _obs(self):
        return np.array([self.t, self.iid, self.episode], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.iid = self.ids[self.next_instance % len(self.ids)]
        if options and "instance_id" in options:
            self.iid = options["instance_id"]
        self.next_instance += 1
        self.episode += 1
        self.t = 0
        return self._obs(), {"instance_id": self.iid, "success": False}

    def step(self, action):
        self.t += 1
        success = self.success_after.get(self.iid) == self.t
        truncated = not success and self.t >= self.max_steps
        return self._obs(), float(success), success, truncated, {"instance_id": self.iid, "success": success}
