"""Point-cloud observations in the project's layout, from any ManiSkill3 env.

:class:`PointCloudObservationWrapper` turns a ManiSkill env's observation into ``xyz`` / ``rgb`` /
``mask`` / ``state`` (see :mod:`sb3_gasil.spaces`), batched tensors like every ManiSkill observation.
Its points come from a :class:`PointSource`:

- ``"camera"`` (:class:`CameraSource`): the env's cameras (``obs_mode="pointcloud"``), as the
  benchmark does; the ground is dropped and the valid points are resampled to N;
- ``"mesh"`` (:class:`MeshSource`): points sampled once per scene build on every body's collision
  shapes, moved with the bodies' poses each step (:mod:`~sb3_gasil.envs.maniskill.mesh_sampling`).
  Nothing is rendered, so it is several times faster on a CPU; the env can run with ``obs_mode="none"``.
  All scenes are computed at once on the env's device (``(B, ...)`` tensors, no loop over scenes).

Its masks come from :mod:`~sb3_gasil.envs.maniskill.parts`.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector.utils import batch_space

from sb3_gasil.envs.maniskill.mesh_sampling import MeshSampler, Points
from sb3_gasil.envs.maniskill.parts import TaskPart, default_parts, part_masks
from sb3_gasil.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout

Draw = Callable[[int, int], torch.Tensor]


def robot_state(env: Any) -> torch.Tensor:
    """Proprioception ``(B, D)``: the env's ``robot_state()`` if it has one, else qpos, qvel and TCP pose of each arm."""
    if hasattr(env, "robot_state"):
        return env.robot_state()
    agents = getattr(env.agent, "agents", [env.agent])
    parts = []
    for agent in agents:
        parts += [agent.robot.get_qpos(), agent.robot.get_qvel()]
        if hasattr(agent, "tcp"):
            parts.append(agent.tcp.pose.raw_pose)
    return torch.cat(parts, dim=-1).float()


class PointSource:
    """Where the points of a :class:`PointCloudObservationWrapper` come from.

    :param env: the unwrapped ManiSkill env
    :param n_pool: mesh source: samples kept per scene
    :param seed: mesh source: seeds the samples, with each episode's seed
    """

    def rebuild(self, env: Any) -> None:
        """Take in a freshly built scene."""

    def points(self, env: Any, observation: Any, draw: Draw) -> Points:
        """N points of every scene, on the env's device: xyz ``(B, N, 3)``, rgb ``(B, N, 3)`` uint8, segmentation
        ids ``(B, N)`` int64; ``draw(n_scenes, n)`` picks N of ``n`` candidates for each of ``n_scenes`` scenes."""
        raise NotImplementedError


class CameraSource(PointSource):
    """The env's camera point cloud, without the ground and empty pixels.

    Scene by scene: each scene has its own number of valid pixels to draw from, so this source loops over the
    scenes in Python (the mesh source does not).
    """

    def __init__(self, env: Any, n_pool: int, seed: int) -> None:
        if env.obs_mode != "pointcloud":
            raise ValueError(f"the camera source needs the env made with obs_mode='pointcloud', got {env.obs_mode!r}")
        self.ground_ids: list[int] = []

    def rebuild(self, env: Any) -> None:
        self.ground_ids = [k for k, v in env.segmentation_id_map.items() if getattr(v, "name", "") == "ground"]

    def points(self, env: Any, observation: Any, draw: Draw) -> Points:
        per_scene = [self._scene_points(env, observation, i, draw) for i in range(env.num_envs)]
        xyz, rgb, seg = (torch.stack(t) for t in zip(*per_scene))
        return xyz, rgb, seg

    def _scene_points(self, env: Any, observation: Any, scene: int, draw: Draw) -> Points:
        pc = observation["pointcloud"]
        valid = pc["xyzw"][scene, :, 3] > 0
        sid = pc["segmentation"][scene, :, 0].long()
        for g in self.ground_ids:
            valid &= sid != g
        valid &= sid != 0
        pts, col, sid = pc["xyzw"][scene, valid, :3], pc["rgb"][scene, valid], sid[valid]
        if pts.shape[0] == 0:
            raise RuntimeError(f"{type(env).__name__}: no points from the camera source in scene {scene}")
        idx = draw(1, pts.shape[0])[0].to(pts.device)
        return pts[idx], col[idx].to(torch.uint8), sid[idx]


class MeshSource(PointSource):
    """Samples of the bodies' collision shapes (a :class:`MeshSampler` per scene build), at their current poses:
    every scene at once, on the env's device."""

    def __init__(self, env: Any, n_pool: int, seed: int) -> None:
        self.n_pool, self.seed = n_pool, seed
        self.sampler: Optional[MeshSampler] = None

    def rebuild(self, env: Any) -> None:
        seed = getattr(env, "_episode_seed", None)
        episode_seed = int(np.atleast_1d(seed)[0]) if seed is not None else 0
        self.sampler = MeshSampler.from_env(env, self.n_pool, np.random.default_rng([self.seed, episode_seed]))

    def points(self, env: Any, observation: Any, draw: Draw) -> Points:
        assert self.sampler is not None
        return self.sampler.points(draw(self.sampler.num_scenes, self.sampler.n_pool))


POINT_SOURCES: dict[str, Callable[[Any, int, int], PointSource]] = {"camera": CameraSource, "mesh": MeshSource}
SOURCES = tuple(POINT_SOURCES)


def draw_indices(n_scenes: int, n: int, n_points: int, generator: torch.Generator) -> torch.Tensor:
    """``n_points`` indices into ``n`` candidates for each of ``n_scenes`` scenes, ``(n_scenes, n_points)``, on the
    generator's device: without replacement when there are enough, all scenes in one draw."""
    device = generator.device
    if n < n_points:
        return torch.randint(0, n, (n_scenes, n_points), generator=generator, device=device)
    if n_scenes == 1:  # the same draw; on a CPU randperm is about ten times cheaper than sorting random keys
        return torch.randperm(n, generator=generator, device=device)[:n_points].unsqueeze(0)
    return torch.rand((n_scenes, n), generator=generator, device=device).argsort(dim=1)[:, :n_points]


class PointCloudObservationWrapper(gym.ObservationWrapper):
    """Observations in the project's point-cloud layout (batched tensors), from a ManiSkill env.

    :param env: a ManiSkill3 env (``obs_mode="pointcloud"`` for the camera source;
        any mode, ``"none"`` is cheapest, for the mesh source)
    :param source: ``"camera"`` or ``"mesh"``
    :param n_points: points per observation (N)
    :param parts: the task masks; by default :func:`~sb3_gasil.envs.maniskill.parts.default_parts`
    :param pool_factor: mesh source: samples kept per scene, as a multiple of N
    :param seed: seeds the point subsampling (the mesh pool is reseeded on every scene build)
    """

    def __init__(self, env: gym.Env, source: str = "mesh", n_points: int = 1200,
                 parts: Optional[Callable[[Any], list[TaskPart]]] = None, pool_factor: int = 4, seed: int = 0) -> None:
        super().__init__(env)
        if source not in SOURCES:
            raise ValueError(f"source: expected one of {SOURCES}, got {source!r}")
        base: Any = env.unwrapped
        self.source = source
        self.n_points = int(n_points)
        self.pool_factor = int(pool_factor)
        self._seed = int(seed)
        self.point_source = POINT_SOURCES[source](base, self.pool_factor * self.n_points, self._seed)
        self._parts_fn = parts or default_parts
        self._gen = torch.Generator(device=base.device).manual_seed(self._seed)
        self._parts: list[TaskPart] = []
        state_dim = int(robot_state(base).shape[-1])
        n_masks = int(getattr(base, "N_MASKS", 2))
        self.layout = PointCloudLayout(self.n_points, n_masks, state_dim)
        self.single_observation_space = self.layout.space()
        self.observation_space = batch_space(self.single_observation_space, n=base.num_envs)

    @property
    def base_env(self) -> Any:
        return self.env.unwrapped

    def reset(self, *, seed: Any = None, options: Optional[dict] = None):
        if seed is not None:
            self._gen.manual_seed(int(np.atleast_1d(seed)[0]) + self._seed)
        obs, info = self.env.reset(seed=seed, options=options)
        if info.get("reconfigure", False) or not self._parts:
            self._rebuild()
        return self.observation(obs), info

    def _rebuild(self) -> None:
        """Fetch the task parts of a freshly built scene and hand the scene to the point source."""
        base = self.base_env
        self._parts = self._parts_fn(base)
        if len(self._parts) != self.layout.n_masks:
            raise ValueError(f"{type(base).__name__}: expected {self.layout.n_masks} task parts, got {len(self._parts)}")
        self.point_source.rebuild(base)

    def _draw(self, n_scenes: int, n: int) -> torch.Tensor:
        """:func:`draw_indices` with this wrapper's N and generator."""
        return draw_indices(n_scenes, n, self.n_points, self._gen)

    def observation(self, observation: Any) -> dict[str, torch.Tensor]:
        base = self.base_env
        if not self._parts:
            self._rebuild()
        xyz, rgb, seg = self.point_source.points(base, observation, self._draw)
        device = base.device
        return {
            XYZ_KEY: xyz.to(device),
            RGB_KEY: rgb.to(device),
            MASK_KEY: part_masks(self._parts, xyz, seg).to(device),
            STATE_KEY: robot_state(base).to(device),
        }
