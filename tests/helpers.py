"""Test helpers: a tiny deterministic category env for episode bookkeeping, small spaces and point clouds."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_gasil.common.spaces import PointCloudLayout

ROOT = Path(__file__).resolve().parent.parent
#: the configs a user gets (zoo_configs/) and the studies' overlays of them (benchmarks/studies/configs/)
CONFIG_DIRS = (ROOT / "zoo_configs", ROOT / "benchmarks" / "studies" / "configs")
SHIPPED_CONFIGS = sorted((p for d in CONFIG_DIRS for p in d.glob("*.yml")), key=lambda p: p.name)


def config_path(name: str) -> Path:
    """A shipped config or study overlay by its file name."""
    for folder in CONFIG_DIRS:
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f"{name}: in none of {[str(d) for d in CONFIG_DIRS]}")


OBS = spaces.Box(-np.inf, np.inf, (2,), np.float32)
ACT = spaces.Box(-1, 1, (1,), np.float32)
LAYOUT = PointCloudLayout(50, 2, 5)


def cloud_obs(rng, n, scale=2.0):
    return {
        "xyz": rng.uniform(-scale, scale, (n, 50, 3)).astype(np.float32),
        "rgb": rng.integers(0, 256, (n, 50, 3)).astype(np.uint8),
        "mask": rng.integers(0, 2, (n, 50, 2)).astype(np.uint8),
        "state": rng.normal(size=(n, 5)).astype(np.float32),
    }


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


def assert_expert_solves(task: str, env: gym.Env, cases: tuple[int, int], after_each=None) -> None:
    """The task's scripted expert ends a train and a held-out instance (``cases``) by success, on that instance."""
    from sb3_gasil.common.rollout import expert_actor, run_episode

    base = env.unwrapped
    expert = base.make_expert()
    train_id, heldout_id = cases
    assert train_id in base.instance_ids("train") and heldout_id in base.instance_ids("heldout")
    for iid in (train_id, heldout_id):
        episode = run_episode(env, expert_actor(expert), instance_id=iid, seed=iid, on_reset=expert.reset)
        info = episode.info
        assert info["success"] and episode.last_terminated and not episode.last_truncated, (
            f"{task} instance {iid}: expert failed in {episode.length} steps")
        assert info["instance_id"] == iid
        if after_each is not None:
            after_each(expert)
