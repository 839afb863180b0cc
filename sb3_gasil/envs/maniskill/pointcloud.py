"""Point-cloud observations in the project's layout, from any ManiSkill3 env.

:class:`PointCloudObservationWrapper` turns a ManiSkill env's observation into ``xyz`` / ``rgb`` /
``mask`` / ``state`` (see :mod:`sb3_gasil.common.spaces`), batched tensors like every ManiSkill observation.
Its points come from a :class:`PointSource`:

- ``"camera"`` (:class:`CameraSource`): the env's cameras (``obs_mode="pointcloud"``), as the
  benchmark does; the ground is dropped and the valid points are resampled to N;
- ``"mesh"`` (:class:`MeshSource`): points sampled once per scene build on every body's collision
  shapes, moved with the bodies' poses each step (:mod:`~sb3_gasil.envs.maniskill.mesh_sampling`).
  Nothing is rendered, so it is several times faster on a CPU; the env can run with ``obs_mode="none"``.
  All scenes are computed at once on the env's device (``(B, ...)`` tensors, no loop over scenes).

Its masks come from :mod:`~sb3_gasil.envs.maniskill.parts`. Which N points are kept follows ``sampling``
(:mod:`sb3_gasil.common.point_sampling`): ``"balanced"`` (the default) gives the task masks 2/3 of the points, each mask
at least ceil(N / 24) (or all it has), the rest to everything else; ``"area"`` is the earlier uniform draw (by
surface area for the mesh source), kept so that results made with it can be reproduced.

Where the points are measured from follows ``origin``: ``"world"`` (the default) keeps the world frame;
``"tcp"`` moves every point by minus the gripper's TCP position (the mean of the arms' TCPs on two-arm
robots), the axes unturned, so that the handle's points say directly where it is from the hand
(docs/pointcloud_sampling.md, "Points from the hand"); ``"robot"`` measures them from the TCP along the
robot base's heading axes, and gives the state in the base's frame too (:mod:`~sb3_gasil.envs.maniskill.frames`:
no world pose of the base, the TCP pose relative to it), the frame a mobile robot's actions are taken in. On a
fixed robot standing at the origin, ``"robot"`` is ``"tcp"``. The masks are taken before the shift.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector.utils import batch_space

from sb3_gasil.common.point_sampling import AREA, BALANCED, balanced_indices, check_sampling
from sb3_gasil.common.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout
from sb3_gasil.envs.maniskill.frames import base_pose, robot_parts, turn_into
from sb3_gasil.envs.maniskill.mesh_sampling import MeshSampler, Points
from sb3_gasil.envs.maniskill.parts import TaskPart, default_parts, part_masks

WORLD, TCP, ROBOT = "world", "tcp", "robot"
ORIGINS = (WORLD, TCP, ROBOT)


def robot_state(env: Any, velocities: bool = True, frame: str = WORLD, fingers: bool = True) -> torch.Tensor:
    """Proprioception ``(B, D)``: the env's ``robot_state()`` if it has one, else qpos, qvel and TCP pose of each arm;
    with ``velocities=False`` no joint velocities; ``frame="robot"``: in the robot base's frame; ``fingers=False``:
    no finger joints (:func:`~sb3_gasil.envs.maniskill.frames.robot_parts`)."""
    if hasattr(env, "robot_state"):
        return env.robot_state(velocities=velocities, frame=frame, fingers=fingers)
    agents = getattr(env.agent, "agents", [env.agent])
    parts = []
    for agent in agents:
        parts += robot_parts(agent.robot, [agent.tcp] if hasattr(agent, "tcp") else [], velocities, frame, fingers)
    return torch.cat(parts, dim=-1).float()


def robot_base_pose(env: Any) -> torch.Tensor:
    """``(B, 3)``: the robot base's ``(x, y, yaw)``, the env's ``robot_base_pose()`` if it has one."""
    if hasattr(env, "robot_base_pose"):
        return env.robot_base_pose()
    return base_pose(getattr(env.agent, "agents", [env.agent])[0].robot)


def check_origin(origin: str) -> str:
    """``origin`` if it is one of :data:`ORIGINS`, else a ``ValueError`` naming them."""
    if origin not in ORIGINS:
        raise ValueError(f"origin: expected one of {ORIGINS}, got {origin!r}")
    return origin


def tcp_origin(env: Any) -> torch.Tensor:
    """The point the ``"tcp"`` origin measures from, ``(B, 3)``: the TCP's position, averaged over the arms."""
    if hasattr(env, "tcp_links"):  # the two-arm tasks name their TCPs, on either robot
        links = env.tcp_links()
    else:
        links = [agent.tcp for agent in getattr(env.agent, "agents", [env.agent]) if hasattr(agent, "tcp")]
    tcps = [link.pose.p for link in links]
    if not tcps:
        raise ValueError(f"{type(env).__name__}: origin='tcp' needs a robot with a TCP, this one has none")
    return torch.stack(tcps, dim=0).mean(dim=0).float()


class PointDraw:
    """How a wrapper picks its N points of each scene's candidates: the rule, N and the seeded generator.

    :param n_points: N
    :param sampling: ``"balanced"`` or ``"area"`` (:mod:`sb3_gasil.common.point_sampling`)
    :param generator: draws the points (on the env's device)
    """

    def __init__(self, n_points: int, sampling: str, generator: torch.Generator) -> None:
        self.n_points, self.sampling, self.generator = int(n_points), check_sampling(sampling), generator

    def uniform(self, n_scenes: int, n: int) -> torch.Tensor:
        """:func:`draw_indices`: N of ``n`` candidates for each of ``n_scenes`` scenes, ``(n_scenes, N)``."""
        return draw_indices(n_scenes, n, self.n_points, self.generator)

    def balanced(self, groups: torch.Tensor, n_masks: int) -> torch.Tensor:
        """N indices into one scene's candidates by the balanced rule, ``(N,)``; ``groups`` ``(n,)`` holds each
        candidate's mask (``n_masks`` for none)."""
        return balanced_indices(groups, n_masks, self.n_points, self.generator)


class PointSource:
    """Where the points of a :class:`PointCloudObservationWrapper` come from.

    :param env: the unwrapped ManiSkill env
    :param n_pool: mesh source: samples kept per scene
    :param seed: mesh source: seeds the samples, with each episode's seed
    :param draw: how the N points are picked
    """

    def __init__(self, env: Any, n_pool: int, seed: int, draw: PointDraw) -> None:
        self.draw = draw

    def rebuild(self, env: Any, parts: list[TaskPart]) -> None:
        """Take in a freshly built scene and its task parts."""

    def points(self, env: Any, observation: Any) -> Points:
        """N points of every scene, on the env's device: xyz ``(B, N, 3)``, rgb ``(B, N, 3)`` uint8, segmentation
        ids ``(B, N)`` int64."""
        raise NotImplementedError


class CameraSource(PointSource):
    """The env's camera point cloud, without the ground and empty pixels.

    Scene by scene: each scene has its own number of valid pixels to draw from, so this source loops over the
    scenes in Python (the mesh source does not). The balanced draw counts each mask's visible points in the frame.
    """

    def __init__(self, env: Any, n_pool: int, seed: int, draw: PointDraw) -> None:
        super().__init__(env, n_pool, seed, draw)
        if env.obs_mode != "pointcloud":
            raise ValueError(f"the camera source needs the env made with obs_mode='pointcloud', got {env.obs_mode!r}")
        self.ground_ids: list[int] = []
        self.scene_parts: list[list[TaskPart]] = []  # per scene, its task parts as parts of that scene alone

    def rebuild(self, env: Any, parts: list[TaskPart]) -> None:
        self.ground_ids = [k for k, v in env.segmentation_id_map.items() if getattr(v, "name", "") == "ground"]
        self.scene_parts = [[_one_scene(part, i) for part in parts] for i in range(env.num_envs)]

    def points(self, env: Any, observation: Any) -> Points:
        per_scene = [self._scene_points(env, observation, i) for i in range(env.num_envs)]
        xyz, rgb, seg = (torch.stack(t) for t in zip(*per_scene))
        return xyz, rgb, seg

    def candidates(self, env: Any, observation: Any, scene: int) -> Points:
        """Scene ``scene``'s camera points less the ground and the empty pixels: xyz, rgb, segmentation ids."""
        pc = observation["pointcloud"]
        valid = pc["xyzw"][scene, :, 3] > 0
        sid = pc["segmentation"][scene, :, 0].long()
        for g in self.ground_ids:
            valid &= sid != g
        valid &= sid != 0
        pts, col, sid = pc["xyzw"][scene, valid, :3], pc["rgb"][scene, valid], sid[valid]
        if pts.shape[0] == 0:
            raise RuntimeError(f"{type(env).__name__}: no points from the camera source in scene {scene}")
        return pts, col, sid

    def candidate_groups(self, pts: torch.Tensor, sid: torch.Tensor, scene: int) -> torch.Tensor:
        """Each candidate's task mask in scene ``scene`` (the last mask it is on), ``K`` for none, ``(n,)``."""
        k = len(self.scene_parts[scene])
        masks = part_masks(self.scene_parts[scene], pts[None], sid[None])[0].bool()
        groups = torch.full(sid.shape, k, dtype=torch.int64, device=sid.device)
        for j in range(k):
            groups[masks[:, j]] = j
        return groups

    def _scene_points(self, env: Any, observation: Any, scene: int) -> Points:
        pts, col, sid = self.candidates(env, observation, scene)
        if self.draw.sampling == BALANCED:
            groups = self.candidate_groups(pts, sid, scene)
            idx = self.draw.balanced(groups, len(self.scene_parts[scene])).to(pts.device)
        else:
            idx = self.draw.uniform(1, pts.shape[0])[0].to(pts.device)
        return pts[idx], col[idx].to(torch.uint8), sid[idx]


class MeshSource(PointSource):
    """Samples of the bodies' collision shapes (a :class:`MeshSampler` per scene build), at their current poses:
    every scene at once, on the env's device."""

    def __init__(self, env: Any, n_pool: int, seed: int, draw: PointDraw) -> None:
        super().__init__(env, n_pool, seed, draw)
        self.n_pool, self.seed = n_pool, seed
        self.sampler: Optional[MeshSampler] = None

    def rebuild(self, env: Any, parts: list[TaskPart]) -> None:
        seed = getattr(env, "_episode_seed", None)
        episode_seed = int(np.atleast_1d(seed)[0]) if seed is not None else 0
        rng = np.random.default_rng([self.seed, episode_seed])
        if self.draw.sampling == AREA:
            self.sampler = MeshSampler.from_env(env, self.n_pool, rng)
        else:
            self.sampler = MeshSampler.from_env(env, self.n_pool, rng, parts=parts, n_points=self.draw.n_points)

    def points(self, env: Any, observation: Any) -> Points:
        assert self.sampler is not None
        if self.draw.sampling == AREA:
            return self.sampler.points(self.draw.uniform(self.sampler.num_scenes, self.sampler.n_pool))
        return self.sampler.points(self.sampler.balanced_indices(self.draw.generator))


def _one_scene(part: TaskPart, scene: int) -> TaskPart:
    """Scene ``scene`` of a task part, as a part of one scene (for one scene's candidates)."""
    return TaskPart([part.links[scene]], None if part.local_boxes is None else part.local_boxes[scene : scene + 1])


POINT_SOURCES: dict[str, Callable[[Any, int, int, PointDraw], PointSource]] = {"camera": CameraSource,
                                                                              "mesh": MeshSource}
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
    :param sampling: ``"balanced"`` (the task masks' guaranteed share) or ``"area"`` (the earlier uniform draw);
        see :mod:`sb3_gasil.common.point_sampling`
    :param origin: ``"world"`` (points in the world frame), ``"tcp"`` (each point minus the TCP's position) or
        ``"robot"`` (from the TCP, along the robot base's heading; the state in the base's frame)
    :param velocities: the state holds the joint velocities (``False``: joint positions and TCP poses only; a
        policy that sees its own last motion in them can copy it instead of reading the scene)
    :param fingers: the state holds the gripper's finger joints (``False``: without them; a policy can take a
        finger's first twitch, which in demos follows the order to close, for that order)
    """

    def __init__(self, env: gym.Env, source: str = "mesh", n_points: int = 1200,
                 parts: Optional[Callable[[Any], list[TaskPart]]] = None, pool_factor: int = 4, seed: int = 0,
                 sampling: str = BALANCED, origin: str = WORLD, velocities: bool = True, fingers: bool = True) -> None:
        super().__init__(env)
        if source not in SOURCES:
            raise ValueError(f"source: expected one of {SOURCES}, got {source!r}")
        if int(pool_factor) < 1:
            raise ValueError(f"pool_factor: expected >= 1, got {pool_factor}")
        base: Any = env.unwrapped
        self.source = source
        self.n_points = int(n_points)
        self.pool_factor = int(pool_factor)
        self.sampling = check_sampling(sampling)
        self.origin = check_origin(origin)
        self.velocities = bool(velocities)
        self.fingers = bool(fingers)
        self._seed = int(seed)
        self._gen = torch.Generator(device=base.device).manual_seed(self._seed)
        self.point_draw = PointDraw(self.n_points, self.sampling, self._gen)
        self.point_source = POINT_SOURCES[source](base, self.pool_factor * self.n_points, self._seed, self.point_draw)
        self._parts_fn = parts or default_parts
        self._parts: list[TaskPart] = []
        if self.origin != WORLD:
            tcp_origin(base)  # fails now, not at the first step, for a robot without a TCP
        self._frame = ROBOT if self.origin == ROBOT else WORLD
        state_dim = int(robot_state(base, self.velocities, self._frame, self.fingers).shape[-1])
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
        self.point_source.rebuild(base, self._parts)

    def observation(self, observation: Any) -> dict[str, torch.Tensor]:
        base = self.base_env
        if not self._parts:
            self._rebuild()
        xyz, rgb, seg = self.point_source.points(base, observation)
        device = base.device
        masks = part_masks(self._parts, xyz, seg).to(device)
        xyz = xyz.to(device)
        if self.origin != WORLD:
            xyz = xyz - tcp_origin(base).to(device).unsqueeze(1)
        if self.origin == ROBOT:
            xyz = turn_into(xyz, robot_base_pose(base)[:, 2].to(device))
        return {
            XYZ_KEY: xyz,
            RGB_KEY: rgb.to(device),
            MASK_KEY: masks,
            STATE_KEY: robot_state(base, self.velocities, self._frame, self.fingers).to(device),
        }
