"""One episode of a single env: reset (on an instance, with a seed), step until done.

Every place that runs whole episodes (demo recording, success evaluation, the
task benchmarks) goes through :func:`run_episode`, so "an episode", "its
instance" and "a success" mean the same everywhere: a success is an episode
whose last step terminated with ``info["success"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import gymnasium as gym
import numpy as np


@dataclass
class Episode:
    """What :func:`run_episode` saw.

    :param instance_id: the instance the env reset on (``info["instance_id"]`` when the env reports it)
    :param seed: the reset seed
    :param observations: every observation, the reset one first (empty when not kept)
    :param actions: every action (empty when not kept)
    :param terminated: per step (empty when not kept)
    :param truncated: per step (empty when not kept)
    :param successes: ``info["success"]`` per step (empty when not kept)
    :param length: steps taken
    :param info: the last step's info
    :param last_terminated: whether the last step terminated
    :param last_truncated: whether the last step truncated
    """

    instance_id: Optional[int]
    seed: Optional[int]
    observations: list[Any] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)
    successes: list[bool] = field(default_factory=list)
    length: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    last_terminated: bool = False
    last_truncated: bool = False

    @property
    def success(self) -> bool:
        """Whether the episode ended by success: its last step terminated with ``info["success"]``."""
        return bool(self.last_terminated and self.info.get("success", False))


def run_episode(
    env: gym.Env,
    act: Callable[[Any], np.ndarray],
    instance_id: Optional[int] = None,
    seed: Optional[int] = None,
    on_reset: Optional[Callable[[], None]] = None,
    keep: bool = False,
) -> Episode:
    """Reset ``env`` and step it with ``act(obs) -> action`` until it terminates or truncates.

    :param env: a single (not vectorised) env with a time limit
    :param act: maps one observation to one action
    :param instance_id: reset on this instance (``options={"instance_id": ...}``); ``None`` lets the env draw
    :param seed: the reset seed
    :param on_reset: called after the reset, before the first action (a scripted expert's ``reset``)
    :param keep: keep the observations, actions and per-step flags (for demonstrations)
    """
    options = None if instance_id is None else {"instance_id": int(instance_id)}
    obs, info = env.reset(seed=seed, options=options)
    if on_reset is not None:
        on_reset()
    reported = info.get("instance_id", instance_id) if isinstance(info, dict) else instance_id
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
            episode.info = info
            episode.last_terminated, episode.last_truncated = bool(terminated), bool(truncated)
            return episode


def expert_actor(expert: Any) -> Callable[[Any], np.ndarray]:
    """A scripted expert (``act()`` reads the env it was made for) as an ``act(obs)`` policy."""
    return lambda obs: expert.act()
