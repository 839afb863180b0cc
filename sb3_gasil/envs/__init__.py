"""The project's environments, registered with gymnasium on import.

``GASIL-FastDrawer-v0`` is registered here; the SAPIEN tasks live in
:mod:`sb3_gasil.envs.maniskill` (imported on first use, since it loads
ManiSkill). :func:`make` makes either kind, ready for Stable-Baselines3.
"""

from typing import Any, Optional

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator, register, registry

from sb3_gasil.envs.category import CategoryEnv, ScriptedExpert, check_split
from sb3_gasil.envs.fast_drawer import DrawerCategory, DrawerInstance, FastDrawerEnv, FastDrawerExpert
from sb3_gasil.envs.ids import FAST_DRAWER_ID, MANISKILL_TASK_IDS
from sb3_gasil.envs.single_instance import SINGLE_INSTANCE_ID, SingleInstance

if FAST_DRAWER_ID not in registry:
    register(id=FAST_DRAWER_ID, entry_point="sb3_gasil.envs.fast_drawer:FastDrawerEnv", max_episode_steps=100)


def is_maniskill_id(env_id: str) -> bool:
    """Whether ``env_id`` names a ManiSkill env (one of the project's SAPIEN tasks, or one of ManiSkill's own)."""
    if env_id in MANISKILL_TASK_IDS:
        return True
    if env_id not in registry and ":" not in env_id:
        try:  # ManiSkill's own ids are registered with gymnasium when its envs are imported
            import mani_skill.envs  # noqa: F401
        except ImportError:
            return False
    if env_id in registry:
        entry = registry[env_id].entry_point
        func = getattr(entry, "func", entry)  # ManiSkill registers functools.partial(mani_skill...make, env_id=...)
        return "mani_skill" in str(getattr(func, "__module__", func))
    return False


def _env_class(env_id: str) -> Optional[type]:
    """The class an env id makes, where its registration names one."""
    if is_maniskill_id(env_id):
        from mani_skill.utils.registration import REGISTERED_ENVS

        cls = getattr(REGISTERED_ENVS.get(env_id), "cls", None)
        return cls if isinstance(cls, type) else None
    if env_id not in registry:
        return None
    entry: Any = registry[env_id].entry_point
    if isinstance(entry, str):
        entry = load_env_creator(entry)
    return entry if isinstance(entry, type) else None


def env_arguments(env_id: str) -> tuple[dict[str, Any], bool, dict[str, tuple[Any, ...]]]:
    """What :func:`make` takes for ``env_id``, for checking a config's ``env_kwargs`` before any env is made.

    :returns: the keyword parameters (name -> annotation) of :func:`make`'s chain for this id (the point-cloud
        factory and the task's class for a ManiSkill id, the registered class otherwise, ``gym.make``'s own
        keywords for both), whether it takes other keywords too (an id whose class is not known), and the names a
        ``str`` parameter may take (``source``, ``obs_mode``, ``split``, ``robot``...)
    """
    from sb3_gasil.common.arguments import accepted
    from sb3_gasil.envs.category import SPLITS

    params, open_ended = accepted(gym.make, skip=("id", "kwargs"))
    params.pop("kwargs", None)
    choices: dict[str, tuple[Any, ...]] = {"split": SPLITS}
    maniskill = is_maniskill_id(env_id)
    if maniskill:
        import sb3_gasil.envs.maniskill  # noqa: F401  (registers the project's tasks with ManiSkill)
        from sb3_gasil.common.point_sampling import SAMPLINGS
        from sb3_gasil.envs.maniskill.base import CategoryTaskEnv
        from sb3_gasil.envs.maniskill.factory import OBS_MODES, make_env
        from sb3_gasil.envs.maniskill.pointcloud import ORIGINS, SOURCES

        factory, _ = accepted(make_env, skip=("env_id",))
        params.update(factory)
        choices.update(source=SOURCES, obs_mode=OBS_MODES, sampling=SAMPLINGS, point_origin=ORIGINS)
    if not has_instances(env_id):
        params["split"] = str  # read and dropped by make
    cls = _env_class(env_id)
    if cls is None:
        return params, True, choices
    own, open_ended = accepted(cls, skip=("self", "num_envs", "obs_mode") if maniskill else ("self",))
    params.update({k: v for k, v in own.items() if k not in params})
    if maniskill and issubclass(cls, CategoryTaskEnv):
        choices["robot"] = cls.robot_options()
    elif not maniskill:
        choices["obs_mode"] = ("pointcloud", "state")
    return params, open_ended, choices


def has_instances(env_id: str) -> bool:
    """Whether ``env_id`` is a category of instances (its env offers ``instance_ids(split)``, like the project's
    tasks), rather than a single task such as ManiSkill's ``PushCube-v1``. An env whose registration names no
    class counts as a category (its keywords are passed on untouched)."""
    if env_id == FAST_DRAWER_ID or env_id in MANISKILL_TASK_IDS:
        return True
    cls = _env_class(env_id)
    return cls is None or callable(getattr(cls, "instance_ids", None))


def make(env_id: str, **kwargs: Any) -> gym.Env:
    """An env of the project for SB3: ``gym.make`` for the numpy ones, ``maniskill.make_env`` for ManiSkill ones.

    For ManiSkill envs, ``source`` (``"mesh"`` or ``"camera"``) and ``n_points``
    choose the point clouds; every other keyword goes to the env. A task with no
    category of instances (:func:`has_instances` is False: ManiSkill's own tasks)
    ignores ``split`` and is wrapped in :class:`~sb3_gasil.envs.single_instance.SingleInstance`,
    a category of one instance, ``0``, in every split.
    """
    single = not has_instances(env_id)
    if single:
        check_split(kwargs.pop("split", "train"))
    if is_maniskill_id(env_id):
        from sb3_gasil.envs.maniskill.factory import make_env  # here: it loads SAPIEN and ManiSkill

        env = make_env(env_id, **kwargs)
    else:
        env = gym.make(env_id, **kwargs)
    return SingleInstance(env) if single else env


__all__ = ["FAST_DRAWER_ID", "env_arguments", "MANISKILL_TASK_IDS", "SINGLE_INSTANCE_ID", "has_instances", "is_maniskill_id", "make",
           "SingleInstance", "CategoryEnv", "DrawerCategory",
           "DrawerInstance", "FastDrawerEnv", "FastDrawerExpert", "ScriptedExpert"]
