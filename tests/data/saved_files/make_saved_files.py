"""Writes the saved files that tests/test_saved_files.py loads: a model, a checkpoint and an expert buffer.

They were written once, by the package as it stood before its modules moved into subpackages (commit 40eea63),
and are committed as they came out, so that the test reads what a user's older run left on disk. Running this
again overwrites them with files of today's layout, which tests nothing about older ones: leave them be. The two
``model.zip`` are committed with ``git add -f`` (``*.zip`` is ignored).

    OMP_NUM_THREADS=1 python tests/data/saved_files/make_saved_files.py
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from sb3_gasil.checkpoints import save_checkpoint
from sb3_gasil.demos import record_expert_demos
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC, METHODS
from sb3_gasil.envs import FAST_DRAWER_ID

HERE = Path(__file__).resolve().parent
ENV_KWARGS = dict(obs_mode="pointcloud", n_points=64, n_train=3, n_heldout=1)
HYPER = dict(learning_starts=40, batch_size=16, disc_batch_size=16, buffer_size=400, expert_buffer_size=600,
             slot_capacity=200, disc_train_freq=(2, "episode"), prefill_replay_with_demos=True, bc_coef=10.0,
             progressive_schedule=dict(unit="env_steps", stable_steps=60, growth_steps=100),
             disc_kwargs=dict(width=8, pointnet_hidden=[8], mlp_hidden=[8], n_heads=2),
             policy_kwargs=dict(net_arch=[16], features_extractor_kwargs=dict(width=8, pointnet_hidden=[8],
                                                                              state_hidden=[8], n_heads=2)))


def main() -> None:
    th.set_num_threads(1)
    demos = record_expert_demos(gym.make(FAST_DRAWER_ID, **ENV_KWARGS), episodes_per_instance=1, seed=0)
    venv = DummyVecEnv([lambda: gym.make(FAST_DRAWER_ID, **ENV_KWARGS) for _ in range(2)])
    model = GAILSAC("PointCloudPolicy", venv, expert_demos=demos, seed=0, device="cpu", **METHODS["V"], **HYPER)
    model.learn(200)
    model.save(HERE / "model.zip")
    model.save_expert_buffer(HERE / "expert_buffer.pkl")
    save_checkpoint(model, HERE / "checkpoints")
    # What the loaded files must give back: the deterministic actions and D's rewards on a few demo steps.
    obs = {key: value[:4] for key, value in demos.trajectories[0].obs.items()}
    actions, _ = model.predict(obs, deterministic=True)
    with th.no_grad():
        rewards = model.adversary.reward(model.policy.obs_to_tensor(obs)[0], th.as_tensor(actions)).cpu().numpy()
    np.savez(HERE / "expected.npz", actions=actions, rewards=rewards, **{f"obs.{k}": v for k, v in obs.items()})
    (HERE / "expected.json").write_text(json.dumps({
        "num_timesteps": model.num_timesteps, "expert_buffer_len": len(model.expert_buffer),
        "env_id": FAST_DRAWER_ID, "env_kwargs": ENV_KWARGS}, indent=1) + "\n")


if __name__ == "__main__":
    main()
