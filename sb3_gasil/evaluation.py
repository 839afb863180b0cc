"""Success rates per instance and split, for trained policies and baselines."""

from __future__ import annotations

from typing import Any, Callable, Optional, Sequence

import gymnasium as gym
import numpy as np

from sb3_gasil.rollout import run_episode


def evaluate_success(
    policy: Callable[[Any], np.ndarray],
    env: gym.Env,
    instance_ids: Sequence[int],
    episodes_per_instance: int = 5,
    seed: int = 10_000,
) -> dict[int, float]:
    """Run ``policy(obs) -> action`` on each instance and return the per-instance success rate.

    An episode counts as a success if it terminated with ``info["success"]``.

    :param policy: maps one observation to one action
    :param env: a single (not vectorised) env of a category, with a time limit
    :param instance_ids: the instances to run
    :param episodes_per_instance: episodes per instance
    :param seed: episode ``k`` is reset with ``seed + k``
    """
    rates: dict[int, float] = {}
    k = 0
    for iid in instance_ids:
        wins = 0
        for _ in range(episodes_per_instance):
            wins += int(run_episode(env, policy, instance_id=int(iid), seed=seed + k).success)
            k += 1
        rates[int(iid)] = wins / episodes_per_instance
    return rates


def model_policy(model: Any, deterministic: bool = True) -> Callable[[Any], np.ndarray]:
    """Wrap an SB3 model's ``predict`` as a one-observation policy."""

    def act(obs: Any) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=deterministic)
        return action

    return act


def random_policy(action_space: gym.spaces.Box, seed: Optional[int] = None) -> Callable[[Any], np.ndarray]:
    """Uniform random actions, seeded."""
    rng = np.random.default_rng(seed)

    def act(obs: Any) -> np.ndarray:
        return rng.uniform(action_space.low, action_space.high).astype(np.float32)

    return act
