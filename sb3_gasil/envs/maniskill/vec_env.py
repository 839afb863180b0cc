"""N parallel ManiSkill scenes (one batched env, e.g. ``sim_backend="physx_cuda"``) as one SB3 VecEnv of N envs.

ManiSkill's GPU simulation steps every scene in one call and returns batched tensors.
:class:`ManiSkillVecEnv` hands them to Stable-Baselines3 as a ``VecEnv``: numpy arrays
(dict observations included), one info dict per env with ``success``, ``instance_id``,
``TimeLimit.truncated``, SB3's ``terminal_observation`` and a Monitor-style ``episode``
entry, and auto-reset of the finished scenes only (``options={"env_idx": ...}``).
ManiSkill's own ``ManiSkillSB3VectorEnv`` handles flat observations only and reports
whole-batch episode statistics in every info; this one keeps SB3's per-env contract,
which the GAIL buffers and the self-imitation callback read.

:func:`make_vec_env` builds it over the project's point-cloud (or state) chain.
"""

from __future__ import annotations

import time
from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_gasil.envs.maniskill.factory import make_batched_env


def _to_numpy(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _to_numpy(v) for k, v in x.items()}
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _index(x: Any, i: int) -> Any:
    if isinstance(x, dict):
        return {k: _index(v, i) for k, v in x.items()}
    return x[i].copy()


def _assign(dst: Any, src: Any, idx: np.ndarray) -> None:
    if isinstance(dst, dict):
        for k in dst:
            _assign(dst[k], src[k], idx)
    else:
        dst[idx] = src[idx]


class ManiSkillVecEnv(VecEnv):
    """A batched ManiSkill env (``num_envs`` scenes) as an SB3 ``VecEnv``.

    :param env: the batched env: ``reset(seed=, options=)`` and ``step(actions)`` with leading
        dimension ``num_envs``, ``single_observation_space`` / ``single_action_space``
        (ManiSkill's envs and the project's point-cloud wrapper have them)
    :param success_key: the info key that flags success
    """

    def __init__(self, env: gym.Env, success_key: str = "success") -> None:
        self.env = env
        n = int(env.unwrapped.num_envs)  # type: ignore[attr-defined]
        super().__init__(n, env.get_wrapper_attr("single_observation_space"), env.get_wrapper_attr("single_action_space"))
        self.success_key = success_key
        self._seed: Optional[int] = None
        self._actions: Optional[np.ndarray] = None
        self._returns = np.zeros(n, dtype=np.float64)
        self._lengths = np.zeros(n, dtype=np.int64)
        self._t0 = time.time()

    def seed(self, seed: Optional[int] = None) -> Sequence[Optional[int]]:  # type: ignore[override]
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        obs, info = self.env.reset(seed=self._seed)
        self._seed = None
        self._returns[:] = 0
        self._lengths[:] = 0
        self.reset_infos = self._per_env_infos(_to_numpy(info))
        return _to_numpy(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32)

    def _per_env_infos(self, info: dict[str, Any]) -> list[dict[str, Any]]:
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for key, value in info.items():
            arr = np.asarray(value) if not isinstance(value, dict) else None
            if arr is None or arr.ndim == 0 or arr.shape[0] != self.num_envs:
                continue  # scalars and nested dicts are batch-wide bookkeeping
            for i in range(self.num_envs):
                item = arr[i]
                infos[i][key] = item.item() if np.ndim(item) == 0 else item
        return infos

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async first"
        obs_t, rew_t, term_t, trunc_t, info_t = self.env.step(torch.as_tensor(self._actions))
        obs = _to_numpy(obs_t)
        rewards = _to_numpy(rew_t).astype(np.float32).reshape(self.num_envs)
        terminated = _to_numpy(term_t).astype(bool).reshape(self.num_envs)
        truncated = _to_numpy(trunc_t).astype(bool).reshape(self.num_envs)
        infos = self._per_env_infos(_to_numpy(info_t))
        self._returns += rewards
        self._lengths += 1
        dones = terminated | truncated
        for i in np.flatnonzero(dones):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos[i]["terminal_observation"] = _index(obs, int(i))
            infos[i]["episode"] = {"r": float(self._returns[i]), "l": int(self._lengths[i]),
                                   "t": round(time.time() - self._t0, 6)}
            if self.success_key in infos[i]:
                infos[i]["is_success"] = bool(infos[i][self.success_key])
        if dones.any():
            idx = np.flatnonzero(dones)
            new_obs, new_info = self.env.reset(options={"env_idx": torch.as_tensor(idx)})
            _assign(obs, _to_numpy(new_obs), idx)
            fresh = self._per_env_infos(_to_numpy(new_info))
            for i in idx:
                self.reset_infos[i] = fresh[i]
            self._returns[idx] = 0
            self._lengths[idx] = 0
        return obs, rewards, dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = self.env.get_wrapper_attr(attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env.unwrapped, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        result = getattr(self.env.unwrapped, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        wrapped = False
        env: Any = self.env
        while isinstance(env, gym.Wrapper):
            wrapped = wrapped or isinstance(env, wrapper_class)
            env = env.env
        return [wrapped for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        frame = self.env.render()
        frames = _to_numpy(frame) if frame is not None else None
        return [None if frames is None else frames[i] for i in range(self.num_envs)]


def make_vec_env(env_id: str, num_envs: int, source: str = "mesh", n_points: int = 1200, obs_mode: str = "pointcloud",
                 sim_backend: str = "physx_cuda", pointcloud_seed: int = 0, sampling: str = "balanced",
                 point_origin: str = "world", robot_velocities: bool = True, robot_fingers: bool = True,
                 **env_kwargs: Any) -> ManiSkillVecEnv:
    """``num_envs`` scenes of ``env_id`` in one batched simulation, as one SB3 VecEnv.

    Each scene holds its own instance (drawn at build, kept for the run: ``reconfiguration_freq=0``).
    Needs ManiSkill's GPU backend for ``num_envs > 1``. ``sampling`` picks the point-sampling rule
    (:mod:`sb3_gasil.common.point_sampling`), ``point_origin`` where the points are measured from (``"world"``, ``"tcp"``,
    ``"robot"``), ``robot_velocities`` and ``robot_fingers`` whether the state holds the joint velocities and the
    finger joints.
    """
    env = make_batched_env(env_id, num_envs, source, n_points, obs_mode, pointcloud_seed, sampling, point_origin,
                           robot_velocities, robot_fingers, sim_backend=sim_backend, **env_kwargs)
    return ManiSkillVecEnv(env)
