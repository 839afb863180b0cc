"""Bytes per stored transition: the compact replay buffer against SB3's DictReplayBuffer in float32.

Both buffers take the same transitions of GASIL-FastDrawer-v0 (1200 points,
K = 2, 4 envs); SB3's buffer is given the float32 version of the observation
space. Two episode-length regimes: random actions (100-step time-outs) and the
scripted expert (about 20-step successes, the worst case for the kept terminal
observations).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_gasil  # noqa: F401
from sb3_gasil.buffers.replay import GAILCompactDictReplayBuffer
from sb3_gasil.buffers.storage import XYZ_MAX_ERROR_M
from sb3_gasil.envs import FastDrawerEnv

N_ENVS = 4


def _sb3_bytes(buf: DictReplayBuffer) -> int:
    arrays = sum(v.nbytes for v in buf.observations.values()) + sum(v.nbytes for v in buf.next_observations.values())
    return int(arrays + buf.actions.nbytes + buf.rewards.nbytes + buf.dones.nbytes + buf.timeouts.nbytes)


def measure(policy: str, steps: int, n_points: int = 1200) -> dict:
    from gymnasium.wrappers import TimeLimit

    envs = [TimeLimit(FastDrawerEnv(n_points=n_points), 100) for _ in range(N_ENVS)]
    venv = DummyVecEnv([lambda e=e: e for e in envs])
    venv.seed(0)
    space = venv.observation_space
    float_space = spaces.Dict({k: spaces.Box(-np.inf, np.inf, s.shape, np.float32) for k, s in space.spaces.items()})
    size = (steps + 1) * N_ENVS
    ours = GAILCompactDictReplayBuffer(size, space, venv.action_space, device="cpu", n_envs=N_ENVS)
    ref = DictReplayBuffer(size, float_space, venv.action_space, device="cpu", n_envs=N_ENVS)
    experts = [e.unwrapped.make_expert() for e in envs]
    rng = np.random.default_rng(0)
    obs = venv.reset()
    max_err = 0.0
    episodes = 0
    for _ in range(steps):
        if policy == "expert":
            actions = np.stack([ex.act() for ex in experts])
        else:
            actions = rng.uniform(-1, 1, (N_ENVS, 4)).astype(np.float32)
        nxt, rewards, dones, infos = venv.step(actions)
        real_next = {k: v.copy() for k, v in nxt.items()}
        for i, d in enumerate(dones):
            if d:
                episodes += 1
                for k in real_next:
                    real_next[k][i] = infos[i]["terminal_observation"][k]
                if policy == "expert":
                    experts[i].reset()
        for b in (ours, ref):
            b.add(obs, real_next, actions, rewards, dones, infos)
        obs = nxt
    ours.reward_fn = lambda o, a, r: r
    batch = ours.sample(512)
    idx = np.random.randint(0, ours.pos, 512)
    np.random.seed(1)
    a = ours._get_samples(idx)
    np.random.seed(1)
    b = ref._get_samples(idx)
    max_err = float((a.next_observations["xyz"] - b.next_observations["xyz"]).abs().max())
    exact = all(bool((a.observations[k].float() == b.observations[k].float()).all()) for k in ("rgb", "mask", "state"))
    assert batch.rewards.shape == (512, 1)
    n = ours.size() * N_ENVS
    per_ours, per_ref = ours.nbytes / n, _sb3_bytes(ref) / n
    return {
        "policy": policy, "transitions": n, "episodes_ended": episodes,
        "bytes_per_transition_compact": per_ours, "bytes_per_transition_sb3_float32": per_ref,
        "ratio": per_ours / per_ref, "target_ratio": 0.15,
        "xyz_max_error_m": max_err, "xyz_error_bound_m": XYZ_MAX_ERROR_M, "rgb_mask_state_exact": exact,
    }


def run(quick: bool = False) -> dict:
    steps = 200 if quick else 1000
    return {"random_policy": measure("random", steps), "expert_policy": measure("expert", steps)}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
