"""Buffers: SAC's replay buffer with rewards from the current discriminator, and the (s, a) buffers of GAIL.

- :class:`GAILReplayBuffer` / :class:`GAILDictReplayBuffer`: SB3's replay buffers
  (same constructor, same samples) whose ``sample`` replaces the stored env reward
  by ``-log D(s, a) + env_reward_coef * r_env`` from the discriminator *at sampling
  time*, so every SAC update sees the current D.
- :class:`GeneratedBuffer`: B_G, the policy's most recent transitions, emptied every iteration.
- :class:`ExpertBuffer`: B_E as one FIFO (Method III).
- :class:`InstanceBalancedExpertBuffer`: B_E as one FIFO slot per training instance (CLIB, Methods IV, V).

The (s, a) buffers keep observations in a :class:`TransitionStorage`, the one
place that decides how they are laid out in memory.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any, Callable, NamedTuple, Optional, Sequence, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_gasil.atomic import atomic_write
from sb3_gasil.demos import DemoDataset, Trajectory
from sb3_gasil.guards import NonFiniteError
from sb3_gasil.storage import PointCloudCodec, assign_obs, index_obs, make_codec, obs_nbytes

NpObs = Union[np.ndarray, dict[str, np.ndarray]]
TensorObs = Union[th.Tensor, dict[str, th.Tensor]]
RewardFn = Callable[[TensorObs, th.Tensor, th.Tensor], th.Tensor]

DEMO_SOURCE = 0
SELF_SOURCE = 1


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

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()  # type: ignore[attr-defined]
        state["reward_fn"] = None
        return state


class GAILReplayBuffer(_RelabelMixin, ReplayBuffer):
    """SB3's :class:`ReplayBuffer` with discriminator rewards at sampling time."""

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> ReplayBufferSamples:
        return self._sample_relabelled(lambda: super(_RelabelMixin, self).sample(batch_size, env))


class GAILDictReplayBuffer(_RelabelMixin, DictReplayBuffer):
    """SB3's :class:`DictReplayBuffer` with discriminator rewards at sampling time."""

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> DictReplayBufferSamples:  # type: ignore[override]
        return self._sample_relabelled(lambda: super(_RelabelMixin, self).sample(batch_size, env))


class GAILCompactDictReplayBuffer(_RelabelMixin, DictReplayBuffer):
    """A replay buffer for point-cloud observations in compact form, SB3's contract kept.

    Same constructor and samples as :class:`DictReplayBuffer`; inside, each
    observation is stored once, compressed by
    :class:`~sb3_gasil.storage.PointCloudCodec` (xyz int16, masks as bits), and
    the next observation of a transition is the following slot's observation,
    except where the episode ended (success or time-out): there the true
    terminal observation is kept aside, so no next observation is ever wrong.
    ``optimize_memory_usage`` is implied; the slot at ``pos`` is never sampled.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        device: Union[th.device, str] = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ) -> None:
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

    def _init_demo_mix(self, demo_ratio: float) -> None:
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

    def _mixed(self, batch_size: int, env: Optional[VecNormalize], online_sample: Callable[[int], Any]) -> Any:
        n_demo = self._demo_count(batch_size, self.size())  # type: ignore[attr-defined]
        if n_demo == 0:
            return online_sample(batch_size)
        demo = self.demo_buffer.sample(n_demo, env)  # type: ignore[union-attr]
        if n_demo == batch_size:
            return demo
        online = online_sample(batch_size - n_demo)

        def cat(a: Any, b: Any) -> Any:
            if a is None or b is None:
                return None
            if isinstance(a, dict):
                return {k: th.cat([a[k], b[k]]) for k in a}
            return th.cat([a, b])

        return type(online)(*(cat(x, y) for x, y in zip(online, demo)))


class DemoMixReplayBuffer(_DemoMixMixin, ReplayBuffer):
    """SB3's :class:`ReplayBuffer` whose batches hold ``demo_ratio`` demonstrations (see :meth:`set_demos`)."""

    def __init__(self, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space,
                 device: Union[th.device, str] = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, demo_ratio: float = 0.5) -> None:
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, optimize_memory_usage,
                         handle_timeout_termination)
        self._init_demo_mix(demo_ratio)

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> ReplayBufferSamples:
        return self._mixed(batch_size, env, lambda n: ReplayBuffer.sample(self, n, env))


class DemoMixDictReplayBuffer(_DemoMixMixin, DictReplayBuffer):
    """SB3's :class:`DictReplayBuffer` whose batches hold ``demo_ratio`` demonstrations (see :meth:`set_demos`)."""

    def __init__(self, buffer_size: int, observation_space: spaces.Dict, action_space: spaces.Space,
                 device: Union[th.device, str] = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, demo_ratio: float = 0.5) -> None:
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, optimize_memory_usage,
                         handle_timeout_termination)
        self._init_demo_mix(demo_ratio)

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> DictReplayBufferSamples:  # type: ignore[override]
        return self._mixed(batch_size, env, lambda n: DictReplayBuffer.sample(self, n, env))


# --- (s, a) storage -----------------------------------------------------------------
class TransitionStorage:
    """A fixed-capacity FIFO ring of (observation, action) pairs with per-item tags.

    :param observation_space: the env's observation space (arrays take its shapes and dtypes)
    :param action_space: the env's action space
    :param capacity: transitions kept; the oldest are overwritten first
    """

    def __init__(
        self, observation_space: spaces.Space, action_space: spaces.Box, capacity: int, compact: bool = True
    ) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: expected >= 1, got {capacity}")
        self.observation_space = observation_space
        self.action_space = action_space
        self.capacity = int(capacity)
        self.codec = make_codec(observation_space, compact)
        self.obs: NpObs = self.codec.empty(self.capacity)
        self.actions = np.zeros((self.capacity, *action_space.shape), dtype=np.float32)
        self.source = np.zeros(self.capacity, dtype=np.int8)
        self.pos = 0
        self.size = 0
        self.added_total = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: NpObs, actions: np.ndarray, source: int = DEMO_SOURCE) -> None:
        """Append a batch ``(n, ...)`` of transitions, overwriting the oldest when full."""
        n = int(actions.shape[0])
        if n == 0:
            return
        self.added_total += n
        if n > self.capacity:  # only the newest capacity items survive anyway
            obs = index_obs(obs, slice(n - self.capacity, n))
            actions = actions[n - self.capacity :]
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        assign_obs(self.obs, idx, self.codec.encode(obs))  # type: ignore[arg-type]
        self.actions[idx] = actions
        self.source[idx] = source
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def order(self) -> np.ndarray:
        """Storage indices from oldest to newest."""
        start = self.pos if self.size == self.capacity else 0
        return (start + np.arange(self.size)) % self.capacity

    def get(self, idx: np.ndarray) -> tuple[NpObs, np.ndarray]:
        """Decoded observations and actions at storage indices ``idx``."""
        return self.codec.decode(index_obs(self.obs, idx)), self.actions[idx]  # type: ignore[arg-type]

    def clear(self) -> None:
        self.pos = 0
        self.size = 0

    def source_counts(self) -> tuple[int, int]:
        """(demonstration, self-generated) transitions held now."""
        held = self.source[self.order()]
        n_self = int(np.sum(held == SELF_SOURCE))
        return self.size - n_self, n_self

    @property
    def nbytes(self) -> int:
        return obs_nbytes(self.obs) + int(self.actions.nbytes + self.source.nbytes)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle only the rows in use: until the ring wraps they are ``[0, size)``, after it all of them.

        Rows past ``size`` are never read before they are written again, so the buffer unpickles to
        one that samples and grows exactly as the original (a B_G of 100k capacity holding a few
        hundred transitions pickles to a few hundred rows).
        """
        state = self.__dict__.copy()
        used = self.capacity if self.size == self.capacity else self.size
        state["obs"] = index_obs(self.obs, slice(0, used))
        state["actions"], state["source"] = self.actions[:used], self.source[:used]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        used = len(self.actions)
        if used < self.capacity:
            obs, self.obs = self.obs, self.codec.empty(self.capacity)
            assign_obs(self.obs, np.arange(used), obs)  # type: ignore[arg-type]
            actions, source = self.actions, self.source
            self.actions = np.zeros((self.capacity, *actions.shape[1:]), dtype=actions.dtype)
            self.source = np.zeros(self.capacity, dtype=source.dtype)
            self.actions[:used], self.source[:used] = actions, source


class SASamples(NamedTuple):
    """A batch of (observation, action) pairs as tensors."""

    observations: TensorObs
    actions: th.Tensor
    #: per sample, :data:`DEMO_SOURCE` or :data:`SELF_SOURCE` (expert buffers only)
    sources: Optional[np.ndarray] = None


def to_torch_obs(obs: NpObs, device: Union[str, th.device]) -> TensorObs:
    if isinstance(obs, dict):
        return {k: th.as_tensor(v, device=device) for k, v in obs.items()}
    return th.as_tensor(obs, device=device)


class _SABuffer:
    """Shared sampling and persistence of the (s, a) buffers."""

    rng: np.random.Generator
    device: th.device

    def _draw(self, storage: TransitionStorage, n: int) -> tuple[NpObs, np.ndarray, np.ndarray]:
        """``n`` (observation, action, source) triples drawn uniformly with replacement."""
        if len(storage) == 0:
            raise RuntimeError("cannot sample from an empty buffer")
        idx = storage.order()[self.rng.integers(len(storage), size=n)]
        obs, actions = storage.get(idx)
        return obs, actions, storage.source[idx]

    def save(self, path: Union[str, Path]) -> None:
        """Pickle the buffer (it holds no env handles or tensors on a device); written atomically."""
        with atomic_write(path) as f:
            pickle.dump(self, f, protocol=pickle.HIGHEST_PROTOCOL)

    @classmethod
    def load(cls, path: Union[str, Path], device: Union[str, th.device] = "cpu") -> Any:
        with open(path, "rb") as f:
            buffer = pickle.load(f)
        if not isinstance(buffer, cls):
            raise TypeError(f"expected a pickled {cls.__name__} in {path}, got {type(buffer).__name__}")
        buffer.device = th.device(device)
        return buffer

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["device"] = str(state["device"])
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state["device"] = th.device(state["device"])
        self.__dict__.update(state)


class GeneratedBuffer(_SABuffer):
    """B_G: the policy's transitions since the last discriminator update.

    :param capacity: most transitions kept between two clears (the oldest go first)
    :param seed: seeds the sampling generator
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        capacity: int = 100_000,
        device: Union[str, th.device] = "cpu",
        seed: Optional[int] = None,
    ) -> None:
        self.storage = TransitionStorage(observation_space, action_space, capacity)
        self.device = th.device(device)
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self.storage)

    def add(self, obs: NpObs, actions: np.ndarray) -> None:
        self.storage.add(obs, actions)

    def sample(self, batch_size: int) -> SASamples:
        """``batch_size`` pairs drawn with replacement (B_G may hold fewer)."""
        obs, actions, _ = self._draw(self.storage, batch_size)
        return SASamples(to_torch_obs(obs, self.device), th.as_tensor(actions, device=self.device))

    def clear(self) -> None:
        self.storage.clear()


class ExpertBuffer(_SABuffer):
    """B_E as one FIFO over all instances (Method III; also Methods I, II with demos only).

    :param capacity: transitions kept (paper: 6e5)
    :param demos: demonstrations to start from
    :param seed: seeds the sampling generator
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        capacity: int = 600_000,
        demos: Optional[DemoDataset] = None,
        device: Union[str, th.device] = "cpu",
        seed: Optional[int] = None,
    ) -> None:
        self.storage = TransitionStorage(observation_space, action_space, capacity)
        self.instance = np.zeros(self.storage.capacity, dtype=np.int64)
        self.device = th.device(device)
        self.rng = np.random.default_rng(seed)
        if demos is not None:
            demos.check_spaces(observation_space, action_space)
            for traj in demos:
                self.add_trajectory(traj, source=DEMO_SOURCE)

    def __len__(self) -> int:
        return len(self.storage)

    def add_trajectory(self, traj: Trajectory, source: int = SELF_SOURCE) -> None:
        """Append a whole episode's (s_t, a_t) pairs."""
        self.add(index_obs(traj.obs, slice(0, len(traj))), traj.actions, traj.instance_id, source)

    def add(self, obs: NpObs, actions: np.ndarray, instance_id: int, source: int = SELF_SOURCE) -> None:
        n = min(int(actions.shape[0]), self.storage.capacity)
        idx = (self.storage.pos + np.arange(n)) % self.storage.capacity
        self.storage.add(obs, actions, source)
        self.instance[idx] = instance_id

    def sample(self, batch_size: int) -> SASamples:
        obs, actions, sources = self._draw(self.storage, batch_size)
        return SASamples(to_torch_obs(obs, self.device), th.as_tensor(actions, device=self.device), sources)

    def instance_shares(self) -> dict[int, float]:
        """Fraction of the held transitions that belong to each instance."""
        held = self.instance[self.storage.order()]
        ids, counts = np.unique(held, return_counts=True)
        return {int(i): float(c) / max(1, len(held)) for i, c in zip(ids, counts)}

    def sampling_shares(self) -> dict[int, float]:
        """Expected fraction of a batch drawn from each instance (uniform over transitions: the storage share)."""
        return self.instance_shares()

    def has_slot(self, instance_id: int) -> bool:
        return True


class InstanceBalancedExpertBuffer(_SABuffer):
    """B_E as one FIFO slot per training instance (CLIB).

    Every slot starts with its instance's demonstrations and is refreshed, oldest
    first, by that instance's own successes. A batch takes ``batch_size // n``
    samples from every slot, and the remainder from slots drawn at random without
    repetition, so each instance is seen equally often whatever it holds.

    :param instance_ids: one slot per id
    :param slot_capacity: transitions per slot (paper: 6e3; public code: 3e4)
    :param demos: demonstrations; every id needs at least one episode
    :param seed: seeds the sampling generator
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        instance_ids: Optional[Sequence[int]] = None,
        slot_capacity: int = 6_000,
        demos: Optional[DemoDataset] = None,
        device: Union[str, th.device] = "cpu",
        seed: Optional[int] = None,
    ) -> None:
        if instance_ids is None:
            if demos is None:
                raise ValueError("InstanceBalancedExpertBuffer needs instance_ids or demos to know its slots")
            instance_ids = demos.instance_ids
        ids = sorted({int(i) for i in instance_ids})
        if not ids:
            raise ValueError("InstanceBalancedExpertBuffer: expected at least one instance id, got none")
        self.device = th.device(device)
        self.rng = np.random.default_rng(seed)
        self.slot_capacity = int(slot_capacity)
        self.slots = {i: TransitionStorage(observation_space, action_space, slot_capacity) for i in ids}
        if demos is not None:
            demos.check_spaces(observation_space, action_space)
            groups = demos.by_instance()
            empty = [i for i in ids if i not in groups]
            if empty:
                raise ValueError(
                    f"InstanceBalancedExpertBuffer: instances {empty} have no demonstrations in {demos.source}; "
                    "every slot must start with data (drop them from instance_ids or record demos for them)"
                )
            extra = sorted(set(groups) - set(ids))
            if extra:
                raise ValueError(f"demonstrations in {demos.source} name instances {extra} that have no slot")
            for _iid, trajs in groups.items():
                for traj in trajs:
                    self.add_trajectory(traj, source=DEMO_SOURCE)

    def __len__(self) -> int:
        return sum(len(s) for s in self.slots.values())

    @property
    def instance_ids(self) -> list[int]:
        return list(self.slots)

    def has_slot(self, instance_id: int) -> bool:
        return int(instance_id) in self.slots

    def add_trajectory(self, traj: Trajectory, source: int = SELF_SOURCE) -> None:
        self.add(index_obs(traj.obs, slice(0, len(traj))), traj.actions, traj.instance_id, source)

    def add(self, obs: NpObs, actions: np.ndarray, instance_id: int, source: int = SELF_SOURCE) -> None:
        if int(instance_id) not in self.slots:
            raise KeyError(f"instance {instance_id} has no slot; slots: {self.instance_ids}")
        self.slots[int(instance_id)].add(obs, actions, source)

    def slot_counts(self, batch_size: int) -> dict[int, int]:
        """How many samples each slot gives to a batch of ``batch_size``."""
        filled = [i for i, s in self.slots.items() if len(s) > 0]
        if not filled:
            raise RuntimeError("cannot sample: every slot is empty")
        share, remainder = divmod(batch_size, len(filled))
        counts = {i: share for i in filled}
        for i in self.rng.choice(filled, size=remainder, replace=False):
            counts[int(i)] += 1
        return counts

    def sample(self, batch_size: int) -> SASamples:
        parts = [self._draw(self.slots[i], n) for i, n in self.slot_counts(batch_size).items() if n > 0]
        if isinstance(parts[0][0], dict):
            obs: NpObs = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}  # type: ignore[index]
        else:
            obs = np.concatenate([p[0] for p in parts])  # type: ignore[arg-type]
        actions = np.concatenate([p[1] for p in parts])
        sources = np.concatenate([p[2] for p in parts])
        return SASamples(to_torch_obs(obs, self.device), th.as_tensor(actions, device=self.device), sources)

    def instance_shares(self) -> dict[int, float]:
        """Fraction of the held transitions in each slot."""
        total = max(1, len(self))
        return {i: len(s) / total for i, s in self.slots.items()}

    def sampling_shares(self) -> dict[int, float]:
        """Expected fraction of a batch drawn from each slot: equal over the non-empty slots."""
        filled = [i for i, s in self.slots.items() if len(s) > 0]
        return {i: (1.0 / len(filled) if i in filled else 0.0) for i in self.slots}


AnyExpertBuffer = Union[ExpertBuffer, InstanceBalancedExpertBuffer]
