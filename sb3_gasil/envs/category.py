"""What every multi-instance task of the project offers: a fixed split and an expert."""

from __future__ import annotations

from typing import Any, Generic, Protocol, Sequence, TypeVar, runtime_checkable

import numpy as np

SPLITS = ("train", "heldout")


@runtime_checkable
class ScriptedExpert(Protocol):
    """A per-instance expert that reads the env's privileged state."""

    def reset(self) -> None:
        """Forget what was planned for the previous episode."""

    def act(self) -> np.ndarray:
        """The action for the env's current state."""


@runtime_checkable
class CategoryEnv(Protocol):
    """An env over many object instances of one category.

    ``info["instance_id"]`` names the instance of the running episode and
    ``info["success"]`` tells whether the task is solved.
    """

    def instance_ids(self, split: str) -> Sequence[int]:
        """The ids of the instances in ``split`` (``"train"`` or ``"heldout"``)."""

    def make_expert(self) -> ScriptedExpert:
        """A scripted expert bound to this env."""

    @property
    def current_instance_id(self) -> int:
        """The instance of the running episode."""


def check_split(split: str) -> str:
    if split not in SPLITS + ("all",):
        raise ValueError(f"split: expected one of {SPLITS + ('all',)}, got {split!r}")
    return split


def instance_from_options(options: dict[str, Any] | None, allowed: Sequence[int], rng: np.random.Generator) -> int:
    """Pick the instance of a new episode: ``options["instance_id"]`` if given, else uniformly."""
    if options and options.get("instance_id") is not None:
        iid = int(options["instance_id"])
        return iid
    return int(allowed[rng.integers(len(allowed))])


InstanceT = TypeVar("InstanceT")


class InstanceSplit(Generic[InstanceT]):
    """A fixed train / held-out split: train ids ``0..n_train-1``, held-out ids after them."""

    def __init__(self, instances: Sequence[InstanceT], n_train: int, n_heldout: int) -> None:
        if n_train < 1 or n_heldout < 0 or len(instances) != n_train + n_heldout:
            raise ValueError(f"expected {n_train} + {n_heldout} instances, got {len(instances)}")
        self.instances = list(instances)
        self.n_train = n_train
        self.n_heldout = n_heldout

    def ids(self, split: str) -> list[int]:
        check_split(split)
        if split == "train":
            return list(range(self.n_train))
        if split == "heldout":
            return list(range(self.n_train, self.n_train + self.n_heldout))
        return list(range(len(self.instances)))

    def __getitem__(self, instance_id: int) -> InstanceT:
        if not 0 <= int(instance_id) < len(self.instances):
            raise KeyError(f"instance_id {instance_id} is not in this category (0..{len(self.instances) - 1})")
        return self.instances[int(instance_id)]

    def __len__(self) -> int:
        return len(self.instances)
