"""The project's environments, registered with gymnasium on import.

``GASIL-FastDrawer-v0`` is registered here; the SAPIEN tasks live in
:mod:`sb3_gasil.envs.maniskill` (imported on first use, since it loads
ManiSkill). :func:`make` makes either kind, ready for Stable-Baselines3.
"""

from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import register, registry

from sb3_gasil.envs.category import CategoryEnv, ScriptedExpert
from sb3_gasil.envs.fast_drawer import DrawerCategory, DrawerInstance, FastDrawerEnv, FastDrawerExpert
from sb3_gasil.envs.ids import FAST_DRAWER_ID, MANISKILL_TASK_IDS

if FAST_DRAWER_ID not in registry:
    register(id=FAST_DRAWER_ID, entry_point="sb3_gasil.envs.fast_drawer:FastDrawerEnv", max_episode_steps=100)


def is_maniskill_id(env_id: str) -> bool:
    """Whether ``env_id`` names a ManiSkill env (one of the project's SAPIEN tasks, or one of ManiSkill's own)."""
    if env_id in MANISKILL_TASK_IDS:
        return True
    if env_id in registry:
        entry = registry[env_id].entry_point
        func = getattr(entry, "func", entry)  # ManiSkill registers functools.partial(mani_skill...make, env_id=...)
        return "mani_skill" in str(getattr(func, "__module__", func))
    return False


def make(env_id: str, **kwargs: Any) -> gym.Env:
    """An env of the project for SB3: ``gym.make`` for the numpy ones, ``maniskill.make_env`` for ManiSkill ones.

    For ManiSkill envs, ``source`` (``"mesh"`` or ``"camera"``) and ``n_points``
    choose the point clouds; every other keyword goes to the env.
    """
    if is_maniskill_id(env_id):
        from sb3_gasil.envs.maniskill.factory import make_env  # here: it loads SAPIEN and ManiSkill

        return make_env(env_id, **kwargs)
    return gym.make(env_id, **kwargs)


__all__ = ["FAST_DRAWER_ID", "MANISKILL_TASK_IDS", "is_maniskill_id", "make", "CategoryEnv", "DrawerCategory",
           "DrawerInstance", "FastDrawerEnv", "FastDrawerExpert", "ScriptedExpert"]
