"""Success rates per instance and split, for trained policies and baselines."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

import gymnasium as gym
import numpy as np

from sb3_gasil.common.rollout import run_episode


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


@dataclass
class ExpertGapEpisode:
    """One episode with the policy's and the scripted expert's action at each state visited.

    ``drive`` says whose actions were taken (``"policy"``: the policy's states; ``"expert"``: the expert's);
    ``phases[t]`` is the expert's phase at step ``t``; ``success`` is the driver's; ``probes[t]`` is what the
    ``probe`` of :func:`expert_gap` read before step ``t`` (``None`` without one).
    """

    instance_id: int
    seed: int
    success: bool
    drive: str
    policy_actions: np.ndarray
    expert_actions: np.ndarray
    phases: list[str]
    probes: Optional[np.ndarray] = None

    @property
    def squared_error(self) -> np.ndarray:
        """Per step and action dimension: (policy - expert)^2, the policy's actions clipped to the expert's box."""
        return (np.clip(self.policy_actions, -1.0, 1.0) - self.expert_actions) ** 2


def expert_gap(
    policy: Callable[[Any], np.ndarray],
    env: gym.Env,
    instance_ids: Sequence[int],
    episodes_per_instance: int = 1,
    seed: int = 10_000,
    drive: str = "policy",
    probe: Optional[Callable[[], Any]] = None,
) -> list[ExpertGapEpisode]:
    """Episodes where both ``policy`` and the env's scripted expert say, at every state, what they would do.

    With ``drive="policy"`` the states are the policy's own: a policy that matches the demos' actions on
    the demos' states (a low validation loss) but drifts off them shows it here, where its error grows
    along the episode. The expert's phase machine follows whatever states it is shown (each phase ends on
    what the expert reads from the env, or after its step limit), as it would have had it driven there.

    :param policy: maps one observation to one action
    :param env: a single env of a project category whose ``unwrapped`` offers ``make_expert()``
    :param instance_ids: the instances to run
    :param episodes_per_instance: episodes per instance
    :param seed: episode ``k`` is reset with ``seed + k`` (as :func:`evaluate_success`)
    :param drive: ``"policy"`` (the policy's actions are taken) or ``"expert"`` (the expert's are, and the
        policy is only asked: its error on the expert's own states, phase by phase, the same states a
        validation loss on fresh demos measures); ``success`` is then the expert's
    :param probe: called before each step (after the reset for the first), its values kept as the episode's
        ``probes``: privileged quantities to read alongside, such as the hand's distance to a handle
    """
    if drive not in ("policy", "expert"):
        raise ValueError(f"drive must be 'policy' or 'expert', got {drive!r}")
    base = env.unwrapped
    if not callable(getattr(base, "make_expert", None)):
        raise TypeError(f"{type(base).__name__} has no scripted expert (no make_expert()): the expert gap needs one")
    if episodes_per_instance < 1:
        raise ValueError(f"episodes_per_instance must be >= 1, got {episodes_per_instance}")
    expert = base.make_expert()  # type: ignore[attr-defined]
    episodes: list[ExpertGapEpisode] = []
    k = 0
    for iid in instance_ids:
        for _ in range(episodes_per_instance):
            episodes.append(_gap_episode(policy, env, expert, int(iid), seed + k, drive, probe))
            k += 1
    return episodes


def _gap_episode(policy: Callable[[Any], np.ndarray], env: gym.Env, expert: Any, instance_id: int, seed: int,
                 drive: str, probe: Optional[Callable[[], Any]]) -> ExpertGapEpisode:
    """One episode of :func:`expert_gap`."""
    from_policy: list[np.ndarray] = []
    from_expert: list[np.ndarray] = []
    phases: list[str] = []
    probes: list[Any] = []

    def act(obs: Any) -> np.ndarray:
        if probe is not None:
            probes.append(np.asarray(probe()))
        from_expert.append(np.asarray(expert.act(), np.float32))
        phases.append(str(expert.phase))
        from_policy.append(np.asarray(policy(obs), np.float32))
        return from_policy[-1] if drive == "policy" else from_expert[-1]

    ep = run_episode(env, act, instance_id=instance_id, seed=seed, on_reset=expert.reset)
    return ExpertGapEpisode(instance_id=instance_id, seed=seed, success=ep.success, drive=drive,
                            policy_actions=np.stack(from_policy), expert_actions=np.stack(from_expert), phases=phases,
                            probes=np.stack(probes) if probes else None)
