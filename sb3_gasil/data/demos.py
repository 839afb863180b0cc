"""Demonstrations: validated per-instance trajectories, in ManiSkill's ``.h5`` + ``.json`` format.

A file pair ``<name>.h5`` / ``<name>.json`` holds, per episode ``i``, the group
``traj_{i}`` with ``actions (T, A)``, ``terminated (T,)``, ``truncated (T,)``,
``success (T,)`` and ``obs`` (``(T + 1, ...)``: a dataset for state observations,
a group of datasets for dict observations); the ``.json`` lists the episodes
(``episode_id``, ``episode_seed``, ``reset_kwargs``, ``elapsed_steps``,
``success``) and, for this project, the ``instance_id`` of each.

:func:`load_demos` checks everything before it returns anything: a bad file is
refused as a whole with a :class:`DemoFormatError` that names the file, the
episode and the key.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence, Union

import gymnasium as gym
import h5py
import numpy as np

from sb3_gasil.common.errors import DemoFormatError
from sb3_gasil.common.obs import index_obs, stack_obs
from sb3_gasil.common.rollout import expert_actor, run_episode
from sb3_gasil.data.native_obs import NativeLayout, is_native

ObsArray = Union[np.ndarray, dict[str, np.ndarray]]
REQUIRED_KEYS = ("actions", "terminated", "truncated", "obs")
SUCCESS_CUTS = ("first", "whole")
BAD_EPISODE_POLICIES = ("raise", "skip")
SKIP_HINT = (" To load the file's other episodes without it: load_demos(..., on_bad_episode='skip') in Python, "
             "--on-bad-episode skip on the command line, or demos.on_bad_episode: skip in a config.")
NO_OBS_HINT = (" (a file recorded with obs_mode='none' holds env states only: replay it into observations with "
               "`sb3-gasil convert-demos`)")


def _obs_len(obs: ObsArray) -> int:
    if isinstance(obs, dict):
        return len(next(iter(obs.values())))
    return len(obs)


@dataclass(frozen=True)
class Trajectory:
    """One episode: ``T`` actions and ``T + 1`` observations.

    :param obs: observations ``(T + 1, ...)``, an array or a dict of arrays
    :param actions: ``(T, A)`` float32
    :param terminated: ``(T,)`` bool, True where the episode ended by success (no bootstrap)
    :param truncated: ``(T,)`` bool, True where it was cut by a time limit (bootstrap)
    :param success: ``(T,)`` bool
    :param instance_id: the object instance the episode ran on
    :param episode_id: its id in the source file
    """

    obs: ObsArray
    actions: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    success: np.ndarray
    instance_id: int
    episode_id: int = 0
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def is_success(self) -> bool:
        """Whether the episode ended by success (terminated on its last step)."""
        return bool(len(self) > 0 and self.terminated[-1] and self.success[-1])

    def validate(self, source: str = "<memory>") -> None:
        """Raise :class:`DemoFormatError` if the arrays do not form an episode."""
        ep = self.episode_id
        if self.actions.ndim != 2:
            raise DemoFormatError(source, f"expected actions of shape (T, A), got {self.actions.shape}", ep, "actions")
        t = self.actions.shape[0]
        if t == 0:
            raise DemoFormatError(source, "expected at least one step, got an empty episode", ep, "actions")
        for name in ("terminated", "truncated", "success"):
            arr = getattr(self, name)
            if arr.shape != (t,):
                raise DemoFormatError(source, f"expected shape ({t},) to match actions, got {arr.shape}", ep, name)
        if not np.all(np.isfinite(self.actions)):
            raise DemoFormatError(source, "expected finite values, found NaN or inf", ep, "actions")
        items = self.obs.items() if isinstance(self.obs, dict) else [("obs", self.obs)]
        for key, arr in items:
            name = key if key == "obs" else f"obs/{key}"
            if arr.shape[0] != t + 1:
                raise DemoFormatError(source, f"expected {t + 1} observations (T + 1), got {arr.shape[0]}", ep, name)
            if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
                raise DemoFormatError(source, "expected finite values, found NaN or inf", ep, name)
        early = np.flatnonzero(self.terminated[:-1] | self.truncated[:-1])
        if len(early):
            step = int(early[0])
            if self.terminated[step] and not self.success[step]:
                raise DemoFormatError(source, f"episode ends before its last step: terminated at step {step} without "
                                      f"success (ManiSkill's terminated is success or fail: a failure there), and goes "
                                      f"on to step {t - 1}", ep, "terminated")
            raise DemoFormatError(source, f"episode ends before its last step (at step {step} of {t})", ep,
                                  "truncated" if not self.terminated[step] else "terminated")


class DemoDataset:
    """A validated set of trajectories that share one observation and action layout.

    :param trajectories: the episodes
    :param source: where they came from, for error messages
    """

    def __init__(self, trajectories: Sequence[Trajectory], source: str = "<memory>") -> None:
        if len(trajectories) == 0:
            raise DemoFormatError(source, "expected at least one episode, got none")
        self.source = source
        #: the episodes :func:`load_demos` left out (``on_bad_episode="skip"``): ``episode_id``, ``key``, ``reason``
        self.skipped: list[dict[str, Any]] = []
        first = trajectories[0]
        for traj in trajectories:
            traj.validate(source)
            if traj.actions.shape[1] != first.actions.shape[1]:
                raise DemoFormatError(
                    source,
                    f"expected action dimension {first.actions.shape[1]} like episode {first.episode_id}, "
                    f"got {traj.actions.shape[1]}",
                    traj.episode_id,
                    "actions",
                )
            if isinstance(first.obs, dict) != isinstance(traj.obs, dict) or (
                isinstance(first.obs, dict) and set(first.obs) != set(traj.obs)  # type: ignore[arg-type]
            ):
                raise DemoFormatError(source, "observation keys differ from the first episode's", traj.episode_id, "obs")
        self.trajectories = list(trajectories)

    def __len__(self) -> int:
        return len(self.trajectories)

    def __iter__(self):
        return iter(self.trajectories)

    @property
    def action_dim(self) -> int:
        return int(self.trajectories[0].actions.shape[1])

    @property
    def n_transitions(self) -> int:
        return sum(len(t) for t in self.trajectories)

    @property
    def instance_ids(self) -> list[int]:
        return sorted({t.instance_id for t in self.trajectories})

    def by_instance(self) -> dict[int, list[Trajectory]]:
        """The trajectories grouped by instance id."""
        groups: dict[int, list[Trajectory]] = {}
        for traj in self.trajectories:
            groups.setdefault(traj.instance_id, []).append(traj)
        return dict(sorted(groups.items()))

    def check_spaces(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        """Refuse demos whose shapes do not fit an env's spaces, naming the first episode that fails."""
        traj = self.trajectories[0]
        if action_space.shape != (self.action_dim,):
            raise DemoFormatError(
                self.source, f"expected action dimension {action_space.shape}, got ({self.action_dim},)",
                traj.episode_id, "actions",
            )
        if isinstance(observation_space, gym.spaces.Dict):
            if not isinstance(traj.obs, dict):
                raise DemoFormatError(self.source, "expected dict observations, got an array", traj.episode_id, "obs")
            missing = set(observation_space.spaces) - set(traj.obs)
            if missing:
                raise DemoFormatError(
                    self.source, f"expected observation keys {sorted(observation_space.spaces)}, missing {sorted(missing)}",
                    traj.episode_id, "obs",
                )
            for key, sub in observation_space.spaces.items():
                if traj.obs[key].shape[1:] != sub.shape:
                    raise DemoFormatError(
                        self.source, f"expected per-step shape {sub.shape}, got {traj.obs[key].shape[1:]}",
                        traj.episode_id, f"obs/{key}",
                    )
        else:
            if isinstance(traj.obs, dict) or traj.obs.shape[1:] != observation_space.shape:
                got = "a dict" if isinstance(traj.obs, dict) else traj.obs.shape[1:]
                raise DemoFormatError(
                    self.source, f"expected per-step observation shape {observation_space.shape}, got {got}",
                    traj.episode_id, "obs",
                )

    def transitions(self, trajectories: Optional[Iterable[Trajectory]] = None) -> dict[str, Any]:
        """Flatten episodes into transitions: ``obs``, ``next_obs``, ``actions``, ``dones`` (terminated only)."""
        trajs = list(self.trajectories if trajectories is None else trajectories)
        return trajectories_to_transitions(trajs)


def trajectories_to_transitions(trajs: Sequence[Trajectory]) -> dict[str, Any]:
    """Concatenate episodes into ``obs``, ``next_obs``, ``actions``, ``dones`` (terminated only)."""

    def cat(parts: list[ObsArray]) -> ObsArray:
        if isinstance(parts[0], dict):
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}  # type: ignore[index]
        return np.concatenate(parts)  # type: ignore[arg-type]

    return {
        "obs": cat([index_obs(t.obs, slice(0, len(t))) for t in trajs]),
        "next_obs": cat([index_obs(t.obs, slice(1, len(t) + 1)) for t in trajs]),
        "actions": np.concatenate([t.actions for t in trajs]).astype(np.float32),
        "dones": np.concatenate([t.terminated for t in trajs]).astype(np.float32),
    }


# --- files ----------------------------------------------------------------------------
def demos_for(demos: Union[DemoDataset, str, Path], observation_space: gym.Space, action_space: gym.spaces.Box) -> DemoDataset:
    """A dataset (loaded first if given a ``.h5`` path), checked against the spaces of the model that will use it."""
    if isinstance(demos, (str, Path)):
        demos = load_demos(demos)
    demos.check_spaces(observation_space, action_space)
    return demos


def scale_demo_actions(demos: DemoDataset, action_space: gym.spaces.Box) -> DemoDataset:
    """The demonstrations with actions mapped from ``action_space`` to [-1, 1], as SB3's buffers hold them."""
    low, high = action_space.low, action_space.high
    if np.all(low == -1.0) and np.all(high == 1.0):
        return demos
    scaled = [
        Trajectory(t.obs, (2.0 * (t.actions - low) / (high - low) - 1.0).astype(np.float32), t.terminated,
                   t.truncated, t.success, t.instance_id, t.episode_id, t.extra)
        for t in demos
    ]
    return DemoDataset(scaled, source=demos.source)


def clip_demo_actions(demos: DemoDataset, limit: float) -> DemoDataset:
    """The demonstrations with actions (already in the policy's [-1, 1] scale) clipped to ``[-limit, limit]``."""
    if not 0.0 < limit <= 1.0:
        raise ValueError(f"limit: expected a number in (0, 1], got {limit!r}")
    clipped = [
        Trajectory(t.obs, np.clip(t.actions, -limit, limit).astype(np.float32), t.terminated, t.truncated, t.success,
                   t.instance_id, t.episode_id, t.extra)
        for t in demos
    ]
    return DemoDataset(clipped, source=demos.source)


def _json_path(h5_path: Path) -> Path:
    return h5_path.with_suffix(".json")


def _read_array(group: h5py.Group, key: str, source: str, episode: int) -> np.ndarray:
    if key not in group:
        raise DemoFormatError(source, f"expected dataset '{key}', found keys {sorted(group.keys())}", episode, key)
    node = group[key]
    if not isinstance(node, h5py.Dataset):
        raise DemoFormatError(source, "expected a dataset, got a group", episode, key)
    return node[()]


def _read_obs(node: Union[h5py.Group, h5py.Dataset], source: str, episode: int, prefix: str = "obs") -> ObsArray:
    if isinstance(node, h5py.Dataset):
        return node[()]
    out: dict[str, np.ndarray] = {}
    for key in node.keys():
        child = node[key]
        if isinstance(child, h5py.Group):
            raise DemoFormatError(
                source, "expected flat observation groups (one dataset per key), got a nested group",
                episode, f"{prefix}/{key}",
            )
        out[key] = child[()]
    if not out:
        raise DemoFormatError(source, "expected observation datasets, got an empty group" + NO_OBS_HINT, episode, prefix)
    return out


def named_instance(episode: Mapping[str, Any]) -> Optional[int]:
    """The instance id an episode entry of a ``.json`` names (``instance_id`` or ``reset_kwargs.options.instance_id``)."""
    if "instance_id" in episode:
        return int(episode["instance_id"])
    options = (episode.get("reset_kwargs") or {}).get("options") or {}
    if "instance_id" in options:
        return int(options["instance_id"])
    return None


def instance_id_of(episode: Mapping[str, Any], source: str, default: Optional[int]) -> int:
    named = named_instance(episode)
    if named is not None:
        return named
    if default is not None:
        return default
    raise DemoFormatError(
        source, "expected an 'instance_id' (or reset_kwargs.options.instance_id); pass default_instance_id= "
        "to load single-instance demos", int(episode.get("episode_id", -1)), "instance_id",
    )


def check_success_cut(how: str) -> None:
    if how not in SUCCESS_CUTS:
        raise ValueError(f"success_cut: expected one of {SUCCESS_CUTS}, got {how!r}")


def cut_after_success(actions: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, success: np.ndarray,
                       obs: ObsArray, how: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, ObsArray, int]:
    """ManiSkill's end flags, raised on every step from the first success (or time limit) on, as one last step.

    With ``how="first"`` an episode is cut at its first success also where the flags drop after it (the
    success was lost again).

    Returns the arrays and the number of steps cut.
    """
    steps = len(actions)
    if not terminated.shape == truncated.shape == success.shape == (steps,):
        return actions, terminated, truncated, success, obs, 0  # validate() names the key at fault
    ends = np.flatnonzero(terminated | truncated)
    if len(ends) == 0 or ends[0] == steps - 1:
        return actions, terminated, truncated, success, obs, 0
    # A success that the episode loses again (a cube placed at the goal from the start, then moved off it) drops
    # the flags after it; cut at the first success, the flags after it do not matter.
    lost_success = how == "first" and bool(terminated[ends[0]] and success[ends[0]])
    if not lost_success and not np.all((terminated | truncated)[ends[0]:]):
        return actions, terminated, truncated, success, obs, 0  # not ManiSkill's flags: validate() judges it
    end = steps
    if how == "first":
        hits = np.flatnonzero(terminated)
        end = int(hits[0] if len(hits) else ends[0]) + 1
        obs = index_obs(obs, slice(0, end + 1))
        actions, success = actions[:end], success[:end]
    last_terminated = bool(terminated[end - 1])
    terminated, truncated_out = np.zeros(end, bool), np.zeros(end, bool)
    terminated[-1], truncated_out[-1] = last_terminated, bool(truncated[end - 1]) and not last_terminated
    return actions, terminated, truncated_out, success, obs, steps - end


def _read_episode(f: h5py.File, episode: Mapping[str, Any], src: str, json_src: str, native: Optional[NativeLayout],
                  success_cut: str, default_instance_id: Optional[int]) -> Trajectory:
    """One episode of an open demo file, cut and validated; a fault raises :class:`DemoFormatError` naming it."""
    eid = int(episode["episode_id"])
    name = f"traj_{eid}"
    if name not in f:
        raise DemoFormatError(src, f"expected group '{name}' listed in the .json, not in the .h5", eid, name)
    group = f[name]
    for key in REQUIRED_KEYS:
        if key not in group:
            hint = NO_OBS_HINT if key == "obs" and "env_states" in group else ""
            raise DemoFormatError(src, f"expected key '{key}', found {sorted(group.keys())}{hint}", eid, key)
    actions = _read_array(group, "actions", src, eid)
    terminated = _read_array(group, "terminated", src, eid).astype(bool)
    truncated = _read_array(group, "truncated", src, eid).astype(bool)
    success = _read_array(group, "success", src, eid).astype(bool) if "success" in group else terminated.copy()
    obs = (native or NativeLayout()).read(group["obs"], src, eid) if is_native(group["obs"]) else \
        _read_obs(group["obs"], src, eid)
    actions, terminated, truncated, success, obs, cut = cut_after_success(
        actions, terminated, truncated, success, obs, success_cut)
    traj = Trajectory(
        obs=obs,
        actions=np.asarray(actions, dtype=np.float32),
        terminated=terminated,
        truncated=truncated,
        success=success,
        instance_id=instance_id_of(episode, src, default_instance_id),
        episode_id=eid,
        extra={"episode_seed": episode.get("episode_seed")},
    )
    traj.validate(src)
    steps = episode.get("elapsed_steps")
    if steps is not None and int(steps) != len(traj) + cut:
        raise DemoFormatError(json_src, f"expected elapsed_steps to equal the {len(traj)} actions in the .h5, got {steps}",
                              eid, "elapsed_steps")
    return traj


def load_demos(
    path: Union[str, Path],
    default_instance_id: Optional[int] = None,
    native: Optional[NativeLayout] = None,
    success_cut: str = "first",
    max_episode_steps: Optional[int] = None,
    on_bad_episode: str = "raise",
) -> DemoDataset:
    """Read a ManiSkill-format demo file pair, with its observations, into a :class:`DemoDataset`.

    Observations may be in the project's layout or in ManiSkill's own nested one
    (``obs/agent``, ``obs/extra``, ``obs/pointcloud/{xyzw,rgb,segmentation}``, as
    ``replay_trajectory -o pointcloud`` writes), which ``native`` maps.

    ManiSkill's envs keep running after success, so its files flag ``terminated`` on
    every step from the first success on. ``success_cut="first"`` ends each such
    episode at its first terminated step (the success the project's envs end on);
    ``"whole"`` keeps every step and counts only the last one as terminal. Episodes
    that terminate on their last step only (the project's files) are the same either way.

    ManiSkill's ``terminated`` is success *or failure*. A step flagged terminated without success is a
    failure: an episode whose flags rise there and fall again later (a failure the recording went on
    past, as ManiSkill's motion planner's replays can hold) is refused, naming the step; with
    ``on_bad_episode="skip"`` it is left out and the others load.

    Files of a task with no category of instances (ManiSkill's ``PushCube-v1``, ...:
    :func:`sb3_gasil.envs.has_instances` of the file's ``env_info.env_id`` is False) whose
    episodes name no instance load as instance ``0`` without ``default_instance_id``.
    An episode longer than the env's time limit (``max_episode_steps``, else the file's
    ``env_info.max_episode_steps``) is kept, with a warning that names the lengths and the limit:
    a policy that acts as the demos do would be cut off there before it succeeds.

    :param path: the ``.h5`` file; its ``.json`` must lie beside it
    :param default_instance_id: instance id for episodes that name none (ManiSkill's own demos of a
        category-like task); single-instance tasks get ``0`` without it (above)
    :param native: how ManiSkill's nested observations become the project's (default:
        ``NativeLayout()``: 1200 points, no task masks)
    :param success_cut: ``"first"`` or ``"whole"`` (above)
    :param max_episode_steps: the time limit of the env the demos will train (default: the file's
        ``env_info.max_episode_steps``); longer episodes are warned about
    :param on_bad_episode: what an episode that cannot be used does: ``"raise"`` (the default) refuses the file;
        ``"skip"`` leaves that episode out and loads the others. Each skipped episode is named, with why, in one
        warning and in the dataset's ``skipped`` list (``episode_id``, ``key``, ``reason``). A fault of the file
        itself (unreadable, no episode list) raises either way, and so does a file whose every episode is bad.
    :return: every episode of the file, validated (``dataset.skipped``: those left out)
    :raises DemoFormatError: for any fault, naming the file, episode and key; nothing is returned then
    :raises FileNotFoundError: if either file is missing
    """
    check_success_cut(success_cut)
    if on_bad_episode not in BAD_EPISODE_POLICIES:
        raise ValueError(f"on_bad_episode: expected one of {BAD_EPISODE_POLICIES}, got {on_bad_episode!r}")
    h5_path = Path(path)
    json_path = _json_path(h5_path)
    for p in (h5_path, json_path):
        if not p.is_file():
            raise FileNotFoundError(f"demo file not found: {p}")
    src = str(h5_path)
    try:
        meta = json.loads(json_path.read_text())
    except json.JSONDecodeError as err:
        raise DemoFormatError(str(json_path), f"expected valid JSON, got a parse error: {err}") from err
    episodes = meta.get("episodes")
    if not isinstance(episodes, list) or not episodes:
        raise DemoFormatError(str(json_path), "expected a non-empty 'episodes' list", key="episodes")

    env_info = meta.get("env_info") or {}
    if default_instance_id is None:
        default_instance_id = single_instance_default(episodes, env_info)
    trajectories = []
    try:
        f = h5py.File(h5_path, "r")
    except OSError as err:
        raise DemoFormatError(src, f"expected an HDF5 file, could not open it: {err}") from err
    skipped: list[dict[str, Any]] = []
    with f:
        for episode in episodes:
            if "episode_id" not in episode:
                raise DemoFormatError(str(json_path), "expected 'episode_id' in every episode entry", key="episode_id")
            try:
                trajectories.append(_read_episode(f, episode, src, str(json_path), native, success_cut,
                                                  default_instance_id))
            except DemoFormatError as err:
                if err.episode is None:
                    raise
                if on_bad_episode == "raise":
                    raise DemoFormatError(err.source, err.detail + "." + SKIP_HINT, err.episode, err.key) from None
                skipped.append({"episode_id": err.episode, "key": err.key, "reason": err.detail})
    if skipped:
        listed = "; ".join(f"episode {s['episode_id']} ({s['key']}): {s['reason']}" for s in skipped)
        if not trajectories:
            raise DemoFormatError(src, f"every episode is bad, none is left to load: {listed}")
        warnings.warn(f"{src}: skipped {len(skipped)} of {len(episodes)} episodes (on_bad_episode='skip'): {listed}",
                      stacklevel=2)
    dataset = DemoDataset(trajectories, source=src)
    dataset.env_info = env_info  # type: ignore[attr-defined]
    dataset.skipped = skipped
    limit = max_episode_steps if max_episode_steps is not None else env_info.get("max_episode_steps")
    if limit is not None:
        warn_if_longer_than(dataset, int(limit), "max_episode_steps" if max_episode_steps is not None
                            else "the file's env_info.max_episode_steps")
    return dataset


def single_instance_default(episodes: Sequence[Mapping[str, Any]], env_info: Mapping[str, Any]) -> Optional[int]:
    """``0`` when no episode names an instance and the file's env (``env_info.env_id``) is a single task with no
    category of instances; else ``None`` (episodes that name none are then an error)."""
    from sb3_gasil.envs import SINGLE_INSTANCE_ID, has_instances

    if any(named_instance(ep) is not None for ep in episodes):
        return None
    env_id = env_info.get("env_id")
    return SINGLE_INSTANCE_ID if isinstance(env_id, str) and not has_instances(env_id) else None


def warn_if_longer_than(dataset: DemoDataset, limit: int, where: str) -> None:
    """Warn when episodes need more steps than the time limit ``limit`` (named by ``where``) of the env they are
    for: the steps up to the first success (the whole episode where it never succeeds)."""

    def needed(traj: Trajectory) -> int:
        hits = np.flatnonzero(traj.success)
        return int(hits[0]) + 1 if len(hits) else len(traj)

    long = [(t.episode_id, needed(t)) for t in dataset if needed(t) > limit]
    if not long:
        return
    lengths = ", ".join(f"episode {eid}: {n}" for eid, n in long[:10]) + (" ..." if len(long) > 10 else "")
    warnings.warn(
        f"{dataset.source}: {len(long)} of {len(dataset)} demos are longer than the env's time limit of {limit} steps "
        f"({where}): {lengths} steps. Under that limit a policy that acts as they do is cut off before it succeeds "
        f"(a file recorded under that limit flags them truncated from there on, and load_demos keeps each episode "
        f"up to its first success); make the env with a longer limit (max_episode_steps=...), and pass the same "
        f"max_episode_steps= to load_demos to check the demos against it",
        stacklevel=3,
    )


def save_demos(dataset: Union[DemoDataset, Sequence[Trajectory]], path: Union[str, Path], env_info: Optional[dict] = None) -> Path:
    """Write trajectories as a ManiSkill-format ``.h5`` + ``.json`` pair.

    The files are written under temporary names and moved into place at the end,
    so an interrupted write never leaves a half file behind.

    :return: the ``.h5`` path
    """
    trajs = list(dataset)
    h5_path = Path(path)
    h5_path.parent.mkdir(parents=True, exist_ok=True)
    tmp_h5 = h5_path.with_suffix(".h5.partial")
    tmp_json = h5_path.with_suffix(".json.partial")
    try:
        episodes = []
        with h5py.File(tmp_h5, "w") as f:
            for i, traj in enumerate(trajs):
                g = f.create_group(f"traj_{i}")
                g.create_dataset("actions", data=traj.actions.astype(np.float32))
                g.create_dataset("terminated", data=traj.terminated.astype(bool))
                g.create_dataset("truncated", data=traj.truncated.astype(bool))
                g.create_dataset("success", data=traj.success.astype(bool))
                if isinstance(traj.obs, dict):
                    og = g.create_group("obs")
                    for key, arr in traj.obs.items():
                        og.create_dataset(key, data=arr, compression="gzip", compression_opts=4)
                else:
                    g.create_dataset("obs", data=traj.obs)
                seed = traj.extra.get("episode_seed")
                episodes.append(
                    {
                        "episode_id": i,
                        "episode_seed": seed,
                        "instance_id": int(traj.instance_id),
                        "reset_kwargs": {"seed": seed, "options": {"instance_id": int(traj.instance_id)}},
                        "control_mode": (env_info or {}).get("env_kwargs", {}).get("control_mode"),
                        "elapsed_steps": len(traj),
                        "success": bool(traj.is_success),
                    }
                )
        tmp_json.write_text(json.dumps({"env_info": env_info or {}, "episodes": episodes}, indent=1))
        for tmp in (tmp_h5, tmp_json):
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        tmp_h5.replace(h5_path)
        tmp_json.replace(_json_path(h5_path))
    except BaseException:
        # A full disk (or a Ctrl-C) leaves neither a partial file nor one under the final names.
        for tmp in (tmp_h5, tmp_json):
            tmp.unlink(missing_ok=True)
        raise
    return h5_path


# --- recording an expert ----------------------------------------------------------------
def _execution_noise(noise: Union[float, Sequence[float]], space: gym.Space) -> Optional[np.ndarray]:
    """``noise`` as one standard deviation per action dimension, ``None`` for no noise; a ``ValueError`` else."""
    arr = np.asarray(noise, dtype=np.float64)
    dim = int(np.prod(space.shape)) if space.shape else 0
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != dim):
        raise ValueError(f"execution_noise: expected one number or {dim} (one per action dimension), got {noise!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"execution_noise: expected standard deviations >= 0, got {noise!r}")
    if not np.any(arr > 0):
        return None
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"execution_noise: needs a Box action space, got {space}")
    return np.broadcast_to(arr, space.shape).astype(np.float32)


def _noisy(expert: Any, noise: np.ndarray, space: Any, labels: list[np.ndarray],
           episode_seed: int) -> Callable[[Any], np.ndarray]:
    """The expert's action as the label (appended to ``labels``), the action plus seeded noise as the step
    (``space``: the Box :func:`_execution_noise` checked)."""
    rng = np.random.default_rng(episode_seed)

    def act(obs: Any) -> np.ndarray:
        action = np.asarray(expert.act(), np.float32)
        labels.append(action)
        return np.clip(action + rng.normal(size=action.shape) * noise, space.low, space.high).astype(np.float32)

    return act


def record_expert_demos(
    env: gym.Env,
    episodes_per_instance: int,
    split: str = "train",
    seed: int = 0,
    max_attempts_per_episode: int = 5,
    progress: Optional[Callable[[int, int], None]] = None,
    instance_ids: Optional[Sequence[int]] = None,
    execution_noise: Union[float, Sequence[float]] = 0.0,
) -> DemoDataset:
    """Run the env's scripted expert and keep its successful episodes.

    With ``execution_noise`` the env is stepped with the expert's action plus Gaussian noise (clipped to the
    action box) while the demo keeps the expert's own action as its label: the episodes wander off the
    expert's narrow path and show how the expert comes back to it, the states a policy that imitates it
    reaches once its own small errors add up (noise injection into the demonstrator, "DART"). A demo's
    next state is then the noisy action's, not its label's.

    :param env: a project env (``env.unwrapped`` offers ``instance_ids`` and ``make_expert``),
        wrapped in a time limit
    :param episodes_per_instance: successful episodes wanted per instance
    :param split: which instances
    :param seed: seeds episode ``k`` of the run with ``seed + k``
    :param max_attempts_per_episode: failed tries allowed per wanted episode before giving up on it
    :param progress: called with (episodes done, episodes wanted)
    :param instance_ids: only these instances (default: every instance of ``split``)
    :param execution_noise: standard deviation of the noise added to each executed action: one number, or one
        per action dimension (0 for a dimension to keep clean, say a gripper's); episode ``k``'s noise is
        seeded with its episode seed
    """
    noise = _execution_noise(execution_noise, env.action_space)
    base = env.unwrapped
    if not callable(getattr(base, "make_expert", None)):
        raise TypeError(f"{type(base).__name__} has no scripted expert (no make_expert()): record demos another way "
                        "(for ManiSkill's own tasks, its motion planner; see the docs' ManiSkill tasks page) and load them")
    ids = list(instance_ids) if instance_ids is not None else list(env.get_wrapper_attr("instance_ids")(split))
    expert = base.make_expert()  # type: ignore[attr-defined]
    trajs: list[Trajectory] = []
    wanted = len(ids) * episodes_per_instance
    episode_seed = seed
    for iid in ids:
        got, tries = 0, 0
        while got < episodes_per_instance and tries < episodes_per_instance * max_attempts_per_episode:
            tries += 1
            labels: list[np.ndarray] = []
            act = expert_actor(expert) if noise is None else _noisy(expert, noise, env.action_space, labels, episode_seed)
            ep = run_episode(env, act, instance_id=iid, seed=episode_seed, on_reset=expert.reset, keep=True)
            traj = Trajectory(
                obs=stack_obs(ep.observations), actions=np.stack(labels if noise is not None else ep.actions), terminated=np.array(ep.terminated),
                truncated=np.array(ep.truncated), success=np.array(ep.successes), instance_id=iid,
                episode_id=len(trajs), extra={"episode_seed": episode_seed},
            )
            episode_seed += 1
            if traj.is_success:
                trajs.append(traj)
                got += 1
                if progress is not None:
                    progress(len(trajs), wanted)
    return DemoDataset(trajs)
