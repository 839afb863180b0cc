"""Env steps per second of GAILSAC against plain SB3 SAC, side by side in one run.

Same env, same features extractor and network sizes, same gradient steps and
batch size; GAILSAC adds the discriminator updates and the reward relabelling.
The two models learn by turns, a piece of the budget each per round (``ROUNDS`` rounds), so
that a change in the machine's load falls on both sides alike; the ratio is the one of the
two sides' total env steps/s, and each round's own ratio is kept to show the spread.
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

import sb3_gasil  # noqa: F401
from sb3_gasil import GAILSAC
from sb3_gasil.data.demos import record_expert_demos
from sb3_gasil.experiments.zoo import ExperimentConfig

ZOO = Path(__file__).resolve().parent.parent / "zoo_configs"
#: Env, policy and network sizes come from the zoo configs that training uses.
PROFILES = {"state": ZOO / "fastdrawer.yml", "pointcloud_quick": ZOO / "fastdrawer_pointcloud.yml"}


def _profile(name: str) -> dict:
    config = ExperimentConfig.from_yaml(PROFILES[name])
    return dict(env_kwargs=config.env_kwargs, policy=config.policy,
                policy_kwargs=config.hyperparams.get("policy_kwargs", {}),
                disc_kwargs=config.hyperparams.get("disc_kwargs", {}))


ROUNDS = 4


def _rates(models: dict, piece: int, rounds: int = ROUNDS) -> dict[str, list[float]]:
    """Seconds per round of each model's ``learn(piece)``, the models by turns in each round."""
    for model in models.values():
        model.learn(model.learning_starts + 8)  # warm-up: buffers filled, first updates done
    seconds: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, model in models.items():
            t0 = time.perf_counter()
            model.learn(piece, reset_num_timesteps=False)
            seconds[name].append(time.perf_counter() - t0)
    return seconds


#: SB3 arguments of each training cadence. "official": the authors' 4 SAC updates per 64 env steps
#: (8 envs x train_freq 8) and a D phase per >= 8 finished episodes; "dense": the earlier profiles'
#: 2 updates per vec step of 4 envs and a D phase every iteration.
CADENCES = {
    "official": dict(n_envs=8, sac=dict(train_freq=8, gradient_steps=4), gail=dict(disc_train_freq=(8, "episode"))),
    "dense": dict(n_envs=4, sac=dict(train_freq=1, gradient_steps=2), gail=dict(disc_train_freq=1)),
}


def measure(profile: str, steps: int, batch_size: int = 128, cadence: str = "official", disc_off: bool = False) -> dict:
    """GAILSAC against SB3's SAC on the same env, nets, batch and cadence, one after the other in this process.

    :param disc_off: ``n_disc_updates=0`` and the env's reward (``env_reward_coef=1``): what GAILSAC's
        machinery costs without D's updates (the relabelling forward pass still runs)
    """
    p = _profile(profile)
    c = CADENCES[cadence]
    demos = record_expert_demos(gym.make("GASIL-FastDrawer-v0", **p["env_kwargs"]), 1, seed=0)
    common = dict(learning_starts=500, batch_size=batch_size, buffer_size=50_000, policy_kwargs=p["policy_kwargs"],
                  seed=0, gamma=0.95, tau=0.005, **c["sac"])
    gail_args = dict(c["gail"], n_disc_updates=0, env_reward_coef=1.0) if disc_off else dict(c["gail"])

    def venv():
        return make_vec_env("GASIL-FastDrawer-v0", n_envs=c["n_envs"], env_kwargs=p["env_kwargs"], seed=0)

    sac = SAC(p["policy"], venv(), **common)
    gail = GAILSAC(p["policy"], venv(), expert_demos=demos, disc_batch_size=batch_size, disc_kwargs=p["disc_kwargs"],
                   **gail_args, **common)
    piece = max(1, steps // ROUNDS)
    seconds = _rates({"sac": sac, "gailsac": gail}, piece)
    timed = piece * ROUNDS
    sac_rate, gail_rate = timed / sum(seconds["sac"]), timed / sum(seconds["gailsac"])
    return {
        "profile": profile, "cadence": cadence, "disc_off": disc_off, "n_envs": c["n_envs"], "batch_size": batch_size,
        **c["sac"], "n_disc_updates": gail.n_disc_updates, "steps": timed, "sac_steps_per_s": sac_rate,
        "gailsac_steps_per_s": gail_rate, "gailsac_over_sac": gail_rate / sac_rate,
        "round_ratios": [a / b for a, b in zip(seconds["sac"], seconds["gailsac"])],
    }


def run(quick: bool = False) -> dict:
    steps = 256 if quick else 12_800
    out = {}
    for name in PROFILES:
        n = steps if name == "state" else steps // (8 if quick else 8)
        for cadence in CADENCES:
            out[f"{name}_{cadence}"] = measure(name, n if cadence == "official" else n // 2, cadence=cadence)
    out["state_official_disc_off"] = measure("state", steps, cadence="official", disc_off=True)
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
