"""Point-cloud observations in the project's layout, from any ManiSkill3 env.

:class:`PointCloudObservationWrapper` turns a ManiSkill env's observation into
``xyz`` / ``rgb`` / ``mask`` / ``state`` (see :mod:`sb3_gasil.spaces`), as
batched tensors like every ManiSkill observation. Two sources of points:

- ``"camera"``: the env's cameras (``obs_mode="pointcloud"``), as the
  benchmark does; the ground is dropped and the valid points are resampled to N;
- ``"mesh"``: points sampled once per scene build from every body's collision
  shapes, area-weighted, then moved with the bodies' poses each step. Nothing
  is rendered, so it is several times faster on a CPU; the env can run with
  ``obs_mode="none"``.

Task masks come from :class:`TaskPart` s: per scene, the link whose points
belong to the part, optionally narrowed to a box in that link's frame (a
handle that is a mesh inside a bigger link, as in ManiSkill's own
PartNet-Mobility cabinets). The project's tasks list theirs in
``part_links``; :func:`default_parts` also knows ManiSkill's
``OpenCabinetDrawer-v1`` / ``OpenCabinetDoor-v1``.

:class:`SB3Adapter` then un-batches a single env for Stable-Baselines3
(numpy arrays, Python scalars), and :func:`make_env` builds the whole chain.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

import gymnasium as gym
import numpy as np
import sapien
import torch
from gymnasium.vector.utils import batch_space

from sb3_gasil.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout

SOURCES = ("camera", "mesh")


@dataclass
class TaskPart:
    """One task mask: per scene, the link of the part and optionally a box (link frame) it is narrowed to."""

    links: Sequence[Any]
    local_boxes: Optional[np.ndarray] = None  # (n_scenes, 2, 3): low and high corners


def default_parts(env: Any) -> list[TaskPart]:
    """The task parts of ``env`` (the unwrapped ManiSkill env)."""
    if hasattr(env, "part_links") and env.part_links:
        return [TaskPart(list(links)) for links in env.part_links]
    if hasattr(env, "handle_link") and hasattr(env, "handle_link_pos"):
        # ManiSkill's PartNet-Mobility cabinets: the target link, and its handle mesh
        per_scene = [_scene_link(env.handle_link, i) for i in range(env.num_envs)]
        boxes = []
        for i in range(env.num_envs):
            meshes = per_scene[i].generate_mesh(filter=lambda _, s: "handle" in s.name, mesh_name="handle")
            boxes.append(np.stack(meshes[0].bounds) if meshes else np.array([[-1e3] * 3, [1e3] * 3]))
        return [TaskPart(per_scene), TaskPart(per_scene, np.stack(boxes).astype(np.float32))]
    raise TypeError(
        f"{type(env).__name__} names no task parts: give it a part_links attribute or pass parts= to PointCloudObservationWrapper"
    )


def _scene_link(merged: Any, i: int) -> Any:
    """The single-scene view ``i`` of a (possibly merged) ManiSkill Link."""
    from mani_skill.utils.structs import Link

    if len(merged._objs) == 1:
        return merged
    return Link.create([merged._objs[i]], merged.scene, merged._scene_idxs[i : i + 1])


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


def _ids(link: Any) -> int:
    return int(link.per_scene_id.reshape(-1)[0])


class _MeshSampler:
    """Surface samples of every body of every scene, in their own frames."""

    def __init__(self, env: Any, n_pool: int, rng: np.random.Generator) -> None:
        import trimesh
        from mani_skill.utils.geometry.trimesh_utils import get_component_meshes

        self.objects: list[Any] = []
        hidden = getattr(env, "_hidden_objects", [])
        per_scene: list[list[tuple[Any, np.ndarray, int, int]]] = [[] for _ in range(env.num_envs)]
        for _, obj in sorted(env.segmentation_id_map.items(), key=lambda kv: kv[0]):
            if getattr(obj, "name", "") == "ground" or any(obj is h for h in hidden):
                continue
            for j, scene_idx in enumerate(np.atleast_1d(obj._scene_idxs.cpu().numpy())):
                comp = obj._bodies[j]
                meshes = get_component_meshes(comp)
                if not meshes:
                    continue
                mesh: Any = trimesh.util.concatenate(meshes)
                if mesh.area <= 0:
                    continue
                per_scene[int(scene_idx)].append((mesh, _rgb_of(obj, j), len(self.objects), j))
            self.objects.append(obj)
        # per scene: local points, colours, segmentation ids, and which (object, body) each point rides on
        self.points, self.rgb, self.seg, self.group, self.bodies = [], [], [], [], []
        for items in per_scene:
            areas = np.array([m.area for m, _, _, _ in items])
            counts = np.maximum(1, np.round(n_pool * areas / areas.sum()).astype(int))
            pts, cols, segs, groups = [], [], [], []
            for g, ((mesh, rgb, k, j), c) in enumerate(zip(items, counts)):
                p, _ = trimesh_sample(mesh, int(c), rng)
                pts.append(p)
                cols.append(np.repeat(rgb[None], len(p), 0))
                segs.append(np.full(len(p), int(self.objects[k].per_scene_id.reshape(-1)[j])))
                groups.append(np.full(len(p), g))
            self.points.append(torch.from_numpy(np.concatenate(pts).astype(np.float32)))
            self.rgb.append(torch.from_numpy(np.concatenate(cols)))
            self.seg.append(torch.from_numpy(np.concatenate(segs)))
            self.group.append(torch.from_numpy(np.concatenate(groups)))
            self.bodies.append([(k, j) for _, _, k, j in items])

    def pool_size(self, scene: int) -> int:
        return int(self.points[scene].shape[0])

    def world_points(self, scene: int, idx: torch.Tensor) -> torch.Tensor:
        """Pool points ``idx`` of ``scene`` at the bodies' current poses, ``(len(idx), 3)``."""
        raw = torch.stack([self._raw_pose(k, j) for k, j in self.bodies[scene]]).cpu()  # (G, 7): p, q (wxyz)
        rot = _quat_to_matrix(raw[:, 3:])
        g = self.group[scene][idx]
        return torch.einsum("nij,nj->ni", rot[g], self.points[scene][idx]) + raw[g, :3]

    def _raw_pose(self, k: int, j: int) -> torch.Tensor:
        raw = self.objects[k].pose.raw_pose
        return raw[j if raw.shape[0] > 1 else 0]


def _quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of unit quaternions ``(G, 4)`` in (w, x, y, z) order."""
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(-1, 3, 3)


def trimesh_sample(mesh: Any, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniformly on ``mesh``'s surface, drawn with ``rng``."""
    tri = mesh.triangles
    area = mesh.area_faces
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    a, b, c = tri[face, 0], tri[face, 1], tri[face, 2]
    return a + u[:, None] * (b - a) + v[:, None] * (c - a), face


def _rgb_of(obj: Any, j: int) -> np.ndarray:
    """A body's colour: its first render shape's base colour, else grey."""
    try:
        entity = obj._objs[j].entity if hasattr(obj._objs[j], "entity") else obj._objs[j]
        body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
        shape = body.render_shapes[0]
        try:
            material = shape.material
        except RuntimeError:  # a mesh of several parts: take the first part's material
            material = shape.parts[0].material
        colour = material.base_color
        return (np.clip(np.asarray(colour[:3]), 0, 1) * 255).astype(np.uint8)
    except (AttributeError, IndexError, TypeError, RuntimeError):
        return np.array([128, 128, 128], np.uint8)


class PointCloudObservationWrapper(gym.ObservationWrapper):
    """Observations in the project's point-cloud layout (batched tensors), from a ManiSkill env.

    :param env: a ManiSkill3 env (``obs_mode="pointcloud"`` for the camera source;
        any mode, ``"none"`` is cheapest, for the mesh source)
    :param source: ``"camera"`` or ``"mesh"``
    :param n_points: points per observation (N)
    :param parts: the task masks; by default :func:`default_parts`
    :param pool_factor: mesh source: samples kept per scene, as a multiple of N
    :param seed: seeds the point subsampling (the mesh pool is reseeded on every scene build)
    """

    def __init__(
        self,
        env: gym.Env,
        source: str = "mesh",
        n_points: int = 1200,
        parts: Optional[Callable[[Any], list[TaskPart]]] = None,
        pool_factor: int = 4,
        seed: int = 0,
    ) -> None:
        super().__init__(env)
        if source not in SOURCES:
            raise ValueError(f"source: expected one of {SOURCES}, got {source!r}")
        base: Any = env.unwrapped
        if source == "camera" and base.obs_mode != "pointcloud":
            raise ValueError(f"the camera source needs the env made with obs_mode='pointcloud', got {base.obs_mode!r}")
        self.source = source
        self.n_points = int(n_points)
        self.pool_factor = int(pool_factor)
        self._parts_fn = parts or default_parts
        self._seed = int(seed)
        self._gen = torch.Generator().manual_seed(self._seed)
        self._sampler: Optional[_MeshSampler] = None
        self._parts: list[TaskPart] = []
        self._ground_ids: list[int] = []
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
        """Fetch the task parts (and resample the mesh pool) of a freshly built scene."""
        base = self.base_env
        self._parts = self._parts_fn(base)
        self._ground_ids = [k for k, v in base.segmentation_id_map.items() if getattr(v, "name", "") == "ground"]
        if len(self._parts) != self.layout.n_masks:
            raise ValueError(f"{type(base).__name__}: expected {self.layout.n_masks} task parts, got {len(self._parts)}")
        if self.source == "mesh":
            seed = getattr(base, "_episode_seed", None)
            episode_seed = int(np.atleast_1d(seed)[0]) if seed is not None else 0
            self._sampler = _MeshSampler(base, self.pool_factor * self.n_points, np.random.default_rng([self._seed, episode_seed]))

    def _draw(self, n: int) -> torch.Tensor:
        """N indices into ``n`` candidate points: without replacement when there are enough."""
        if n >= self.n_points:
            return torch.randperm(n, generator=self._gen)[: self.n_points]
        return torch.randint(0, n, (self.n_points,), generator=self._gen)

    def observation(self, observation: Any) -> dict[str, torch.Tensor]:
        base = self.base_env
        if not self._parts:
            self._rebuild()
        xyz, rgb, seg = [], [], []
        for i in range(base.num_envs):
            if self.source == "mesh":
                assert self._sampler is not None
                n = self._sampler.pool_size(i)
                idx = self._draw(n)
                xyz.append(self._sampler.world_points(i, idx))
                rgb.append(self._sampler.rgb[i][idx])
                seg.append(self._sampler.seg[i][idx].long())
                continue
            else:
                pc = observation["pointcloud"]
                valid = pc["xyzw"][i, :, 3] > 0
                sid = pc["segmentation"][i, :, 0].long()
                for g in self._ground_ids:
                    valid &= sid != g
                valid &= sid != 0
                pts, col, sid = pc["xyzw"][i, valid, :3].cpu(), pc["rgb"][i, valid].cpu(), sid[valid].cpu()
            n = pts.shape[0]
            if n == 0:
                raise RuntimeError(f"{type(base).__name__}: no points from the {self.source} source in scene {i}")
            idx = self._draw(n)
            xyz.append(pts[idx])
            rgb.append(col[idx].to(torch.uint8))
            seg.append(sid[idx].long())
        xyz_t = torch.stack(xyz)
        seg_t = torch.stack(seg)
        masks = torch.zeros((base.num_envs, self.n_points, self.layout.n_masks), dtype=torch.uint8)
        for k, part in enumerate(self._parts):
            for i in range(base.num_envs):
                link = part.links[i]
                sel = seg_t[i] == _ids(link)
                if part.local_boxes is not None and bool(sel.any()):
                    m = link.pose.to_transformation_matrix()[0].cpu()
                    local = (xyz_t[i] - m[:3, 3]) @ m[:3, :3]
                    lo, hi = (torch.from_numpy(b) for b in part.local_boxes[i])
                    sel &= ((local >= lo - 0.005) & (local <= hi + 0.005)).all(dim=1)
                masks[i, :, k] = sel.to(torch.uint8)
        device = base.device
        return {
            XYZ_KEY: xyz_t.to(device),
            RGB_KEY: torch.stack(rgb).to(device),
            MASK_KEY: masks.to(device),
            STATE_KEY: robot_state(base).to(device),
        }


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
        return (
            self._unbatch(obs),
            float(self._unbatch(reward)),
            bool(self._unbatch(terminated)),
            bool(self._unbatch(truncated)),
            self._unbatch(info),
        )

    def render(self) -> Any:
        frame = self.env.render()
        return self._unbatch(frame) if frame is not None else None


OBS_MODES = ("pointcloud", "state")


def make_env(
    env_id: str,
    source: str = "mesh",
    n_points: int = 1200,
    record_dir: Optional[str] = None,
    trajectory_name: Optional[str] = None,
    pointcloud_seed: int = 0,
    obs_mode: str = "pointcloud",
    **env_kwargs: Any,
) -> gym.Env:
    """A ManiSkill task with point-cloud (or flat privileged-state) observations, ready for Stable-Baselines3.

    Chain: ``gym.make(env_id)`` -> (flattened actions for several arms) ->
    :class:`PointCloudObservationWrapper` (not for ``obs_mode="state"``) -> (``RecordEpisode``
    when ``record_dir`` is given) -> :class:`SB3Adapter`.

    :param env_id: a registered ManiSkill env (the project's ``GASIL-*`` tasks, or ManiSkill's own)
    :param source: ``"camera"`` or ``"mesh"``
    :param n_points: points per observation
    :param obs_mode: ``"pointcloud"`` (the project's layout) or ``"state"``: ManiSkill's flat state
        vector (robot qpos, qvel, TCP pose and the task's privileged extras: for the cabinets the
        target part's pose, the handle position, the TCP-to-handle vector and the open fraction),
        the CPU-sized check that a task can be learned without the point-cloud network
    :param record_dir: write every episode to ``<record_dir>/<trajectory_name>.h5/.json`` with ManiSkill's RecordEpisode
    :param env_kwargs: passed to ``gym.make`` (``split``, ``instance_ids``, ``reward_mode``, ...)
    """
    from mani_skill.utils.wrappers.flatten import FlattenActionSpaceWrapper

    import sb3_gasil.envs.maniskill  # noqa: F401  (registers the GASIL tasks)

    if source not in SOURCES:
        raise ValueError(f"source: expected one of {SOURCES}, got {source!r}")
    if obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode: expected one of {OBS_MODES}, got {obs_mode!r}")
    env_kwargs.setdefault("sim_backend", "physx_cpu")
    sim_obs_mode = "state" if obs_mode == "state" else ("pointcloud" if source == "camera" else "none")
    env = gym.make(env_id, obs_mode=sim_obs_mode, num_envs=1, **env_kwargs)
    if isinstance(env.unwrapped.single_action_space, gym.spaces.Dict):  # type: ignore[attr-defined]
        env = FlattenActionSpaceWrapper(env)
    if obs_mode == "pointcloud":
        env = PointCloudObservationWrapper(env, source=source, n_points=n_points, seed=pointcloud_seed)
    if record_dir is not None:
        from mani_skill.utils.wrappers.record import RecordEpisode

        env = RecordEpisode(
            env, output_dir=record_dir, save_trajectory=True, trajectory_name=trajectory_name, save_video=False,
            save_on_reset=False, record_reward=True, source_type="scripted_expert",
            source_desc="sb3_gasil scripted expert reading privileged state",
        )
    return SB3Adapter(env)
