"""ManiSkillVecEnv on a fake batched env: un-batching, per-env infos and partial auto-reset (no GPU needed)."""

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from sb3_gasil.envs.maniskill.vec_env import ManiSkillVecEnv


class FakeBatchedEnv(gym.Env):
    """``num_envs`` scenes; scene i succeeds after ``2 + i`` steps if i is even, times out at 4 steps otherwise.

    Observation: dict with ``state`` = [scene, step, episode count of the scene] and ``xyz`` points.
    """

    def __init__(self, num_envs=3):
        self.num_envs = num_envs
        self.single_observation_space = spaces.Dict({
            "state": spaces.Box(-np.inf, np.inf, (3,), np.float32),
            "xyz": spaces.Box(-np.inf, np.inf, (5, 3), np.float32),
        })
        self.single_action_space = spaces.Box(-1, 1, (2,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.t = torch.zeros(num_envs)
        self.episodes = torch.zeros(num_envs)
        self.reset_calls = []

    def _obs(self):
        state = torch.stack([torch.arange(self.num_envs).float(), self.t, self.episodes], dim=1)
        return {"state": state, "xyz": state[:, None, :].expand(-1, 5, -1).clone()}

    def _info(self):
        return {"instance_id": torch.arange(self.num_envs) * 10, "success": self._success(), "elapsed_steps": self.t.clone(),
                "reconfigure": False}

    def _success(self):
        i = torch.arange(self.num_envs)
        return (i % 2 == 0) & (self.t == 2 + i)

    def unwrapped_reset(self, idx):
        self.t[idx] = 0
        self.episodes[idx] += 1

    def reset(self, *, seed=None, options=None):
        idx = torch.arange(self.num_envs) if not options or "env_idx" not in options else options["env_idx"]
        self.reset_calls.append(idx.tolist())
        self.unwrapped_reset(idx)
        return self._obs(), self._info()

    def step(self, action):
        assert action.shape == (self.num_envs, 2)
        self.t += 1
        success = self._success()
        truncated = ~success & (self.t >= 4)
        return self._obs(), success.float(), success, truncated, self._info()


def test_batched_steps_reach_sb3_per_env_with_partial_auto_reset():
    fake = FakeBatchedEnv(3)
    venv = ManiSkillVecEnv(fake)
    assert venv.num_envs == 3 and venv.observation_space == fake.single_observation_space
    obs = venv.reset()
    assert obs["state"].shape == (3, 3) and isinstance(obs["xyz"], np.ndarray)
    assert [i["instance_id"] for i in venv.reset_infos] == [0, 10, 20]
    done_at = {}
    for step in range(1, 9):
        obs, rewards, dones, infos = venv.step(np.zeros((3, 2), np.float32))
        for i in np.flatnonzero(dones):
            done_at.setdefault(int(i), []).append(step)
            info = infos[i]
            term_obs = info["terminal_observation"]
            assert term_obs["state"][1] in (2 + i, 4), "the last observation before the reset"
            assert info["TimeLimit.truncated"] == (i == 1)
            assert info["episode"]["l"] == term_obs["state"][1] and info["is_success"] == (i != 1)
            assert info["episode"]["r"] == float(i != 1)
            assert obs["state"][i][1] == 0, "the returned observation is the reset one"
        for i in np.flatnonzero(~dones):
            assert "terminal_observation" not in infos[i] and obs["state"][i][1] > 0
        assert [inf["instance_id"] for inf in infos] == [0, 10, 20]
    # scene 0 ends every 2 steps, scene 1 times out every 4, scene 2 every 4 steps
    assert done_at == {0: [2, 4, 6, 8], 1: [4, 8], 2: [4, 8]}
    assert fake.reset_calls[1:] == [[0], [0, 1, 2], [0], [0, 1, 2]], "only the finished scenes are reset"
