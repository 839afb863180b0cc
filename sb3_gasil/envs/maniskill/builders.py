"""Turn seeded instances into SAPIEN articulations (one per parallel scene).

Everything is built from boxes, cylinders and spheres, with collision and
visual shapes alike, so the camera and the mesh-sampled point clouds see the
same surfaces. Handles are links of their own (fixed joints) so per-link
segmentation gives their mask.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np
import sapien
from transforms3d.euler import euler2quat

from sb3_gasil.envs.maniskill.instances import BucketInstance, CabinetInstance, ChairInstance, HandleSpec

ArrayLike = Sequence[float] | np.ndarray


def _material(rgb: Sequence[int]) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[c / 255.0 for c in rgb] + [1.0], roughness=0.7)


def add_box(link: Any, centre: ArrayLike, size: ArrayLike, rgb: Sequence[int], q: Optional[ArrayLike] = None,
            physx_material: Optional[sapien.physx.PhysxMaterial] = None, density: float = 500.0) -> None:
    """A box of full ``size`` at ``centre`` (link frame), collision and visual."""
    pose = sapien.Pose(p=[float(v) for v in centre], q=[1, 0, 0, 0] if q is None else [float(v) for v in q])
    half = [max(0.5 * float(s), 1e-3) for s in size]
    link.add_box_collision(pose=pose, half_size=half, material=physx_material, density=density)
    link.add_box_visual(pose=pose, half_size=half, material=_material(rgb))


def add_sphere(link: Any, centre: ArrayLike, radius: float, rgb: Sequence[int],
               physx_material: Optional[sapien.physx.PhysxMaterial] = None, density: float = 500.0) -> None:
    pose = sapien.Pose(p=[float(v) for v in centre])
    link.add_sphere_collision(pose=pose, radius=radius, material=physx_material, density=density)
    link.add_sphere_visual(pose=pose, radius=radius, material=_material(rgb))


def add_cylinder(link: Any, centre: ArrayLike, radius: float, length: float, rgb: Sequence[int], q: ArrayLike,
                 density: float = 500.0) -> None:
    """A cylinder whose axis is the x axis of ``q``."""
    pose = sapien.Pose(p=[float(v) for v in centre], q=[float(v) for v in q])
    link.add_cylinder_collision(pose=pose, radius=radius, half_length=0.5 * length, density=density)
    link.add_cylinder_visual(pose=pose, radius=radius, half_length=0.5 * length, material=_material(rgb))


def _handle_geometry(link: Any, h: HandleSpec) -> None:
    """The handle in its own link frame: origin on the plate's outer face, x out of it."""
    t = h.thickness
    if h.round:
        along_x, along_z = euler2quat(0, 0, 0), euler2quat(0, -np.pi / 2, 0)
        if h.kind == "knob":
            add_cylinder(link, [0.5 * h.standoff, 0, 0], 0.5 * t, h.standoff, h.rgb, along_x)
            add_cylinder(link, [h.standoff, 0, 0], 0.5 * h.length, 0.012, h.rgb, along_x)
            return
        add_cylinder(link, [h.standoff, 0, 0], 0.5 * t, h.length + t, h.rgb, along_z)
        for end in (-1, 1):
            add_cylinder(link, [0.5 * h.standoff, 0, end * 0.5 * h.length], 0.5 * t, h.standoff, h.rgb, along_x)
        return
    if h.kind == "knob":
        add_box(link, [0.5 * h.standoff, 0, 0], [h.standoff, t, t], h.rgb)
        add_box(link, [h.standoff, 0, 0], [0.012, h.length, h.length], h.rgb)
        return
    along = 1 if h.kind == "hbar" else 2
    size = [t, t, t]
    size[along] = h.length + t
    add_box(link, [h.standoff, 0, 0], size, h.rgb)
    for end in (-1, 1):
        c = [0.5 * h.standoff, 0.0, 0.0]
        c[along] = end * 0.5 * h.length
        add_box(link, c, [h.standoff, t, t], h.rgb)


def _articulation_builder(scene: Any, scene_idx: int) -> Any:
    """An articulation builder for scene ``scene_idx``, at the origin (the task places it on reset)."""
    builder = scene.create_articulation_builder()
    builder.set_scene_idxs([scene_idx])
    builder.initial_pose = sapien.Pose(p=[0, 0, 0])
    return builder


def _links(art: Any, name: str, *link_names: str) -> list[Any]:
    """The built links named ``link_names`` (ManiSkill may prefix them with the articulation's name)."""
    by_name = {link.name: link for link in art.links}
    prefix = f"{name}_" if f"{name}_{link_names[0]}" in by_name else ""
    return [by_name[prefix + n] for n in link_names]


@dataclass
class BuiltCabinet:
    """What the task needs of a built cabinet, per scene."""

    articulation: Any
    target_link: Any
    target_handle: Any


def build_cabinet(scene: Any, inst: CabinetInstance, name: str, scene_idx: int) -> BuiltCabinet:
    """Build ``inst`` as a fixed-root articulation in scene ``scene_idx`` (cabinet frame = root frame)."""
    builder = _articulation_builder(scene, scene_idx)
    w, d, hgt, wall, z0 = inst.width, inst.depth, inst.height, inst.wall, inst.leg_height
    body = builder.create_link_builder()
    body.set_name("body")
    col = inst.body_rgb
    top = z0 + hgt
    add_box(body, [0, 0, z0 + 0.5 * wall], [d, w, wall], col)  # bottom
    add_box(body, [0, 0, top - 0.5 * wall], [d, w, wall], col)  # top
    add_box(body, [-0.5 * d + 0.5 * wall, 0, z0 + 0.5 * hgt], [wall, w, hgt], col)  # back
    for side in (-1, 1):
        add_box(body, [0, side * (0.5 * w - 0.5 * wall), z0 + 0.5 * hgt], [d, wall, hgt], col)
    if z0 > 0.01:
        for sx in (-1, 1):
            for sy in (-1, 1):
                add_box(body, [sx * (0.5 * d - 0.03), sy * (0.5 * w - 0.03), 0.5 * z0], [0.03, 0.03, z0], col)
    links = []
    for i in range(inst.n_parts):
        centre, size = inst.part_box(i)
        link = builder.create_link_builder(body)
        link.set_name(f"{inst.kind}_{i}")
        if inst.kind == "drawer":
            inner_d = d - 2 * wall - 0.01
            link.set_joint_name(f"drawer_joint_{i}")
            link.set_joint_properties(
                "prismatic", limits=[[0.0, inst.travel]], pose_in_parent=sapien.Pose(p=centre),
                pose_in_child=sapien.Pose(), friction=0.05, damping=1.0,
            )
            pc = inst.part_rgb
            add_box(link, [0, 0, 0], size, pc)  # front plate
            sw, sh = size[1] - 2 * wall - 0.01, size[2] - 0.02
            back_x = -0.5 * wall - inner_d
            add_box(link, [0.5 * back_x, 0, -0.5 * sh + 0.5 * wall], [inner_d, sw, wall], pc)  # bottom
            add_box(link, [back_x, 0, 0], [wall, sw, sh], pc)  # back
            for side in (-1, 1):
                add_box(link, [0.5 * back_x, side * 0.5 * (sw - wall), 0], [inner_d, wall, 0.6 * sh], pc)
            if i > 0:  # a divider between drawers
                add_box(body, [0, 0, centre[2] - 0.5 * size[2] - 0.003], [d - wall, w - 2 * wall, 0.006], col)
        else:
            side = inst.hinge_sides[i]
            hinge = centre + np.array([0.5 * size[0], side * 0.5 * size[1], 0.0])
            q = euler2quat(0, -side * np.pi / 2, 0)
            link.set_joint_name(f"door_joint_{i}")
            link.set_joint_properties(
                "revolute", limits=[[0.0, inst.travel]], pose_in_parent=sapien.Pose(p=hinge, q=q),
                pose_in_child=sapien.Pose(q=q), friction=0.05, damping=0.5,
            )
            add_box(link, [-0.5 * size[0], -side * 0.5 * size[1], 0], size, inst.part_rgb)
        links.append(link)
        if i != inst.target:
            continue  # only the target part has a handle, so nothing hangs over the way to it
        handle = builder.create_link_builder(link)
        handle.set_name(f"handle_{i}")
        if inst.kind == "drawer":
            offset = [0.5 * size[0], inst.handle.y, inst.handle.z]
        else:
            # the door link's origin is its hinge; the plate centre lies -side * w/2 from it
            offset = [0.0, inst.handle.y - inst.hinge_sides[i] * 0.5 * size[1], inst.handle.z]
        handle.set_joint_name(f"handle_joint_{i}")
        handle.set_joint_properties("fixed", limits=[], pose_in_parent=sapien.Pose(p=offset), pose_in_child=sapien.Pose())
        _handle_geometry(handle, inst.handle)
    art = builder.build(name=name, fix_root_link=True)
    target_link, handle_link = _links(art, name, f"{inst.kind}_{inst.target}", f"handle_{inst.target}")
    return BuiltCabinet(art, target_link, handle_link)


@dataclass
class BuiltChair:
    articulation: Any
    seat: Any
    back: Any


def build_chair(scene: Any, inst: ChairInstance, name: str, scene_idx: int) -> BuiltChair:
    """A free-rooted chair: seat (with column and star base) as root, the back fixed to it, free-spinning casters."""
    builder = _articulation_builder(scene, scene_idx)
    wheel_mat = sapien.physx.PhysxMaterial(static_friction=0.05, dynamic_friction=0.05, restitution=0.0)
    seat = builder.create_link_builder()
    seat.set_name("seat")
    base_z = 2 * inst.wheel_r + 0.02
    add_box(seat, [0, 0, inst.seat_h - 0.5 * inst.seat_t], [inst.seat_d, inst.seat_w, inst.seat_t], inst.seat_rgb, density=300)
    col_h = inst.seat_h - inst.seat_t - base_z
    add_box(seat, [0, 0, base_z + 0.5 * col_h], [0.05, 0.05, col_h], inst.frame_rgb, density=300)
    for k in range(inst.n_legs):
        a = 2 * np.pi * k / inst.n_legs
        c = [0.5 * inst.leg_len * np.cos(a), 0.5 * inst.leg_len * np.sin(a), base_z]
        add_box(seat, c, [inst.leg_len, 0.035, 0.025], inst.frame_rgb, q=euler2quat(0, 0, a), density=300)
        # casters: low-friction spheres at the leg ends
        add_sphere(seat, [inst.leg_len * np.cos(a), inst.leg_len * np.sin(a), inst.wheel_r], inst.wheel_r,
                   inst.frame_rgb, physx_material=wheel_mat, density=300)
    back = builder.create_link_builder(seat)
    back.set_name("back")
    back_x = -0.5 * inst.seat_d + 0.5 * inst.back_t
    back.set_joint_name("back_joint")
    back.set_joint_properties(
        "fixed", limits=[], pose_in_parent=sapien.Pose(p=[back_x, 0, inst.seat_h], q=euler2quat(0, -inst.back_tilt, 0)),
        pose_in_child=sapien.Pose(),
    )
    add_box(back, [0, 0, 0.5 * inst.back_h], [inst.back_t, inst.seat_w, inst.back_h], inst.seat_rgb, density=300)
    art = builder.build(name=name, fix_root_link=False)
    return BuiltChair(art, *_links(art, name, "seat", "back"))


@dataclass
class BuiltBucket:
    articulation: Any
    body: Any
    handle: Any


def build_bucket(scene: Any, inst: BucketInstance, name: str, scene_idx: int) -> BuiltBucket:
    """A free-rooted bucket: a polygonal wall with a bottom, and a bail handle on a revolute pivot."""
    builder = _articulation_builder(scene, scene_idx)
    body = builder.create_link_builder()
    body.set_name("body")
    r, h, t, n = inst.radius, inst.height, inst.wall, inst.n_sides
    side_len = 2 * r * np.tan(np.pi / n) + t
    for k in range(n):
        a = 2 * np.pi * (k + 0.5) / n
        add_box(body, [r * np.cos(a), r * np.sin(a), 0.5 * h], [t, side_len, h], inst.body_rgb, q=euler2quat(0, 0, a), density=400)
    add_box(body, [0, 0, 0.5 * t], [2 * r, 2 * r, t], inst.body_rgb, density=400)
    handle = builder.create_link_builder(body)
    handle.set_name("handle")
    handle.set_joint_name("handle_joint")
    # pivots on the rim at +-x; the bail swings about the x axis
    handle.set_joint_properties(
        "revolute", limits=[[-1.4, 1.4]], pose_in_parent=sapien.Pose(p=[0, 0, h - 0.02]), pose_in_child=sapien.Pose(),
        friction=0.02, damping=0.01,
    )
    rr = r + t + 0.006
    arc = 9  # segments of a low arch (30% of the radius high), which clears the hands pinching the rim
    for k in range(arc):
        a0, a1 = np.pi * k / arc, np.pi * (k + 1) / arc
        p0 = np.array([rr * np.cos(a0), 0.0, 0.3 * rr * np.sin(a0)])
        p1 = np.array([rr * np.cos(a1), 0.0, 0.3 * rr * np.sin(a1)])
        mid, seg = 0.5 * (p0 + p1), p1 - p0
        ang = np.arctan2(seg[2], seg[0])
        add_box(handle, mid, [float(np.linalg.norm(seg)) + 2 * inst.handle_r, 2 * inst.handle_r, 2 * inst.handle_r],
                inst.handle_rgb, q=euler2quat(0, -ang, 0), density=200)
    art = builder.build(name=name, fix_root_link=False)
    return BuiltBucket(art, *_links(art, name, "body", "handle"))
