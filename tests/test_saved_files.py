"""Files saved by an older layout of the package still load: a model, an expert buffer and a checkpoint.

``tests/data/saved_files`` was written by ``make_saved_files.py`` before the modules moved into subpackages; the
pickles inside name the classes by their old module paths.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC
from sb3_gasil.experiments.checkpoints import load_checkpoint, read_manifest

SAVED = Path(__file__).resolve().parent / "data" / "saved_files"
EXPECTED = json.loads((SAVED / "expected.json").read_text())


def _venv() -> DummyVecEnv:
    return DummyVecEnv([lambda: gym.make(EXPECTED["env_id"], **EXPECTED["env_kwargs"]) for _ in range(2)])


def _expected() -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    data = np.load(SAVED / "expected.npz")
    obs = {key[len("obs."):]: data[key] for key in data.files if key.startswith("obs.")}
    return obs, data["actions"], data["rewards"]


def _same_behaviour(model: GAILSAC) -> None:
    obs, actions, rewards = _expected()
    got, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(got, actions, rtol=1e-5, atol=1e-6)
    with th.no_grad():
        got_rewards = model.adversary.reward(model.policy.obs_to_tensor(obs)[0], th.as_tensor(actions)).cpu().numpy()
    np.testing.assert_allclose(got_rewards, rewards, rtol=1e-5, atol=1e-6)


def test_an_older_model_loads_and_acts_as_it_did():
    model = GAILSAC.load(SAVED / "model.zip", env=_venv(), device="cpu")
    assert model.num_timesteps == EXPECTED["num_timesteps"]
    _same_behaviour(model)


def test_an_older_expert_buffer_loads_into_a_model():
    model = GAILSAC.load(SAVED / "model.zip", env=_venv(), device="cpu")
    model.load_expert_buffer(SAVED / "expert_buffer.pkl")
    assert len(model.expert_buffer) == EXPECTED["expert_buffer_len"]
    assert model.expert_buffer.sample(8).actions.shape == (8, model.action_space.shape[0])


def test_an_older_checkpoint_resumes():
    checkpoint = next((SAVED / "checkpoints").iterdir())
    assert read_manifest(checkpoint)["num_timesteps"] == EXPECTED["num_timesteps"]
    model = load_checkpoint(SAVED / "checkpoints", device="cpu")
    assert isinstance(model, GAILSAC) and len(model.expert_buffer) >= EXPECTED["expert_buffer_len"]
    _same_behaviour(model)
    model.learn(40, reset_num_timesteps=False)
    assert model.num_timesteps == EXPECTED["num_timesteps"] + 40
