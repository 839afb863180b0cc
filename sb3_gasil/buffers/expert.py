"""GAIL's (s, a) buffers, in :class:`~sb3_gasil.buffers.storage.TransitionStorage` rings: what D is trained on.

- :class:`GeneratedBuffer`: B_G, the policy's most recent transitions, emptied every iteration.
- :class:`ExpertBuffer`: B_E as one FIFO (Method III).
- :class:`InstanceBalancedExpertBuffer`: B_E as one FIFO slot per training instance (CLIB, Methods IV, V).
- :class:`AnyExpertBuffer`: the protocol both forms of B_E follow.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any, NamedTuple, Optional, Protocol, Sequence, Union

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_gasil.buffers.storage import DEMO_SOURCE, SELF_SOURCE, TransitionStorage
from sb3_gasil.common.atomic import atomic_write
from sb3_gasil.common.obs import concat_obs, index_obs, to_torch_obs
from sb3_gasil.common.type_aliases import NpObs, TensorObs
from sb3_gasil.data.demos import DemoDataset, Trajectory


class SASamples(NamedTuple):
    """A batch of (observation, action) pairs as tensors."""

    observations: TensorObs
    actions: th.Tensor
    #: per sample, :data:`DEMO_SOURCE` or :data:`SELF_SOURCE` (expert buffers only)
    sources: Optional[np.ndarray] = None


class _SABuffer:
    """Shared adding, sampling and persistence of the (s, a) buffers."""

    rng: np.random.Generator
    device: th.device
    storage: TransitionStorage
    #: whether samples carry each pair's source (B_E) or ``None`` (B_G)
    with_sources = True

    @property
    def storages(self) -> list[TransitionStorage]:
        """Every ring the buffer keeps."""
        return [self.storage]

    def __len__(self) -> int:
        return sum(len(s) for s in self.storages)

    def demo_share(self) -> float:
        """Fraction of the held pairs that are demonstrations (the rest: pushed successes)."""
        return sum(s.source_counts()[0] for s in self.storages) / max(1, len(self))

    def actions_of(self, source: int) -> np.ndarray:
        """Every held action of one source (``DEMO_SOURCE`` or ``SELF_SOURCE``), oldest first."""
        held = [s.actions[s.order()][s.source[s.order()] == source] for s in self.storages]
        return np.concatenate(held) if held else np.zeros((0, 1), np.float32)

    def add(self, obs: NpObs, actions: np.ndarray, instance_id: int, source: int = SELF_SOURCE) -> None:
        raise NotImplementedError

    def add_trajectory(self, traj: Trajectory, source: int = SELF_SOURCE) -> None:
        """Append a whole episode's (s_t, a_t) pairs."""
        self.add(index_obs(traj.obs, slice(0, len(traj))), traj.actions, traj.instance_id, source)

    def _batch_counts(self, batch_size: int) -> list[tuple[TransitionStorage, int]]:
        """How many pairs of a batch each ring gives."""
        return [(self.storage, batch_size)]

    def _draw(self, storage: TransitionStorage, n: int) -> tuple[NpObs, np.ndarray, np.ndarray]:
        """``n`` (observation, action, source) triples drawn uniformly with replacement."""
        if len(storage) == 0:
            raise RuntimeError("cannot sample from an empty buffer")
        idx = storage.order()[self.rng.integers(len(storage), size=n)]
        obs, actions = storage.get(idx)
        return obs, actions, storage.source[idx]

    def sample(self, batch_size: int) -> SASamples:
        """``batch_size`` pairs drawn with replacement (the buffer may hold fewer)."""
        obs, actions, sources = zip(*[self._draw(storage, n) for storage, n in self._batch_counts(batch_size)])
        return SASamples(to_torch_obs(concat_obs(list(obs)), self.device),
                         th.as_tensor(np.concatenate(actions), device=self.device),
                         np.concatenate(sources) if self.with_sources else None)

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

    with_sources = False

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, capacity: int = 100_000,
                 device: Union[str, th.device] = "cpu", seed: Optional[int] = None) -> None:
        self.storage = TransitionStorage(observation_space, action_space, capacity)
        self.device = th.device(device)
        self.rng = np.random.default_rng(seed)

    def add(self, obs: NpObs, actions: np.ndarray, instance_id: Optional[int] = None, source: int = DEMO_SOURCE) -> None:
        """Append a batch of the policy's pairs (B_G keeps no instance ids; ``source`` is the ring's tag)."""
        self.storage.add(obs, actions, source)

    def clear(self) -> None:
        self.storage.clear()


class ExpertBuffer(_SABuffer):
    """B_E as one FIFO over all instances (Method III; also Methods I, II with demos only).

    :param capacity: transitions kept (paper: 6e5)
    :param demos: demonstrations to start from
    :param seed: seeds the sampling generator
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, capacity: int = 600_000,
                 demos: Optional[DemoDataset] = None, device: Union[str, th.device] = "cpu", seed: Optional[int] = None) -> None:
        self.storage = TransitionStorage(observation_space, action_space, capacity)
        self.instance = np.zeros(self.storage.capacity, dtype=np.int64)
        self.device = th.device(device)
        self.rng = np.random.default_rng(seed)
        if demos is not None:
            demos.check_spaces(observation_space, action_space)
            for traj in demos:
                self.add_trajectory(traj, source=DEMO_SOURCE)

    def add(self, obs: NpObs, actions: np.ndarray, instance_id: int, source: int = SELF_SOURCE) -> None:
        n = min(int(actions.shape[0]), self.storage.capacity)
        idx = (self.storage.pos + np.arange(n)) % self.storage.capacity
        self.storage.add(obs, actions, source)
        self.instance[idx] = instance_id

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

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, instance_ids: Optional[Sequence[int]] = None,
                 slot_capacity: int = 6_000, demos: Optional[DemoDataset] = None, device: Union[str, th.device] = "cpu",
                 seed: Optional[int] = None) -> None:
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
            for traj in demos:  # each slot gets its instance's episodes in the dataset's order
                self.add_trajectory(traj, source=DEMO_SOURCE)

    @property
    def storages(self) -> list[TransitionStorage]:
        return list(self.slots.values())

    @property
    def instance_ids(self) -> list[int]:
        return list(self.slots)

    def has_slot(self, instance_id: int) -> bool:
        return int(instance_id) in self.slots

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

    def _batch_counts(self, batch_size: int) -> list[tuple[TransitionStorage, int]]:
        return [(self.slots[i], n) for i, n in self.slot_counts(batch_size).items() if n > 0]

    def slot_fills(self) -> dict[int, float]:
        """How full each slot is (held / capacity)."""
        return {i: len(s) / s.capacity for i, s in self.slots.items()}

    def slot_demo_shares(self) -> dict[int, float]:
        """Per slot, the fraction of its pairs that are demonstrations."""
        return {i: s.source_counts()[0] / max(1, len(s)) for i, s in self.slots.items()}

    def instance_shares(self) -> dict[int, float]:
        """Fraction of the held transitions in each slot."""
        total = max(1, len(self))
        return {i: len(s) / total for i, s in self.slots.items()}

    def sampling_shares(self) -> dict[int, float]:
        """Expected fraction of a batch drawn from each slot: equal over the non-empty slots."""
        filled = [i for i, s in self.slots.items() if len(s) > 0]
        return {i: (1.0 / len(filled) if i in filled else 0.0) for i in self.slots}


class AnyExpertBuffer(Protocol):
    """B_E in either form, as the trainer, the self-imitation callback and the algorithm use it."""

    @property
    def storages(self) -> list[TransitionStorage]: ...
    def __len__(self) -> int: ...
    def add(self, obs: NpObs, actions: np.ndarray, instance_id: int, source: int = SELF_SOURCE) -> None: ...
    def sample(self, batch_size: int) -> SASamples: ...
    def has_slot(self, instance_id: int) -> bool: ...
    def sampling_shares(self) -> dict[int, float]: ...
    def instance_shares(self) -> dict[int, float]: ...
    def demo_share(self) -> float: ...
    def actions_of(self, source: int) -> np.ndarray: ...
    def save(self, path: Union[str, Path]) -> None: ...
    @classmethod
    def load(cls, path: Union[str, Path], device: Union[str, th.device] = "cpu") -> Any: ...
