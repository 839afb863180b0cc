"""Points sampled on the collision shapes of the bodies of every ManiSkill scene, moved with the bodies' poses.

:class:`MeshSampler` keeps one pool of ``n_pool`` surface points per scene, every scene's pool the same size, so
that the pools of all B scenes are ``(B, P, ...)`` tensors on the env's device. Each step it reads the poses of
all bodies of all scenes at once (one ``pose.raw_pose`` read per ManiSkill object, which is already batched over
the scenes the object lives in, and one gather into ``(B, G_max, 7)``) and moves the drawn points with one batched
rotation and translation: nothing loops over scenes and nothing leaves the device.

:meth:`MeshSampler.from_env` collects the bodies of an env; the constructor itself needs only meshes (as
:class:`BodySurface`) and objects that have a ``pose.raw_pose``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence, Union

import numpy as np
import sapien
import torch
import trimesh
from mani_skill.utils.geometry.trimesh_utils import get_component_meshes

Points = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


@dataclass(frozen=True)
class BodySurface:
    """One body of one scene: its collision surface in the body's frame, and where its pose is read.

    :param scene: the scene the body is in
    :param source: which of the sampler's ``objects`` holds the body's pose
    :param pose_row: the body's row in that object's ``pose.raw_pose``
    :param mesh: the body's collision shapes as one ``trimesh.Trimesh``, in the body's frame
    :param rgb: the points' colour, ``(3,)`` uint8
    :param seg_id: the points' segmentation id
    """

    scene: int
    source: int
    pose_row: int
    mesh: Any
    rgb: np.ndarray
    seg_id: int


class MeshSampler:
    """Surface samples of every body of every scene, in the bodies' frames: ``n_pool`` per scene.

    The pool is ``local_points`` ``(B, P, 3)`` float32, ``body_slot`` ``(B, P)`` (which of its scene's bodies,
    in the order of ``bodies[scene]``, a point rides on), ``rgb`` ``(B, P, 3)`` uint8 and ``seg`` ``(B, P)``
    int64, all on ``device``.

    :param objects: the pose sources: each has ``pose.raw_pose``, ``(rows, 7)`` positions and (w, x, y, z)
        quaternions, a row per scene the object lives in, or one row that all of them share (a static actor on
        the GPU backend)
    :param bodies: the bodies to sample; every scene needs at least one
    :param num_scenes: B
    :param n_pool: P, points per scene, at least one per body
    :param rng: draws the samples
    :param device: where the pool and the world points live (the env's device)
    """

    def __init__(self, objects: Sequence[Any], bodies: Sequence[BodySurface], num_scenes: int, n_pool: int,
                 rng: np.random.Generator, device: Union[str, torch.device] = "cpu") -> None:
        self.objects = list(objects)
        self.num_scenes, self.n_pool = int(num_scenes), int(n_pool)
        self.device = torch.device(device)
        self.bodies: list[list[BodySurface]] = [[] for _ in range(self.num_scenes)]
        for body in bodies:
            if not 0 <= body.scene < self.num_scenes:
                raise ValueError(f"BodySurface.scene: expected 0 <= scene < {self.num_scenes}, got {body.scene}")
            self.bodies[body.scene].append(body)
        for scene, items in enumerate(self.bodies):
            if not items:
                raise ValueError(f"scene {scene}: expected at least one body with a collision surface, got none")
            if len(items) > self.n_pool:
                raise ValueError(f"n_pool: expected at least one point for each of the {len(items)} bodies of scene "
                                 f"{scene}, got n_pool={self.n_pool}")
        self.n_slots = max(len(items) for items in self.bodies)  # G_max
        # Each step concatenates every object's raw_pose once; a body's pose is one row of that. The row counts are
        # read here, at build time: they do not change between steps.
        rows = [int(obj.pose.raw_pose.shape[0]) for obj in self.objects]
        offsets = np.concatenate([[0], np.cumsum(rows, dtype=np.int64)])
        self._n_pose_rows = int(offsets[-1])
        # slots of scenes with fewer bodies than G_max read row 0: no point rides on them
        pose_rows = np.zeros((self.num_scenes, self.n_slots), np.int64)
        local = np.empty((self.num_scenes, self.n_pool, 3), np.float32)
        slot = np.empty((self.num_scenes, self.n_pool), np.int64)
        rgb = np.empty((self.num_scenes, self.n_pool, 3), np.uint8)
        seg = np.empty((self.num_scenes, self.n_pool), np.int64)
        for scene, items in enumerate(self.bodies):
            counts = pool_counts(np.array([body.mesh.area for body in items]), self.n_pool)
            start = 0
            for g, (body, count) in enumerate(zip(items, counts)):
                n_rows = rows[body.source]
                if n_rows > 1 and not 0 <= body.pose_row < n_rows:
                    raise ValueError(f"BodySurface.pose_row: expected 0 <= pose_row < {n_rows} (the rows of object "
                                     f"{body.source}'s raw_pose), got {body.pose_row}")
                pose_rows[scene, g] = offsets[body.source] + (body.pose_row if n_rows > 1 else 0)
                end = start + int(count)
                local[scene, start:end], _ = trimesh_sample(body.mesh, int(count), rng)
                slot[scene, start:end] = g
                rgb[scene, start:end] = body.rgb
                seg[scene, start:end] = body.seg_id
                start = end
        self._pose_rows = torch.from_numpy(pose_rows).to(self.device)
        self.local_points = torch.from_numpy(local).to(self.device)
        self.body_slot = torch.from_numpy(slot).to(self.device)
        self.rgb = torch.from_numpy(rgb).to(self.device)
        self.seg = torch.from_numpy(seg).to(self.device)

    @classmethod
    def from_env(cls, env: Any, n_pool: int, rng: np.random.Generator) -> MeshSampler:
        """The bodies of every scene of the unwrapped ManiSkill ``env``: its segmentation map's actors and links
        with a collision surface, less the ground and the hidden objects."""
        hidden = getattr(env, "_hidden_objects", [])
        objects: list[Any] = []
        bodies: list[BodySurface] = []
        for _, obj in sorted(env.segmentation_id_map.items(), key=lambda kv: kv[0]):
            if getattr(obj, "name", "") == "ground" or any(obj is h for h in hidden):
                continue
            seg_ids = obj.per_scene_id.reshape(-1).tolist()
            found = []
            for j, scene in enumerate(obj._scene_idxs.reshape(-1).tolist()):
                meshes = get_component_meshes(obj._bodies[j])
                if not meshes:
                    continue
                mesh: Any = trimesh.util.concatenate(meshes)
                if mesh.area <= 0:
                    continue
                found.append(BodySurface(int(scene), len(objects), j, mesh, _rgb_of(obj, j), int(seg_ids[j])))
            if found:  # objects without a surface are not read each step
                objects.append(obj)
                bodies += found
        return cls(objects, bodies, env.num_envs, n_pool, rng, env.device)

    def pool_size(self, scene: int = 0) -> int:
        """Points in a scene's pool: ``n_pool``, the same for every scene."""
        return self.n_pool

    def body_poses(self) -> torch.Tensor:
        """Current pose of every body slot of every scene, ``(B, G_max, 7)``: one read per object, one gather."""
        raw = torch.cat([obj.pose.raw_pose for obj in self.objects])
        if raw.shape[0] != self._n_pose_rows:
            raise RuntimeError(f"MeshSampler: expected {self._n_pose_rows} pose rows from its {len(self.objects)} "
                               f"objects, got {raw.shape[0]}; rebuild the sampler after the scene changes")
        return raw.to(self.device)[self._pose_rows]

    def world_points(self, idx: torch.Tensor) -> torch.Tensor:
        """Pool points ``idx`` ``(B, N)`` of every scene at the bodies' current poses, ``(B, N, 3)``."""
        slot = self.body_slot.gather(1, idx)
        pose = self.body_poses().gather(1, slot.unsqueeze(-1).expand(-1, -1, 7))
        local = self.local_points.gather(1, idx.unsqueeze(-1).expand(-1, -1, 3))
        return quat_apply(pose[..., 3:], local) + pose[..., :3]

    def points(self, idx: torch.Tensor) -> Points:
        """Pool points ``idx`` ``(B, N)``: world xyz ``(B, N, 3)``, rgb ``(B, N, 3)`` uint8, segmentation ids ``(B, N)``."""
        rgb = self.rgb.gather(1, idx.unsqueeze(-1).expand(-1, -1, 3))
        return self.world_points(idx), rgb, self.seg.gather(1, idx)


def pool_counts(areas: np.ndarray, n_pool: int) -> np.ndarray:
    """Points per body, exactly ``n_pool`` in all: one each, the rest shared by area with largest-remainder rounding
    (the remainders left over go to the largest fractional parts, ties to the earlier body)."""
    areas = np.asarray(areas, dtype=np.float64)
    spare = int(n_pool) - len(areas)
    if len(areas) == 0 or spare < 0:
        raise ValueError(f"n_pool: expected at least one point for each of {len(areas)} bodies, got {n_pool}")
    quota = spare * areas / areas.sum()
    counts = np.floor(quota).astype(np.int64)
    order = np.argsort(counts - quota, kind="stable")  # largest fractional part first
    counts[order[: spare - int(counts.sum())]] += 1
    return counts + 1


def quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Vectors ``v`` ``(..., 3)`` rotated by unit quaternions ``q`` ``(..., 4)`` in (w, x, y, z) order."""
    w, u = q[..., :1], q[..., 1:]
    t = 2 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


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
