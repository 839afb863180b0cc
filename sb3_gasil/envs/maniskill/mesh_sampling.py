"""Points sampled on the collision shapes of the bodies of every ManiSkill scene, moved with the bodies' poses.

:class:`MeshSampler` keeps one pool of ``n_pool`` surface points per scene, every scene's pool the same size, so
that the pools of all B scenes are ``(B, P, ...)`` tensors on the env's device. Each step it reads the poses of
all bodies of all scenes at once (one ``pose.raw_pose`` read per ManiSkill object, which is already batched over
the scenes the object lives in, and one gather into ``(B, G_max, 7)``) and moves the drawn points with one batched
rotation and translation: nothing loops over scenes and nothing leaves the device.

:meth:`MeshSampler.from_env` collects the bodies of an env; the constructor itself needs only meshes (as
:class:`BodySurface`) and objects that have a ``pose.raw_pose``.

Two layouts of the pool (:mod:`sb3_gasil.common.point_sampling`):

- ``"area"``: every body's share of the pool follows its surface area (at least one point each), and each step
  draws N of the P points uniformly;
- ``"balanced"``: the task masks' bodies are the pool's groups (each body tagged with its mask, the rest form
  one group); each scene's N points are split among the groups once per build by the balanced rule, with the
  groups' surface areas as their sizes, and each group's pool holds ``P // N`` times its points, so that even a
  small handle has several times its minimum of distinct candidates. Each step then draws each group's points
  without replacement from its own part of the pool, all scenes at once (one ``rand``, one ``argsort`` and one
  ``gather``, as the uniform draw).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Optional, Sequence, Union

import numpy as np
import sapien
import torch
import trimesh
from mani_skill.utils.geometry.trimesh_utils import get_component_meshes

from sb3_gasil.common.point_sampling import balanced_counts, proportional_counts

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
    :param group: the task mask the surface belongs to (the balanced layout), ``-1`` for none
    """

    scene: int
    source: int
    pose_row: int
    mesh: Any
    rgb: np.ndarray
    seg_id: int
    group: int = -1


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
    :param n_masks: K, the task masks of the balanced layout; ``None``: the area layout
    :param n_points: N, points per draw of the balanced layout (``P >= N``)
    """

    def __init__(self, objects: Sequence[Any], bodies: Sequence[BodySurface], num_scenes: int, n_pool: int,
                 rng: np.random.Generator, device: Union[str, torch.device] = "cpu", n_masks: Optional[int] = None,
                 n_points: Optional[int] = None) -> None:
        self.objects = list(objects)
        self.num_scenes, self.n_pool = int(num_scenes), int(n_pool)
        self.device = torch.device(device)
        self.n_masks = None if n_masks is None else int(n_masks)
        self.n_points = None if n_points is None else int(n_points)
        if self.n_masks is not None and (self.n_points is None or not 1 <= self.n_points <= self.n_pool):
            raise ValueError(f"n_points: the balanced layout needs 1 <= n_points <= n_pool={self.n_pool}, got {n_points}")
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
        #: the CPU simulation's direct pose reader (:class:`CpuPoseReader`), ``None`` where each step reads ``pose.raw_pose``
        self.cpu_poses = CpuPoseReader.of(self.objects, self._n_pose_rows)
        # slots of scenes with fewer bodies than G_max read row 0: no point rides on them
        pose_rows = np.zeros((self.num_scenes, self.n_slots), np.int64)
        local = np.empty((self.num_scenes, self.n_pool, 3), np.float32)
        slot = np.empty((self.num_scenes, self.n_pool), np.int64)
        rgb = np.empty((self.num_scenes, self.n_pool, 3), np.uint8)
        seg = np.empty((self.num_scenes, self.n_pool), np.int64)
        # balanced layout: each pool point's group (sorted within a scene), and where each of the N drawn points
        # is read from in the group-sorted pool
        pool_group = np.zeros((self.num_scenes, self.n_pool), np.int64)
        draw_pos = np.zeros((self.num_scenes, self.n_points or 0), np.int64)
        draw_counts = np.zeros((self.num_scenes, (self.n_masks or 0) + 1), np.int64)
        for scene, items in enumerate(self.bodies):
            for g, body in enumerate(items):
                n_rows = rows[body.source]
                if n_rows > 1 and not 0 <= body.pose_row < n_rows:
                    raise ValueError(f"BodySurface.pose_row: expected 0 <= pose_row < {n_rows} (the rows of object "
                                     f"{body.source}'s raw_pose), got {body.pose_row}")
                pose_rows[scene, g] = offsets[body.source] + (body.pose_row if n_rows > 1 else 0)
            if self.n_masks is None:
                order, counts = list(range(len(items))), pool_counts(np.array([b.mesh.area for b in items]), self.n_pool)
            else:
                order, counts, draw_counts[scene], group_pool = self._balanced_pool(scene, items)
                pool_group[scene] = np.repeat(np.arange(len(group_pool)), group_pool)
                starts = np.concatenate([[0], np.cumsum(group_pool)[:-1]])
                draw_pos[scene] = np.concatenate([starts[k] + np.arange(c) for k, c in enumerate(draw_counts[scene])])
            start = 0
            for g, count in zip(order, counts):
                body = items[g]
                end = start + int(count)
                local[scene, start:end], _ = trimesh_sample(body.mesh, int(count), rng)
                slot[scene, start:end] = g
                rgb[scene, start:end] = body.rgb
                seg[scene, start:end] = body.seg_id
                start = end
        #: balanced layout: points per group of each scene's draw, ``(B, K + 1)`` (masks, then everything else)
        self.draw_counts = draw_counts
        self._pool_group = torch.from_numpy(pool_group).to(self.device, torch.float32)
        self._draw_pos = torch.from_numpy(draw_pos).to(self.device)
        self._pose_rows = torch.from_numpy(pose_rows).to(self.device)
        self.local_points = torch.from_numpy(local).to(self.device)
        self.body_slot = torch.from_numpy(slot).to(self.device)
        self.rgb = torch.from_numpy(rgb).to(self.device)
        self.seg = torch.from_numpy(seg).to(self.device)

    def _balanced_pool(self, scene: int, items: list[BodySurface]) -> tuple[list[int], np.ndarray, np.ndarray,
                                                                             np.ndarray]:
        """A scene's bodies in pool order (each mask's, then the rest), their pool points, the scene's points per
        group in each draw (the balanced rule on the groups' areas) and each group's pool points."""
        k_masks, n_points = int(self.n_masks or 0), int(self.n_points or 1)
        group_of = [body.group if 0 <= body.group < k_masks else k_masks for body in items]
        area = np.array([body.mesh.area for body in items])
        sizes = np.bincount(group_of, weights=area, minlength=k_masks + 1)
        draw = balanced_counts(sizes[:k_masks], float(sizes[k_masks]), n_points, finite=False)
        factor = self.n_pool // n_points
        group_pool = draw * factor
        group_pool[k_masks] = self.n_pool - int(group_pool[:k_masks].sum())
        order: list[int] = []
        counts: list[np.ndarray] = []
        for k in range(k_masks + 1):
            members = [g for g, grp in enumerate(group_of) if grp == k]
            pool = int(group_pool[k])
            if not members:
                if pool > 0:
                    raise ValueError(f"scene {scene}: the balanced layout needs bodies outside the task masks, got none")
                continue
            order += members
            if pool >= len(members):
                counts.append(pool_counts(area[members], pool))
            else:  # a tiny N: fewer pool points than bodies, the small bodies go without
                counts.append(proportional_counts(area[members], pool, np.full(len(members), np.inf)))
        return order, np.concatenate(counts), draw, group_pool

    def balanced_indices(self, generator: torch.Generator) -> torch.Tensor:
        """The balanced draw: pool indices ``(B, N)``, each scene's groups their :attr:`draw_counts`, each group's
        points without replacement from its own part of the pool; all scenes at once."""
        if self.n_masks is None:
            raise RuntimeError("MeshSampler: balanced_indices needs the balanced layout (n_masks and n_points)")
        keys = torch.rand((self.num_scenes, self.n_pool), generator=generator, device=self.device)
        # keys in [group, group + 1): sorting keeps each group's part of the pool and shuffles within it
        order = (keys + self._pool_group).argsort(dim=1)
        return order.gather(1, self._draw_pos)

    @classmethod
    def from_env(cls, env: Any, n_pool: int, rng: np.random.Generator, parts: Optional[Sequence[Any]] = None,
                 n_points: Optional[int] = None) -> MeshSampler:
        """The bodies of every scene of the unwrapped ManiSkill ``env``: its segmentation map's actors and links
        with a collision surface, less the ground and the hidden objects.

        :param env: the unwrapped ManiSkill env
        :param n_pool: P, points per scene
        :param rng: draws the samples
        :param parts: the task masks (:class:`~sb3_gasil.envs.maniskill.parts.TaskPart`) for the balanced layout;
            ``None``: the area layout. A part narrowed to a box of its link gets the link's faces inside the box
            as a surface of its own
        :param n_points: N, with ``parts``
        """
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
                body = BodySurface(int(scene), len(objects), j, mesh, _rgb_of(obj, j), int(seg_ids[j]))
                found += [body] if parts is None else _tagged(body, parts)
            if found:  # objects without a surface are not read each step
                objects.append(obj)
                bodies += found
        if parts is None:
            return cls(objects, bodies, env.num_envs, n_pool, rng, env.device)
        return cls(objects, bodies, env.num_envs, n_pool, rng, env.device, n_masks=len(parts), n_points=n_points)

    def pool_size(self, scene: int = 0) -> int:
        """Points in a scene's pool: ``n_pool``, the same for every scene."""
        return self.n_pool

    def body_poses(self) -> torch.Tensor:
        """Current pose of every body slot of every scene, ``(B, G_max, 7)``: one read per object, one gather."""
        if self.cpu_poses is not None:
            return self.cpu_poses.read().to(self.device)[self._pose_rows]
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


class CpuPoseReader:
    """Every pose row of a sampler's objects on the CPU simulation, read straight from SAPIEN's entities.

    On ``physx_cpu`` a ManiSkill object's ``pose`` builds a batched ``Pose`` from a list of ``sapien.Pose`` (two
    tensors made and stacked per object, about 45 us each); the mesh source reads every body each step, so that is
    most of the wrapper's time. This reader keeps the entities of all rows, in the order of the objects' ``raw_pose``
    rows, and copies their poses into one preallocated array: the same float32 values, one tensor per step. Every
    row is read every step, static actors too (a task may place one at reset).

    :param entities: per pose row, the entity whose ``pose`` (a ``sapien.Pose``) it is
    """

    def __init__(self, entities: Sequence[Any]) -> None:
        self._entities = list(entities)
        self._buffer = np.zeros((len(self._entities), 7), np.float32)
        self._tensor = torch.from_numpy(self._buffer)  # shares the buffer's memory

    @classmethod
    def of(cls, objects: Sequence[Any], n_rows: int) -> Optional[CpuPoseReader]:
        """A reader for ManiSkill ``objects`` (actors and links) on a CPU scene; ``None`` where it does not apply (the
        GPU simulation, or objects that are not ManiSkill's), and those keep reading ``pose.raw_pose``."""
        entities: list[Any] = []
        for obj in objects:
            scene = getattr(obj, "scene", None)
            if scene is None or getattr(scene, "gpu_sim_enabled", True) or not hasattr(obj, "_objs"):
                return None
            for item in obj._objs:  # an actor's items are entities, a link's are components of one
                entities.append(item.entity if hasattr(item, "entity") else item)
        return cls(entities) if len(entities) == n_rows else None

    def __len__(self) -> int:
        """Pose rows read per step."""
        return len(self._entities)

    def read(self) -> torch.Tensor:
        """The current poses, ``(rows, 7)`` float32 (positions, then (w, x, y, z) quaternions), in the reader's own
        buffer: valid until the next read (the sampler's gather copies it)."""
        buffer = self._buffer
        for r, entity in enumerate(self._entities):
            pose = entity.pose
            buffer[r, :3] = pose.p
            buffer[r, 3:] = pose.q
        return self._tensor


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


#: how far outside a part's box a point still counts as on the part (as :func:`~sb3_gasil.envs.maniskill.parts.part_masks`)
BOX_TOLERANCE = 0.005


def _tagged(body: BodySurface, parts: Sequence[Any]) -> list[BodySurface]:
    """``body`` tagged with the last task part whose link it is in its scene; a part narrowed to a box takes the
    body's faces that lie wholly inside the box as a surface of its own (its points then all lie on the part)."""
    on = [k for k, part in enumerate(parts) if int(part.seg_ids[body.scene]) == body.seg_id]
    whole = [k for k in on if parts[k].local_boxes is None]
    rest: Any = body.mesh
    out: list[BodySurface] = []
    for k in on:
        if parts[k].local_boxes is None:
            continue
        lo, hi = (np.asarray(b, np.float64) for b in parts[k].local_boxes[body.scene])
        tri = rest.triangles
        inside = ((tri >= lo - BOX_TOLERANCE) & (tri <= hi + BOX_TOLERANCE)).all(axis=(1, 2))
        if not inside.any():
            continue
        region = rest.submesh([np.flatnonzero(inside)], append=True)
        if region.area > 0:
            out.append(replace(body, mesh=region, group=k))
        if inside.all():
            rest = None
            break
        rest = rest.submesh([np.flatnonzero(~inside)], append=True)
    if rest is not None and rest.area > 0:
        out.insert(0, replace(body, mesh=rest, group=whole[-1] if whole else -1))
    return out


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
