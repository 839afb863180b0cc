"""The robot's own frame: where its base stands, and world quantities turned into the base's heading.

A mobile robot's arm and base take their actions in the robot's frame (Fetch's arm in its torso's, its
base's speed along its heading), while the world-frame points and poses a policy sees turn with the base's
yaw. In the ``"robot"`` frame a point-cloud observation gives them as the robot sees them: points measured
from the TCP along the base's heading axes, the TCP pose relative to the base, the base's velocity along its
heading, and no world pose of the base at all (it tells nothing about where the object is).

A base is planar: ``(x, y, yaw)`` about the world's z axis. A mobile robot's comes from its three virtual root
joints (:data:`BASE_JOINTS`, as ManiSkill's Fetch and the project's dual-arm base name them), composed with its
root link's pose; a fixed robot's is its root link's pose (the fixed Panda's is the world's origin, so its
robot frame is the world frame). :func:`robot_parts` is a robot's proprioception in either frame.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import torch

#: a mobile base's virtual joints, in this order: forward along the world's x, y, and the turn about z
BASE_JOINTS = ("root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint")


def base_joint_indices(robot: Any) -> Optional[list[int]]:
    """Where :data:`BASE_JOINTS` sit in ``robot``'s qpos, or ``None`` for a robot without a mobile base."""
    names = [joint.name for joint in robot.get_active_joints()]
    if not all(name in names for name in BASE_JOINTS):
        return None
    return [names.index(name) for name in BASE_JOINTS]


def _yaw_of(q: torch.Tensor) -> torch.Tensor:
    """The yaw (about z) of ``(B, 4)`` ``wxyz`` quaternions."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def base_pose(robot: Any) -> torch.Tensor:
    """``(B, 3)``: the robot base's ``(x, y, yaw)`` in the world."""
    root = robot.pose
    xy, yaw = root.p[:, :2].float(), _yaw_of(root.q.float())
    idx = base_joint_indices(robot)
    if idx is None:
        return torch.cat([xy, yaw[:, None]], dim=-1)
    joints = robot.get_qpos()[:, idx].float()
    c, s = torch.cos(yaw), torch.sin(yaw)
    moved = torch.stack([c * joints[:, 0] - s * joints[:, 1], s * joints[:, 0] + c * joints[:, 1]], dim=-1)
    return torch.cat([xy + moved, (yaw + joints[:, 2])[:, None]], dim=-1)


def turn_into(vectors: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """World-frame ``vectors`` (``(B, ..., 2)`` or ``(B, ..., 3)``) along the axes of a frame turned by ``yaw`` (``(B,)``)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    while c.dim() < vectors.dim() - 1:
        c, s = c.unsqueeze(-1), s.unsqueeze(-1)
    x, y = vectors[..., 0], vectors[..., 1]
    turned = torch.stack([c * x + s * y, -s * x + c * y], dim=-1)
    return torch.cat([turned, vectors[..., 2:]], dim=-1)


def _quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], dim=-1)


def pose_in_base(raw_pose: torch.Tensor, base: torch.Tensor) -> torch.Tensor:
    """``(B, 7)`` world poses (``p``, ``q`` as ``wxyz``) relative to the base ``(B, 3)``: position from the base's
    centre along its heading axes, rotation after the base's yaw."""
    p = raw_pose[:, :3].float() - torch.cat([base[:, :2], torch.zeros_like(base[:, :1])], dim=-1)
    half = -0.5 * base[:, 2]
    undo_yaw = torch.stack([torch.cos(half), torch.zeros_like(half), torch.zeros_like(half), torch.sin(half)], dim=-1)
    return torch.cat([turn_into(p, base[:, 2]), _quat_mul(undo_yaw, raw_pose[:, 3:].float())], dim=-1)


def finger_joint_indices(robot: Any) -> list[int]:
    """Where ``robot``'s gripper finger joints (every active joint with ``finger`` in its name) sit in its qpos."""
    return [i for i, joint in enumerate(robot.get_active_joints()) if "finger" in joint.name]


def robot_parts(robot: Any, tcp_links: Sequence[Any], velocities: bool, frame: str,
                fingers: bool = True) -> list[torch.Tensor]:
    """One robot's proprioception: joint positions, joint velocities (unless not ``velocities``), each TCP's pose.

    In the ``"world"`` frame as the simulator gives them. In the ``"robot"`` frame a mobile base's world ``x, y,
    yaw`` leave the joint positions, its velocities are given along its heading (forward, leftward, turn rate),
    and each TCP pose is relative to the base (:func:`pose_in_base`). Without ``fingers`` the gripper's finger
    joints leave the positions and velocities: in demos the fingers move only once the gripper is told to close,
    so a policy that sees them can take a finger's first twitch for the order to close.
    """
    qpos = robot.get_qpos().float()
    qvel = robot.get_qvel().float()
    base, idx = (base_pose(robot), base_joint_indices(robot)) if frame == "robot" else (None, None)
    if velocities and base is not None and idx is not None:
        qvel = qvel.clone()
        qvel[:, idx[:2]] = turn_into(qvel[:, idx[:2]], base[:, 2])
    fingers_out = set() if fingers else set(finger_joint_indices(robot))
    qpos = qpos[:, [i for i in range(qpos.shape[-1]) if i not in fingers_out | set(idx or ())]]
    qvel = qvel[:, [i for i in range(qvel.shape[-1]) if i not in fingers_out]]
    parts = [qpos, *([qvel] if velocities else [])]
    return parts + [link.pose.raw_pose.float() if base is None else pose_in_base(link.pose.raw_pose, base)
                    for link in tcp_links]
