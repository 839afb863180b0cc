"""SAC's replay buffers: rewards from the current discriminator, or a share of demonstrations in every batch.

- :class:`GAILReplayBuffer` / :class:`GAILDictReplayBuffer`: SB3's replay buffers
  (same constructor, same samples) whose ``sample`` replaces the stored env reward
  by ``-log D(s, a) + env_reward_coef * r_env`` from the discriminator *at sampling
  time*, so every SAC update sees the current D.
- :class:`GAILCompactDictReplayBuffer`: the same for point clouds, kept compact.
- :class:`DemoMixReplayBuffer` / :class:`DemoMixDictReplayBuffer`: SACfD's, ``demo_ratio`` of every batch from the demos.

GAIL's (s, a) buffers live in :mod:`sb3_gasil.buffers.expert`, their ring in :mod:`sb3_gasil.buffers.storage`;
both are still importable from here (as pickles written before they moved name them).
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_gasil.buffers.expert import ExpertBuffer, GeneratedBuffer, InstanceBalancedExpertBuffer  # noqa: F401
from sb3_gasil.buffers.storage import PointCloudCodec
from sb3_gasil.common.guards import NonFiniteError
from sb3_gasil.common.obs import obs_nbytes
from sb3_gasil.common.type_aliases import NpObs, TensorObs

RewardFn = Callable[[TensorObs, th.Tensor, th.Tensor], th.Tensor]


# --- SAC replay with relabelled rewards -------------------------------------------------
class _RelabelMixin:
    """Replaces sampled rewards with ``reward_fn(obs, actions, env_rewards)``.

    ``reward_fn`` is attached by the algorithm and never pickled: a buffer saved
    with ``save_replay_buffer`` holds only transitions and env rewards.
    """

    reward_fn: Optional[RewardFn] = None
    #: "skip": a batch whose relabelled reward is not finite is drawn again (up to MAX_REDRAWS times)
    nan_policy: str = "raise"
    nonfinite_batches: int = 0
    MAX_REDRAWS = 10

    def _relabel(self, samples: Any) -> Any:
        if self.reward_fn is None:
            raise RuntimeError(
                f"{type(self).__name__} has no reward model attached; GAILSAC attaches its discriminator "
                "in _setup_model and load_replay_buffer"
            )
        rewards = self.reward_fn(samples.observations, samples.actions, samples.rewards)
        return samples._replace(rewards=rewards)

    def _sample_relabelled(self, draw: Callable[[], Any]) -> Any:
        for attempt in range(self.MAX_REDRAWS + 1):
            try:
                return self._relabel(draw())
            except NonFiniteError:
                if self.nan_policy != "skip" or attempt == self.MAX_REDRAWS:
                    raise
                self.nonfinite_batches += 1
        raise AssertionError("unreachable")

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> Any:
        return self._sample_relabelled(lambda: super(_RelabelMixin, self).sample(batch_size, env))  # type: ignore[misc]

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()  # type: ignore[attr-defined]
        state["reward_fn"] = None
        return state


class GAILReplayBuffer(_RelabelMixin, ReplayBuffer):
    """SB3's :class:`ReplayBuffer` with discriminator rewards at sampling time."""


class GAILDictReplayBuffer(_RelabelMixin, DictReplayBuffer):
    """SB3's :class:`DictReplayBuffer` with discriminator rewards at sampling time."""


class GAILCompactDictReplayBuffer(_RelabelMixin, DictReplayBuffer):
    """A replay buffer for point-cloud observations in compact form, SB3's contract kept.

    Same constructor and samples as :class:`DictReplayBuffer`; inside, each
    observation is stored once, compressed by
    :class:`~sb3_gasil.buffers.storage.PointCloudCodec` (xyz int16, masks as bits), and
    the next observation of a transition is the following slot's observation,
    except where the episode ended (success or time-out): there the true
    terminal observation is kept aside, so no next observation is ever wrong.
    ``optimize_memory_usage`` is implied; the slot at ``pos`` is never sampled.
    """

    def __init__(self, buffer_size: int, observation_space: spaces.Dict, action_space: spaces.Box,
                 device: Union[th.device, str] = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True) -> None:
        # DictReplayBuffer.__init__ would allocate full-size float arrays: set up BaseBuffer only.
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        if self.buffer_size < 2:
            raise ValueError(f"buffer_size: expected at least 2 per env, got {buffer_size} for {n_envs} envs")
        self.codec = PointCloudCodec(observation_space)
        self.optimize_memory_usage = True
        self.handle_timeout_termination = handle_timeout_termination
        flat = self.codec.empty(self.buffer_size * n_envs)
        self.observations = {k: v.reshape(self.buffer_size, n_envs, *v.shape[1:]) for k, v in flat.items()}
        self.actions = np.zeros(
            (self.buffer_size, n_envs, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype)
        )
        self.rewards = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self.dones = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self.timeouts = np.zeros((self.buffer_size, n_envs), dtype=np.float32)
        self.terminal_next: dict[tuple[int, int], dict[str, np.ndarray]] = {}

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        pos = self.pos
        enc, enc_next = self.codec.encode(obs), self.codec.encode(next_obs)  # type: ignore[arg-type]
        nxt = (pos + 1) % self.buffer_size
        for k in self.observations:
            self.observations[k][pos] = enc[k]
            self.observations[k][nxt] = enc_next[k]  # overwritten by the same obs next step unless done
        for e in range(self.n_envs):
            self.terminal_next.pop((pos, e), None)
            if done[e]:
                # Keys that did not change over the last step (often rgb, masks) are read from obs instead.
                self.terminal_next[(pos, e)] = {
                    k: v[e].copy() for k, v in enc_next.items() if not np.array_equal(v[e], enc[k][e])
                }
        self.actions[pos] = np.array(action).reshape((self.n_envs, self.action_dim))
        self.rewards[pos] = np.array(reward)
        self.dones[pos] = np.array(done)
        if self.handle_timeout_termination:
            self.timeouts[pos] = np.array([info.get("TimeLimit.truncated", False) for info in infos])
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> DictReplayBufferSamples:  # type: ignore[override]
        return self._sample_relabelled(lambda: self._get_samples(self._draw_indices(batch_size), env))

    def _draw_indices(self, batch_size: int) -> np.ndarray:
        if self.full:
            return (np.random.randint(1, self.buffer_size, size=batch_size) + self.pos) % self.buffer_size
        return np.random.randint(0, self.pos, size=batch_size)

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: Optional[VecNormalize] = None
    ) -> DictReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        stored = {k: v[batch_inds, env_indices] for k, v in self.observations.items()}
        next_idx = (batch_inds + 1) % self.buffer_size
        nxt = {k: v[next_idx, env_indices] for k, v in self.observations.items()}
        for j in np.flatnonzero(self.dones[batch_inds, env_indices]):
            terminal = self.terminal_next[(int(batch_inds[j]), int(env_indices[j]))]
            for k in nxt:
                nxt[k][j] = terminal[k] if k in terminal else stored[k][j]
        obs, next_obs = self.codec.decode(stored), self.codec.decode(nxt)
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        return DictReplayBufferSamples(
            observations={k: self.to_torch(v) for k, v in obs.items()},
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations={k: self.to_torch(v) for k, v in next_obs.items()},
            dones=self.to_torch(dones).reshape(-1, 1),
            rewards=self.to_torch(self.rewards[batch_inds, env_indices].reshape(-1, 1)),
        )

    @property
    def nbytes(self) -> int:
        """Bytes held: the arrays and the kept terminal observations."""
        arrays = obs_nbytes(self.observations) + self.actions.nbytes + self.rewards.nbytes
        arrays += self.dones.nbytes + self.timeouts.nbytes
        return int(arrays + sum(obs_nbytes(t) for t in self.terminal_next.values()))


def is_relabelling_buffer(buffer_class: type) -> bool:
    return issubclass(buffer_class, _RelabelMixin)


# --- SAC from demonstrations: a set share of every batch from the demos ------------------------
class _DemoMixMixin:
    """Keeps the demonstrations in a buffer of their own and draws ``demo_ratio`` of each batch from it.

    ``demo_ratio=0.5`` is RLPD's symmetric sampling; ``0`` draws demos in proportion to their share
    of all transitions held, as if they had been added to the replay buffer first (but they are
    never overwritten). Until the online part holds anything, batches are all demos. Sampling uses
    numpy's global generator, as SB3's own replay buffers do (seeded by ``set_random_seed``).
    """

    demo_buffer: Optional[ReplayBuffer] = None
    demo_ratio: float = 0.5

    def __init__(self, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space,
                 device: Union[th.device, str] = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, demo_ratio: float = 0.5) -> None:
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, optimize_memory_usage,  # type: ignore[call-arg]
                         handle_timeout_termination)
        if not 0.0 <= demo_ratio <= 1.0:
            raise ValueError(f"demo_ratio: expected a value in [0, 1], got {demo_ratio}")
        self.demo_ratio = float(demo_ratio)
        self.demo_buffer = None

    def set_demos(self, obs: NpObs, next_obs: NpObs, actions: np.ndarray, rewards: np.ndarray, dones: np.ndarray) -> None:
        """The demonstrations' transitions (actions in [-1, 1], ``dones`` True only where an episode terminated)."""
        n = int(actions.shape[0])
        if n == 0:
            raise ValueError("set_demos: expected at least one demonstration transition, got none")
        base = DictReplayBuffer if isinstance(obs, dict) else ReplayBuffer
        inner = base(n, self.observation_space, self.action_space, self.device, n_envs=1,  # type: ignore[attr-defined]
                     handle_timeout_termination=False)
        if isinstance(obs, dict):
            for key in inner.observations:  # type: ignore[union-attr]
                inner.observations[key][:, 0] = obs[key]  # type: ignore[index]
                inner.next_observations[key][:, 0] = next_obs[key]  # type: ignore[index]
        else:
            inner.observations[:, 0] = obs
            inner.next_observations[:, 0] = next_obs
        inner.actions[:, 0] = actions.reshape(n, -1)
        inner.rewards[:, 0] = rewards
        inner.dones[:, 0] = dones
        inner.full, inner.pos = True, 0
        self.demo_buffer = inner

    def _demo_count(self, batch_size: int, online: int) -> int:
        if self.demo_buffer is None:
            return 0
        if online == 0:
            return batch_size
        if self.demo_ratio > 0:
            return int(round(self.demo_ratio * batch_size))
        held = self.demo_buffer.size()
        return int(np.random.binomial(batch_size, held / (held + online)))

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> Any:
        n_demo = self._demo_count(batch_size, self.size())  # type: ignore[attr-defined]
        if n_demo == 0:
            return super().sample(batch_size, env)  # type: ignore[misc]
        demo = self.demo_buffer.sample(n_demo, env)  # type: ignore[union-attr]
        if n_demo == batch_size:
            return demo
        online = super().sample(batch_size - n_demo, env)  # type: ignore[misc]

        def cat(a: Any, b: Any) -> Any:
            if a is None or b is None:
                return None
            if isinstance(a, dict):
                return {k: th.cat([a[k], b[k]]) for k in a}
            return th.cat([a, b])

        return type(online)(*(cat(x, y) for x, y in zip(online, demo)))


class DemoMixReplayBuffer(_DemoMixMixin, ReplayBuffer):
    """SB3's :class:`ReplayBuffer` whose batches hold ``demo_ratio`` demonstrations (see :meth:`set_demos`)."""


class DemoMixDictReplayBuffer(_DemoMixMixin, DictReplayBuffer):
    """SB3's :class:`DictReplayBuffer` whose batches hold ``demo_ratio`` demonstrations (see :meth:`set_demos`)."""
