"""A task without a category of instances (ManiSkill's ``PushCube-v1``, ...) as a category of one.

The project's training, evaluation and self-imitation code asks an env for ``instance_ids(split)``,
resets it on an instance (``options["instance_id"]``) and reads ``info["instance_id"]``.
:class:`SingleInstance` gives a task that has none of this the one instance ``0`` in every split, so
the same code runs on it: "train" and "held-out" are then the same task, told apart only by the
episodes' seeds. :func:`sb3_gasil.envs.make` puts it on every env that has no ``instance_ids`` of its own.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym

from sb3_gasil.envs.category import check_split

#: the one instance of a single-instance task (and what single-instance demo files load as)
SINGLE_INSTANCE_ID = 0


class SingleInstance(gym.Wrapper):
    """One task as a category of one instance, ``0``, in every split.

    :param env: an env with no ``instance_ids`` of its own
    """

    def instance_ids(self, split: str) -> list[int]:
        """``[0]`` for any split (``"train"``, ``"heldout"`` or ``"all"``)."""
        check_split(split)
        return [SINGLE_INSTANCE_ID]

    @property
    def current_instance_id(self) -> int:
        return SINGLE_INSTANCE_ID

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None):
        if options and "instance_id" in options:
            iid = options["instance_id"]
            if iid is not None and int(iid) != SINGLE_INSTANCE_ID:
                raise ValueError(f"instance_id: expected {SINGLE_INSTANCE_ID} (the only instance of a single-instance "
                                 f"task), got {iid}")
            options = {k: v for k, v in options.items() if k != "instance_id"} or None
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, {**info, "instance_id": SINGLE_INSTANCE_ID}

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "instance_id": SINGLE_INSTANCE_ID}
