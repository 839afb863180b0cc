"""ManiSkill's own observation layout in demo files, read into the project's layout.

ManiSkill's ``replay_trajectory -o pointcloud`` (and ``RecordEpisode`` on a
``pointcloud`` env) writes nested groups per episode::

    obs/agent/{qpos, qvel, ...}                    robot state
    obs/extra/{tcp_pose, goal_pos, ...}            task extras
    obs/pointcloud/xyzw   (T+1, N, 4) float32      w = 1 for a valid point
    obs/pointcloud/rgb    (T+1, N, 3) uint8
    obs/pointcloud/segmentation (T+1, N, 1) int    per-actor / per-link ids
    obs/sensor_param/...                           camera matrices (not used)

:class:`NativeLayout` says how to turn that into ``xyz`` / ``rgb`` / ``mask`` /
``state`` (:mod:`sb3_gasil.common.spaces`): a fixed number of valid points per frame
(drawn without replacement, with it only when a frame has fewer), the K task
masks as sets of segmentation ids, and the state as every ``agent`` then
``extra`` dataset flattened, each group's keys in sorted order.

The points of a frame are kept by the same rule as the live point sources
(:mod:`sb3_gasil.common.point_sampling`), so that converted demos and live observations
agree: ``sampling="balanced"`` (the default) gives the task masks 2/3 of the
points, each mask at least ceil(N / 24) or all of its points; ``"area"`` draws
uniformly over the valid points (the earlier draw; the same when there are no masks).
``origin="tcp"`` measures the points from the gripper as the live wrapper's
``point_origin="tcp"`` does, reading the TCP from ``obs/extra/tcp_pose``.
"""

from __future__ import annotations

from dataclasses import dataclass

import h5py
import numpy as np

from sb3_gasil.common.errors import DemoFormatError
from sb3_gasil.common.point_sampling import AREA, BALANCED, balanced_choice, check_sampling
from sb3_gasil.common.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY

NATIVE_GROUPS = ("agent", "extra", "pointcloud")
ORIGINS = ("world", "tcp")  # as the live wrapper's (sb3_gasil.envs.maniskill.pointcloud, which needs SAPIEN)
STATE_GROUPS = ("agent", "extra")


def is_native(obs: h5py.Group | h5py.Dataset) -> bool:
    """Whether an episode's ``obs`` node is in ManiSkill's nested layout."""
    return isinstance(obs, h5py.Group) and any(isinstance(obs.get(k), h5py.Group) for k in NATIVE_GROUPS)


@dataclass(frozen=True)
class NativeLayout:
    """How ManiSkill's nested observations become the project's.

    :param n_points: points per frame in the result
    :param part_ids: for each task mask, the segmentation ids of its points (``()``: no masks)
    :param exclude_ids: segmentation ids to drop before drawing (the ground, say)
    :param seed: seeds the point draw; frame ``t`` of episode ``e`` draws with ``(seed, e, t)``
    :param sampling: ``"balanced"`` (the task masks' guaranteed share) or ``"area"`` (uniform over the valid
        points), see :mod:`sb3_gasil.common.point_sampling`; a point in several masks' ids counts for the last of them
    :param origin: ``"world"`` (the file's frame) or ``"tcp"`` (each point minus the TCP position of its frame,
        ``obs/extra/tcp_pose[:, :3]``, as the live wrapper's ``point_origin="tcp"``)
    :param velocities: keep ``obs/agent/qvel`` in the state (``False``: leave it out, as the live wrapper's
        ``robot_velocities=False``)
    """

    n_points: int = 1200
    part_ids: tuple[tuple[int, ...], ...] = ()
    exclude_ids: tuple[int, ...] = ()
    seed: int = 0
    sampling: str = BALANCED
    origin: str = "world"
    velocities: bool = True

    def __post_init__(self) -> None:
        if self.n_points < 1:
            raise ValueError(f"n_points: expected >= 1, got {self.n_points}")
        check_sampling(self.sampling)
        if self.origin not in ORIGINS:
            raise ValueError(f"origin: expected one of {ORIGINS}, got {self.origin!r}")
        object.__setattr__(self, "part_ids", tuple(tuple(int(i) for i in ids) for ids in self.part_ids))
        object.__setattr__(self, "exclude_ids", tuple(int(i) for i in self.exclude_ids))

    def read(self, obs: h5py.Group, source: str, episode: int) -> dict[str, np.ndarray]:
        """The project's observation arrays of one episode (leading axis: frames)."""
        state = self._state(obs, source, episode, self.velocities)
        cloud = obs.get("pointcloud")
        if not isinstance(cloud, h5py.Group):
            raise DemoFormatError(source, "expected a 'pointcloud' group (ManiSkill's obs_mode='pointcloud'); for "
                                  "state-only files use sb3-gasil convert-demos", episode, "obs/pointcloud")
        for key in ("xyzw", "rgb", "segmentation"):
            if not isinstance(cloud.get(key), h5py.Dataset):
                raise DemoFormatError(source, f"expected dataset '{key}', found {sorted(cloud.keys())}", episode,
                                      f"obs/pointcloud/{key}")
        xyzw, rgb, seg = cloud["xyzw"][()], cloud["rgb"][()], cloud["segmentation"][()]
        if xyzw.ndim != 3 or xyzw.shape[-1] != 4:
            raise DemoFormatError(source, f"expected shape (T, N, 4), got {xyzw.shape}", episode, "obs/pointcloud/xyzw")
        seg = seg.reshape(seg.shape[0], seg.shape[1])
        frames = len(xyzw)
        if len(rgb) != frames or len(seg) != frames or len(state) != frames:
            raise DemoFormatError(source, f"expected {frames} frames in every observation key, got rgb {len(rgb)}, "
                                  f"segmentation {len(seg)}, state {len(state)}", episode, "obs")
        shift = self._tcp(obs, source, episode, frames) if self.origin == "tcp" else np.zeros((frames, 3), np.float32)
        n, k = self.n_points, len(self.part_ids)
        out: dict[str, np.ndarray] = {XYZ_KEY: np.zeros((frames, n, 3), np.float32), RGB_KEY: np.zeros((frames, n, 3), np.uint8),
               MASK_KEY: np.zeros((frames, n, k), bool), STATE_KEY: state}
        for t in range(frames):
            keep = np.flatnonzero((xyzw[t, :, 3] > 0) & ~np.isin(seg[t], self.exclude_ids))
            if len(keep) == 0:
                raise DemoFormatError(source, f"expected valid points in every frame, frame {t} has none", episode,
                                      "obs/pointcloud/xyzw")
            rng = np.random.default_rng([self.seed, episode, t])
            if self.sampling == AREA or k == 0:
                idx = rng.choice(keep, n, replace=len(keep) < n)
            else:
                idx = keep[balanced_choice(self._groups(seg[t, keep]), k, n, rng)]
            out[XYZ_KEY][t] = xyzw[t, idx, :3] - shift[t]
            out[RGB_KEY][t] = rgb[t, idx]
            for j, ids in enumerate(self.part_ids):
                out[MASK_KEY][t, :, j] = np.isin(seg[t, idx], ids)
        return out

    @staticmethod
    def _tcp(obs: h5py.Group, source: str, episode: int, frames: int) -> np.ndarray:
        """Each frame's TCP position, ``(frames, 3)``, for ``origin="tcp"``."""
        node = obs.get("extra/tcp_pose")
        if not isinstance(node, h5py.Dataset):
            raise DemoFormatError(source, "origin='tcp' reads the TCP from obs/extra/tcp_pose, which this file lacks "
                                  "(use origin='world')", episode, "obs/extra/tcp_pose")
        pose = node[()]
        if pose.shape != (frames, 7):
            raise DemoFormatError(source, f"expected shape ({frames}, 7), got {pose.shape}", episode, "obs/extra/tcp_pose")
        return pose[:, :3].astype(np.float32)

    def _groups(self, seg: np.ndarray) -> np.ndarray:
        """Each point's task mask (the last whose ids hold its segmentation id), ``K`` for none."""
        groups = np.full(seg.shape, len(self.part_ids), np.int64)
        for j, ids in enumerate(self.part_ids):
            groups[np.isin(seg, ids)] = j
        return groups

    @staticmethod
    def _state(obs: h5py.Group, source: str, episode: int, velocities: bool = True) -> np.ndarray:
        parts: list[np.ndarray] = []
        for group_name in STATE_GROUPS:
            group = obs.get(group_name)
            if group is None:
                continue
            for key in sorted(group.keys()):
                if not velocities and group_name == "agent" and key == "qvel":
                    continue
                node = group[key]
                if not isinstance(node, h5py.Dataset):
                    raise DemoFormatError(source, "expected a dataset, got a group", episode, f"obs/{group_name}/{key}")
                value = node[()]
                if parts and len(value) != len(parts[0]):
                    raise DemoFormatError(source, f"expected {len(parts[0])} frames as the state's first key, got "
                                          f"{len(value)}", episode, f"obs/{group_name}/{key}")
                parts.append(value.reshape(len(value), -1).astype(np.float32))
        if not parts:
            raise DemoFormatError(source, f"expected robot state under obs/agent or obs/extra, found {sorted(obs.keys())}",
                                  episode, "obs/agent")
        return np.concatenate(parts, axis=1)

