"""Env steps per second of GAILSAC against plain SB3 SAC, side by side in one run.

Same env, same features extractor and network sizes, same gradient steps and
batch size; GAILSAC adds the discriminator updates and the reward relabelling.
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

import sb3_gasil  # noqa: F401
from sb3_gasil import GAILSAC
from sb3_gasil.demos import record_expert_demos
from sb3_gasil.zoo import ExperimentConfig

ZOO = Path(__file__).resolve().parent.parent / "zoo_configs"
#: Env, policy and network sizes come from the zoo configs that training uses.
PROFILES = {"state": ZOO / "fastdrawer.yml", "pointcloud_quick": ZOO / "fastdrawer_pointcloud.yml"}


def _profile(name: str) -> dict:
    config = ExperimentConfig.from_yaml(PROFILES[name])
    return dict(env_kwargs=config.env_kwargs, policy=config.policy,
                policy_kwargs=config.hyperparams.get("policy_kwargs", {}),
                disc_kwargs=config.hyperparams.get("disc_kwargs", {}))


def _rate(model, steps: int) -> float:
    model.learn(model.learning_starts + 8)  # warm-up: buffers filled, first updates done
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def measure(profile: str, steps: int, batch_size: int = 128, gradient_steps: int = 2, n_envs: int = 4) -> dict:
    p = _profile(profile)
    demos = record_expert_demos(gym.make("GASIL-FastDrawer-v0", **p["env_kwargs"]), 1, seed=0)
    common = dict(learning_starts=500, batch_size=batch_size, gradient_steps=gradient_steps, buffer_size=50_000,
                  policy_kwargs=p["policy_kwargs"], seed=0, gamma=0.95, tau=0.005)

    def venv():
        return make_vec_env("GASIL-FastDrawer-v0", n_envs=n_envs, env_kwargs=p["env_kwargs"], seed=0)

    sac = SAC(p["policy"], venv(), **common)
    gail = GAILSAC(p["policy"], venv(), expert_demos=demos, disc_batch_size=batch_size, disc_kwargs=p["disc_kwargs"], **common)
    sac_rate, gail_rate = _rate(sac, steps), _rate(gail, steps)
    return {
        "profile": profile, "n_envs": n_envs, "batch_size": batch_size, "gradient_steps": gradient_steps,
        "n_disc_updates": gail.n_disc_updates, "sac_steps_per_s": sac_rate, "gailsac_steps_per_s": gail_rate,
        "gailsac_over_sac": gail_rate / sac_rate,
    }


def run(quick: bool = False) -> dict:
    steps = 400 if quick else 4000
    return {name: measure(name, steps if name == "state" else steps // 4) for name in PROFILES}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
