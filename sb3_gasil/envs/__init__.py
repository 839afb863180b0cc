"""The project's environments, registered with gymnasium on import."""

from gymnasium.envs.registration import register, registry

from sb3_gasil.envs.category import CategoryEnv, ScriptedExpert
from sb3_gasil.envs.fast_drawer import DrawerCategory, DrawerInstance, FastDrawerEnv, FastDrawerExpert

FAST_DRAWER_ID = "GASIL-FastDrawer-v0"

if FAST_DRAWER_ID not in registry:
    register(
        id=FAST_DRAWER_ID,
        entry_point="sb3_gasil.envs.fast_drawer:FastDrawerEnv",
        max_episode_steps=100,
    )

__all__ = [
    "FAST_DRAWER_ID",
    "CategoryEnv",
    "DrawerCategory",
    "DrawerInstance",
    "FastDrawerEnv",
    "FastDrawerExpert",
    "ScriptedExpert",
]
