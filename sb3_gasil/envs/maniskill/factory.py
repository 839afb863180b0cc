"""A ManiSkill task as an env for Stable-Baselines3: :func:`make_env` builds the chain, :class:`SB3Adapter` ends it."""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch
from mani_skill.utils.registration import REGISTERED_ENVS
from mani_skill.utils.wrappers.flatten import FlattenActionSpaceWrapper
from mani_skill.utils.wrappers.record import RecordEpisode

import sb3_gasil.envs.maniskill.bimanual  # noqa: F401  (registers the GASIL tasks)
import sb3_gasil.envs.maniskill.cabinet  # noqa: F401
from sb3_gasil.common.point_sampling import BALANCED, check_sampling
from sb3_gasil.envs.maniskill.base import MOBILE, CategoryTaskEnv
from sb3_gasil.envs.maniskill.pointcloud import SOURCES, WORLD, PointCloudObservationWrapper, check_origin

OBS_MODES = ("pointcloud", "state")


class SB3Adapter(gym.Wrapper):
    """One ManiSkill env as a plain gymnasium env: numpy observations, float rewards, bool flags, numpy infos."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        base: Any = env.unwrapped
        if base.num_envs != 1:
            raise ValueError(f"SB3Adapter drives one env; got num_envs={base.num_envs} (use SB3's vec envs for several)")
        self.observation_space = env.get_wrapper_attr("single_observation_space")
        self.action_space = env.get_wrapper_attr("single_action_space")

    @staticmethod
    def _unbatch(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: SB3Adapter._unbatch(v) for k, v in x.items()}
        if isinstance(x, torch.Tensor):
            x = x.detach().cpu().numpy()
        if isinstance(x, np.ndarray) and x.ndim >= 1 and x.shape[0] == 1:
            x = x[0]
        if isinstance(x, np.generic) or (isinstance(x, np.ndarray) and x.ndim == 0):
            return x.item()
        return x

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._unbatch(obs), self._unbatch(info)

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action, dtype=np.float32)[None])
        u = self._unbatch
        return u(obs), float(u(reward)), bool(u(terminated)), bool(u(truncated)), u(info)

    def render(self) -> Any:
        frame = self.env.render()
        return self._unbatch(frame) if frame is not None else None


def task_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with the robot named: for the project's tasks ``robot`` is set to the robot it resolves to
    (``"mobile"``, the default, becomes the task's mobile robot), so that a file ``RecordEpisode`` writes (it keeps
    the ``gym.make`` arguments) says which robot made it, whatever the default is when it is read back.

    :raises ValueError: for a robot the task does not have
    """
    spec = REGISTERED_ENVS.get(env_id)
    cls = getattr(spec, "cls", None)
    if isinstance(cls, type) and issubclass(cls, CategoryTaskEnv):
        return {**env_kwargs, "robot": cls.resolve_robot(env_kwargs.get("robot", MOBILE))}
    return env_kwargs


def make_batched_env(env_id: str, num_envs: int, source: str, n_points: int, obs_mode: str, pointcloud_seed: int,
                     sampling: str = BALANCED, point_origin: str = WORLD, robot_velocities: bool = True,
                     robot_fingers: bool = True, **env_kwargs: Any) -> gym.Env:
    """``gym.make(env_id)`` with ``num_envs`` scenes -> (flattened actions for several arms) ->
    :class:`PointCloudObservationWrapper` (not for ``obs_mode="state"``), batched tensors in and out.

    ``sampling`` is the wrapper's point-sampling rule (:mod:`sb3_gasil.common.point_sampling`), ``point_origin`` its
    ``origin`` (``"world"``, ``"tcp"`` or ``"robot"``), ``robot_velocities`` its ``velocities``, ``robot_fingers``
    its ``fingers``."""
    check_sampling(sampling)
    check_origin(point_origin)
    sim_obs_mode = "state" if obs_mode == "state" else ("pointcloud" if source == "camera" else "none")
    env = gym.make(env_id, obs_mode=sim_obs_mode, num_envs=num_envs, **task_env_kwargs(env_id, env_kwargs))
    if isinstance(env.unwrapped.single_action_space, gym.spaces.Dict):  # type: ignore[attr-defined]
        env = FlattenActionSpaceWrapper(env)
    if obs_mode == "pointcloud":
        env = PointCloudObservationWrapper(env, source=source, n_points=n_points, seed=pointcloud_seed, sampling=sampling,
                                           origin=point_origin, velocities=robot_velocities, fingers=robot_fingers)
    return env


def make_env(env_id: str, source: str = "mesh", n_points: int = 1200, record_dir: Optional[str] = None,
             trajectory_name: Optional[str] = None, pointcloud_seed: int = 0, obs_mode: str = "pointcloud",
             sampling: str = BALANCED, point_origin: str = WORLD, robot_velocities: bool = True,
             robot_fingers: bool = True, **env_kwargs: Any) -> gym.Env:
    """A ManiSkill task with point-cloud (or flat privileged-state) observations, ready for Stable-Baselines3.

    Chain: :func:`make_batched_env` with one scene -> (``RecordEpisode`` when ``record_dir`` is given)
    -> :class:`SB3Adapter`.

    :param env_id: a registered ManiSkill env (the project's ``GASIL-*`` tasks, or ManiSkill's own)
    :param source: ``"camera"`` or ``"mesh"``
    :param n_points: points per observation
    :param sampling: which points are kept: ``"balanced"`` (the default: 2/3 of them on the task masks, each mask
        at least ceil(N / 24)) or ``"area"`` (the earlier uniform draw, by surface area for the mesh source), see
        :mod:`sb3_gasil.common.point_sampling`
    :param point_origin: ``"world"`` (the default: points in the world frame), ``"tcp"`` (each point minus the
        gripper's TCP position, the mean of the TCPs for two arms; the axes stay the world's) or ``"robot"`` (from
        the TCP along the robot base's heading axes, and the state in the base's frame: what a mobile robot's
        actions are taken in; :mod:`~sb3_gasil.envs.maniskill.frames`)
    :param robot_velocities: the point-cloud observation's ``state`` holds the joint velocities (the default);
        ``False`` leaves them out (joint positions and TCP poses, plus a task's goal), so that a policy cannot
        copy its own last motion from them (docs/pointcloud_sampling.md, "The copycat")
    :param robot_fingers: the ``state`` holds the gripper's finger joints (the default); ``False`` leaves them out
        (in demos the fingers move only once the gripper is told to close, so a policy can take a finger's first
        twitch for that order)
    :param obs_mode: ``"pointcloud"`` (the project's layout) or ``"state"``: ManiSkill's flat state
        vector (robot qpos, qvel, TCP pose and the task's privileged extras: for the cabinets the
        target part's pose, the handle position, the TCP-to-handle vector and the open fraction),
        the CPU-sized check that a task can be learned without the point-cloud network
    :param record_dir: write every episode to ``<record_dir>/<trajectory_name>.h5/.json`` with ManiSkill's RecordEpisode
    :param env_kwargs: passed to ``gym.make`` (``robot``, ``split``, ``instance_ids``, ``reward_mode``, ...); the
        project's tasks take ``robot="mobile"`` (the default: Fetch for the cabinets, the dual-arm mobile Panda
        for the chair and the bucket) or ``robot="panda_fixed"`` (the fixed Panda, or two)
    """
    if source not in SOURCES:
        raise ValueError(f"source: expected one of {SOURCES}, got {source!r}")
    if obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode: expected one of {OBS_MODES}, got {obs_mode!r}")
    env_kwargs.setdefault("sim_backend", "physx_cpu")
    env = make_batched_env(env_id, 1, source, n_points, obs_mode, pointcloud_seed, sampling, point_origin,
                           robot_velocities, robot_fingers, **env_kwargs)
    if record_dir is not None:
        env = RecordEpisode(
            env, output_dir=record_dir, save_trajectory=True, trajectory_name=trajectory_name, save_video=False,
            save_on_reset=False, record_reward=True, source_type="scripted_expert",
            source_desc="sb3_gasil scripted expert reading privileged state",
        )
    return SB3Adapter(env)
