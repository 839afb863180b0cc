"""Env steps per second of GASIL-FastDrawer-v0 in one process (target: >= 3000 with 1200 points)."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

import sb3_gasil  # noqa: F401


def measure(n_points: int = 1200, obs_mode: str = "pointcloud", steps: int = 20_000, seed: int = 0) -> float:
    env = gym.make("GASIL-FastDrawer-v0", obs_mode=obs_mode, n_points=n_points)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 4)).astype(np.float32)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def run(quick: bool = False) -> dict:
    steps = 5_000 if quick else 20_000
    return {
        "pointcloud_1200_steps_per_s": measure(1200, "pointcloud", steps),
        "pointcloud_128_steps_per_s": measure(128, "pointcloud", steps),
        "state_steps_per_s": measure(1200, "state", steps),
        "target_pointcloud_1200": 3000,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
