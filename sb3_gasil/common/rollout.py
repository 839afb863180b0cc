"""One episode of a single env: reset (on an instance, with a seed), step until done.

Demo recording, success evaluation and the task benchmark all run episodes through
:func:`run_episode`, so a success means the same everywhere: the last step
terminated with ``info["success"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import gymnasium as gym
import numpy as np


@dataclass
class Episode:
    """What :func:`run_episode` saw: the instance and seed, the steps taken, the last step's flags and info,
    and (with ``keep=True``) every observation (the reset one first), action, and per-step flag."""

    instance_id: Optional[int]
    seed: Optional[int]
    length: int = 0
    last_terminated: bool = False
    last_truncated: bool = False
    info: dict[str, Any] = field(default_factory=dict)
    observations: list[Any] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)
    successes: list[bool] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.last_terminated and self.info.get("success", False))


def run_episode(env: gym.Env, act: Callable[[Any], np.ndarray], instance_id: Optional[int] = None,
                seed: Optional[int] = None, on_reset: Optional[Callable[[], None]] = None, keep: bool = False) -> Episode:
    """Reset ``env`` (on ``instance_id`` if given, else the env draws) and step it with ``act(obs)`` until done.

    :param on_reset: called after the reset, before the first action (a scripted expert's ``reset``)
    :param keep: keep the observations, actions and per-step flags (for demonstrations)
    """
    obs, info = env.reset(seed=seed, options=None if instance_id is None else {"instance_id": int(instance_id)})
    if on_reset is not None:
        on_reset()
    reported = info.get("instance_id", instance_id)
    episode = Episode(instance_id=None if reported is None else int(reported), seed=seed)
    if keep:
        episode.observations.append(obs)
    while True:
        action = act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        episode.length += 1
        if keep:
            episode.observations.append(obs)
            episode.actions.append(np.asarray(action, np.float32))
            episode.terminated.append(bool(terminated))
            episode.truncated.append(bool(truncated))
            episode.successes.append(bool(info.get("success", False)))
        if terminated or truncated:
            episode.info, episode.last_terminated, episode.last_truncated = info, bool(terminated), bool(truncated)
            return episode


def expert_actor(expert: Any) -> Callable[[Any], np.ndarray]:
    """A scripted expert (its ``act()`` reads the env it was made for) as an ``act(obs)`` policy."""
    return lambda obs: expert.act()
