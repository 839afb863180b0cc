"""Task parts: per scene, the link whose points belong to a task mask, optionally narrowed to a box in the link's
frame (a handle that is a mesh inside a bigger link, as in ManiSkill's own PartNet-Mobility cabinets)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np
import torch
from mani_skill.utils.structs import Link


@dataclass
class TaskPart:
    """One task mask: per scene, the link of the part and optionally a box (link frame) it is narrowed to."""

    links: Sequence[Any]
    local_boxes: Optional[np.ndarray] = None  # (n_scenes, 2, 3): low and high corners
    #: the part's segmentation id in each scene ``(n_scenes,)``, read once (a link's id is fixed at build)
    seg_ids: torch.Tensor = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.seg_ids = torch.tensor([int(link.per_scene_id.reshape(-1)[0]) for link in self.links], dtype=torch.long)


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
    raise TypeError(f"{type(env).__name__} names no task parts: give it a part_links attribute or pass parts= to "
                    "PointCloudObservationWrapper")


def _scene_link(merged: Any, i: int) -> Any:
    """The single-scene view ``i`` of a (possibly merged) ManiSkill Link."""
    if len(merged._objs) == 1:
        return merged
    return Link.create([merged._objs[i]], merged.scene, merged._scene_idxs[i : i + 1])


def part_masks(parts: Sequence[TaskPart], xyz: torch.Tensor, seg: torch.Tensor) -> torch.Tensor:
    """``(B, N, K)`` uint8 on the points' device: which points (``xyz`` ``(B, N, 3)``, segmentation ids ``seg``
    ``(B, N)``) are on each part. One comparison for all scenes per part; a part narrowed to a box (ManiSkill's
    PartNet cabinets) is narrowed scene by scene."""
    masks = torch.zeros((*seg.shape, len(parts)), dtype=torch.uint8, device=seg.device)
    for k, part in enumerate(parts):
        if part.seg_ids.device != seg.device:  # once: the ids then stay on the points' device
            part.seg_ids = part.seg_ids.to(seg.device)
        sel = seg == part.seg_ids[:, None]
        if part.local_boxes is not None:
            for i in range(seg.shape[0]):
                m = part.links[i].pose.to_transformation_matrix()[0].to(xyz.device)
                local = (xyz[i] - m[:3, 3]) @ m[:3, :3]
                lo, hi = (torch.from_numpy(b).to(xyz.device) for b in part.local_boxes[i])
                sel[i] &= ((local >= lo - 0.005) & (local <= hi + 0.005)).all(dim=1)
        masks[..., k] = sel.to(torch.uint8)
    return masks
