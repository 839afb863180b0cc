"""FastDrawer's point clouds, sampled on an instance's boxes, and its top-view image."""

from __future__ import annotations

import numpy as np

from sb3_gasil.envs.fast_drawer.instances import DrawerInstance


def box_surface(rng: np.random.Generator, n: int, lo: np.ndarray, hi: np.ndarray, faces: tuple[int, ...]) -> np.ndarray:
    """``n`` points on the chosen faces of an axis-aligned box (faces 0..5 = -x,+x,-y,+y,-z,+z), area-weighted."""
    size = hi - lo
    areas = [np.prod(np.delete(size, f // 2)) for f in faces]
    p = np.asarray(areas) / np.sum(areas)
    which = rng.choice(len(faces), size=n, p=p)
    pts = lo + rng.random((n, 3)) * size
    for i, f in enumerate(faces):
        pts[which == i, f // 2] = hi[f // 2] if f % 2 else lo[f // 2]
    return pts


def sample_cloud(inst: DrawerInstance, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """``n`` points of ``inst`` (body, target drawer, handle) and of the gripper, shuffled: the points (world frame, drawer
    closed; the gripper's about the gripper), ``(n, 1)`` flags of the drawer's and of the gripper's, colours and masks."""
    rot = inst.rotation
    n_handle, n_drawer, n_grip = max(16, n // 10), n // 4, max(8, n // 25)
    n_body = n - n_handle - n_drawer - n_grip
    d, w, h = inst.depth, inst.width, inst.height
    body = box_surface(rng, n_body, np.array([-d / 2, -w / 2, 0.0]), np.array([d / 2, w / 2, h]), (0, 2, 3, 5, 1))
    z0 = inst.target_drawer * inst.drawer_height
    # Body points on the target drawer's front belong to the drawer, so drop them.
    on_front = (body[:, 0] >= d / 2 - 1e-9) & (body[:, 2] >= z0) & (body[:, 2] <= z0 + inst.drawer_height)
    body[on_front, 0] = d / 2 - 0.5 * inst.travel  # they become the drawer cavity's back wall
    drawer = box_surface(
        rng, n_drawer, np.array([d / 2 - inst.travel, -w / 2 + 0.01, z0 + 0.01]),
        np.array([d / 2, w / 2 - 0.01, z0 + inst.drawer_height - 0.01]), (1, 2, 3, 4),
    )
    seg_a, seg_b = inst.handle_segment_local()
    t = inst.handle_thickness
    handle = box_surface(rng, n_handle, np.minimum(seg_a, seg_b) - t, np.maximum(seg_a, seg_b) + t, (0, 1, 2, 3, 4, 5))
    grip = box_surface(rng, n_grip, np.array([-0.015, -0.03, -0.015]), np.array([0.015, 0.03, 0.015]), (0, 1, 2, 3, 4, 5))

    local = np.concatenate([body, drawer, handle])
    world_static = local @ rot.T
    part = np.concatenate([np.zeros(n_body, int), np.ones(n_drawer, int), np.full(n_handle, 2), np.full(n_grip, 3)])
    order = rng.permutation(n)
    part = part[order]
    base = np.concatenate([world_static, grip @ rot.T])[order]
    colors = np.array([inst.body_rgb, inst.drawer_rgb, inst.handle_rgb, (200, 200, 200)], dtype=np.int16)
    noise = rng.integers(-8, 9, size=(n, 3))
    mask = np.stack([part == 1, part == 2], axis=1).astype(np.uint8)  # target drawer, handle
    return (base.astype(np.float32), ((part == 1) | (part == 2)).astype(np.float32)[:, None],
            (part == 3).astype(np.float32)[:, None], np.clip(colors[part] + noise, 0, 255).astype(np.uint8), mask)


def top_view(inst: DrawerInstance, handle: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """A 160 x 160 top view of ``inst`` with its ``handle`` point and the ``gripper`` (a debugging aid)."""
    img = np.full((160, 160, 3), 255, np.uint8)

    def pix(p: np.ndarray) -> tuple[int, int]:
        return int(80 + p[0] * 100), int(80 - p[1] * 100)

    rot = inst.rotation
    for u in np.linspace(-0.5, 0.5, 60):
        for v in (-0.5, 0.5):
            for corner in (np.array([u * inst.depth, v * inst.width, 0]), np.array([v * inst.depth, u * inst.width, 0])):
                x, y = pix(rot @ corner)
                if 0 <= x < 160 and 0 <= y < 160:
                    img[y, x] = inst.body_rgb
    for p, color in ((handle, inst.handle_rgb), (gripper, (0, 0, 0))):
        x, y = pix(p)
        img[max(0, y - 2) : y + 3, max(0, x - 2) : x + 3] = color
    return img
