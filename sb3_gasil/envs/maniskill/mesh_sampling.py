"""Points sampled on the collision shapes of a ManiSkill scene's bodies, moved with the bodies' poses."""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
import trimesh
from mani_skill.utils.geometry.trimesh_utils import get_component_meshes


class MeshSampler:
    """Surface samples of every body of every scene, in their own frames."""

    def __init__(self, env: Any, n_pool: int, rng: np.random.Generator) -> None:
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
