"""ManiSkill trajectory files without observations, replayed into the project's demo layout.

ManiSkill's motion planners, its RL baselines' recordings and any env run with
``obs_mode="none"`` under ``RecordEpisode`` keep ``env_states`` and actions only.
:func:`convert_demos` restores each recorded state in an env made by
:func:`~sb3_gasil.envs.maniskill.make_env` (the same task and control mode, the
project's point-cloud wrapper on top), takes the observation there, and writes the
project's ``.h5`` + ``.json`` pair (:func:`sb3_gasil.data.demos.save_demos`). This is
how demos of ManiSkill's own asset-based tasks come in.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Optional, Union

import h5py
import numpy as np

from sb3_gasil.common.obs import stack_obs
from sb3_gasil.data.demos import (
    DemoDataset,
    DemoFormatError,
    Trajectory,
    check_success_cut,
    cut_after_success,
    instance_id_of,
    save_demos,
)
from sb3_gasil.envs.maniskill.factory import SB3Adapter, make_env
from sb3_gasil.envs.single_instance import SINGLE_INSTANCE_ID


def _observation_wrapper(env: Any) -> Any:
    from sb3_gasil.envs.maniskill.pointcloud import PointCloudObservationWrapper

    cur = env
    while cur is not None and not isinstance(cur, PointCloudObservationWrapper):
        cur = getattr(cur, "env", None)
    return cur


def convert_demos(
    traj_path: Union[str, Path],
    out: Union[str, Path],
    env_id: Optional[str] = None,
    source: str = "mesh",
    n_points: int = 1200,
    default_instance_id: Optional[int] = None,
    success_cut: str = "first",
    progress: Optional[Callable[[int, int], None]] = None,
    **env_kwargs: Any,
) -> Path:
    """Replay ``traj_path`` (with ``env_states``) through the project's observation wrapper into ``out``.

    Each recorded env state is restored and observed; the actions are copied as recorded, so the
    demos keep the file's control mode (for another one, replay the file with ManiSkill's
    ``python -m mani_skill.trajectory.replay_trajectory -c <control mode> --save-traj`` first).
    Episodes that name no instance on a task with no category of instances get instance ``0``.

    :param traj_path: a ManiSkill ``.h5`` trajectory file; its ``.json`` must lie beside it
    :param out: the project's ``.h5`` to write (``.json`` beside it)
    :param env_id: the task (default: the file's ``env_info.env_id``)
    :param source: point source, ``"mesh"`` or ``"camera"``
    :param n_points: points per observation
    :param default_instance_id: instance id for episodes that name none (default for a single task: ``0``)
    :param success_cut: as :func:`sb3_gasil.data.demos.load_demos`
    :param env_kwargs: extra ``gym.make`` arguments; the file's ``control_mode`` and ``robot`` are used unless given
    :return: the written ``.h5`` path
    :raises DemoFormatError: naming the file, episode and key, before anything is written
    """
    from mani_skill.trajectory.utils import dict_to_list_of_dicts

    check_success_cut(success_cut)
    traj_path = Path(traj_path)
    meta_path = traj_path.with_suffix(".json")
    for p in (traj_path, meta_path):
        if not p.is_file():
            raise FileNotFoundError(f"trajectory file not found: {p}")
    meta = json.loads(meta_path.read_text())
    info = meta.get("env_info") or {}
    env_id = env_id or info.get("env_id")
    if not env_id:
        raise DemoFormatError(str(meta_path), "expected env_info.env_id (or pass env_id=)", key="env_info")
    recorded = info.get("env_kwargs") or {}
    asked = env_kwargs.get("control_mode")
    if asked is not None and recorded.get("control_mode") not in (None, asked):
        raise ValueError(
            f"control_mode: expected the file's {recorded['control_mode']!r} (its actions are copied as recorded), got "
            f"{asked!r}; convert the actions first: python -m mani_skill.trajectory.replay_trajectory --traj-path "
            f"{traj_path} -c {asked} --save-traj")
    for key in ("control_mode", "robot"):
        if recorded.get(key) is not None:
            env_kwargs.setdefault(key, recorded[key])
    env = make_env(env_id, source=source, n_points=n_points, **env_kwargs)
    action_dim = int(np.prod(env.action_space.shape or (0,)))
    wrapper = _observation_wrapper(env)
    base: Any = env.unwrapped  # the ManiSkill task: set_state_dict, get_obs
    if default_instance_id is None and not callable(getattr(base, "instance_ids", None)):
        default_instance_id = SINGLE_INSTANCE_ID  # a single task (no category): its one instance
    episodes = meta.get("episodes") or []
    trajs: list[Trajectory] = []
    try:
        with h5py.File(traj_path, "r") as f:
            for k, episode in enumerate(episodes):
                eid = int(episode["episode_id"])
                group = f.get(f"traj_{eid}")
                if group is None or "env_states" not in group:
                    raise DemoFormatError(str(traj_path), "expected env states to replay (record with "
                                          "RecordEpisode(save_trajectory=True))", eid, f"traj_{eid}/env_states")
                actions = np.asarray(group["actions"][()], np.float32)
                if actions.ndim != 2 or actions.shape[1] != action_dim:
                    # a file that names no robot (written before "mobile" became the default, or by hand), replayed
                    # on another robot than the one that made it: its states would not fit either
                    robot = getattr(base, "robot_name", None)
                    hint = f" (the env's robot is {robot!r}: pass robot= as the file was recorded)" if robot else ""
                    raise DemoFormatError(str(traj_path), f"expected actions of dimension {action_dim}, got shape "
                                          f"{actions.shape}{hint}", eid, f"traj_{eid}/actions")
                reset = episode.get("reset_kwargs") or {}
                env.reset(seed=reset.get("seed", episode.get("episode_seed")), options=reset.get("options"))
                frames = []
                for state in dict_to_list_of_dicts(group["env_states"]):
                    base.set_state_dict(state)
                    frames.append(SB3Adapter._unbatch(wrapper.observation(base.get_obs()) if wrapper else base.get_obs()))
                terminated, truncated = group["terminated"][()].astype(bool), group["truncated"][()].astype(bool)
                success = group["success"][()].astype(bool) if "success" in group else terminated.copy()
                actions, terminated, truncated, success, obs, _ = cut_after_success(
                    actions, terminated, truncated, success, stack_obs(frames), success_cut)
                traj = Trajectory(obs=obs, actions=actions, terminated=terminated, truncated=truncated, success=success,
                                  instance_id=instance_id_of(episode, str(meta_path), default_instance_id),
                                  episode_id=eid, extra={"episode_seed": episode.get("episode_seed")})
                traj.validate(str(traj_path))
                trajs.append(traj)
                if progress is not None:
                    progress(k + 1, len(episodes))
    finally:
        env.close()
    env_info = {"env_id": env_id, "env_kwargs": {"source": source, "n_points": n_points, **env_kwargs},
                "converted_from": str(traj_path)}
    return save_demos(DemoDataset(trajs, source=str(traj_path)), out, env_info)
