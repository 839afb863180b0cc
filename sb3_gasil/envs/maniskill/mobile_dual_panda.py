"""``mobile_dual_panda``: two Panda arms on one planar mobile base, a ManiSkill agent.

The robot is a URDF written here from ManiSkill's own ``panda_v2.urdf`` (its
meshes referenced by absolute path): a fixed ``root`` link, virtual joints
``root_x_axis_joint``, ``root_y_axis_joint`` (prismatic) and
``root_z_rotation_joint`` (continuous) carrying ``base_link``, as ManiSkill's
Fetch drives its base, and two Pandas fixed on the base at ``y = -0.35``
(``arm0_``) and ``y = +0.35`` (``arm1_``), facing the base's +x, their
``panda_link0`` on the floor as the fixed-base Pandas of the chair and bucket
tasks stand. The base is a visual plate without collision; the arms' feet
collide with everything but the ground (collision bit
:data:`BASE_COLLISION_BIT`, which the env sets on its ground too).

Controllers (``pd_ee_delta_pos``, the default, or ``pd_joint_delta_pos``): per
arm the Panda's own (TCP displacement of up to 10 cm in that arm's
``panda_link0`` frame, or joint deltas), then its mimic gripper, arm 0 first;
then the base: ManiSkill's ``PDBaseVelController`` (holonomic: forward and
leftward speed up to 1 m/s in the base's frame, turn rate up to 3.14 rad/s).
The flattened ``pd_ee_delta_pos`` action is 11-D: ``[arm0 (3), gripper0,
arm1 (3), gripper1, base (3)]``.
"""

from __future__ import annotations

import copy
import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET

import numpy as np
import sapien
from mani_skill import PACKAGE_ASSET_DIR
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDBaseVelControllerConfig,
    PDEEPosControllerConfig,
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
)
from mani_skill.agents.registration import register_agent
from mani_skill.utils.structs import Link

ARM_Y = 0.35  # the arms' offsets either side of the base's centre line
ARMS = ("arm0_", "arm1_")  # link and joint prefixes: arm 0 at -y, arm 1 at +y
BASE_JOINTS = ("root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint")
BASE_COLLISION_BIT = 30  # the arms' feet and the ground share it, so they do not collide
PANDA_URDF = f"{PACKAGE_ASSET_DIR}/robots/panda/panda_v2.urdf"
ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = ["panda_finger_joint1", "panda_finger_joint2"]

_VIRTUAL_LINK = '<link name="{}"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>'
_BASE = f"""
  <link name="root"/>
  {_VIRTUAL_LINK.format("root_x_link")}
  {_VIRTUAL_LINK.format("root_y_link")}
  <joint name="root_x_axis_joint" type="prismatic"><parent link="root"/><child link="root_x_link"/><axis xyz="1 0 0"/>
    <limit effort="500" lower="-20" upper="20" velocity="1.0"/></joint>
  <joint name="root_y_axis_joint" type="prismatic"><parent link="root_x_link"/><child link="root_y_link"/><axis xyz="0 1 0"/>
    <limit effort="500" lower="-20" upper="20" velocity="1.0"/></joint>
  <joint name="root_z_rotation_joint" type="continuous"><parent link="root_y_link"/><child link="base_link"/><axis xyz="0 0 1"/></joint>
  <link name="base_link">
    <inertial><mass value="40"/><inertia ixx="2" ixy="0" ixz="0" iyy="1" iyz="0" izz="2.5"/></inertial>
    <visual><origin xyz="-0.05 0 0.01"/><geometry><box size="0.45 1.0 0.02"/></geometry></visual>
  </link>
"""


def _arm_elements(prefix: str) -> list[ET.Element]:
    """The links and joints of ManiSkill's Panda, renamed with ``prefix``, its meshes referenced by absolute path."""
    root = ET.parse(PANDA_URDF).getroot()
    mesh_dir = os.path.dirname(PANDA_URDF)
    out = []
    for el in root:
        if el.tag not in ("link", "joint"):
            continue
        el = copy.deepcopy(el)
        el.set("name", prefix + el.get("name", ""))
        for tag in ("parent", "child"):
            for ref in el.iter(tag):
                ref.set("link", prefix + ref.get("link", ""))
        for ref in el.iter("mimic"):
            ref.set("joint", prefix + ref.get("joint", ""))
        for mesh in el.iter("mesh"):
            mesh.set("filename", os.path.join(mesh_dir, mesh.get("filename", "")))
        out.append(el)
    return out


def _write(name: str, text: str) -> str:
    """Write ``text`` once to a file named by its content's hash in the temp dir; its path."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(), f"sb3_gasil_{name}_{digest}.urdf")
    if not os.path.exists(path):
        tmp = f"{path}.{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return path


def build_urdfs() -> tuple[str, list[str]]:
    """Write the robot's URDF and one per arm (its kinematic chain, rooted at its ``panda_link0``, for the IK).

    :return: the robot's URDF path and the two arms'
    """
    body = [_BASE]
    arms = []
    for k, prefix in enumerate(ARMS):
        elements = [ET.tostring(el, encoding="unicode") for el in _arm_elements(prefix)]
        arms.append(_write(f"{prefix}panda", f'<robot name="{prefix}panda">{"".join(elements)}</robot>'))
        y = (2 * k - 1) * ARM_Y
        body.append(f'<joint name="{prefix}mount" type="fixed"><parent link="base_link"/><child link="{prefix}panda_link0"/>'
                    f'<origin xyz="0 {y} 0"/></joint>')
        body += elements
    return _write("mobile_dual_panda", f'<robot name="mobile_dual_panda">{"".join(body)}</robot>'), arms


URDF_PATH, ARM_URDF_PATHS = build_urdfs()
# tucked, hands pointing down, each TCP about 0.38 m ahead of its arm's foot and 0.32 m up
ARM_REST = (0.0, -0.5, 0.0, -2.6, 0.0, 2.1, np.pi / 4, 0.04, 0.04)


@register_agent()
class MobileDualPanda(BaseAgent):
    """Two Pandas on a planar base driven through virtual x, y, yaw joints (see the module docstring)."""

    uid = "mobile_dual_panda"
    urdf_path = URDF_PATH
    urdf_config = dict(
        _materials=dict(gripper=dict(static_friction=2.0, dynamic_friction=2.0, restitution=0.0)),
        link={f"{p}panda_{f}finger": dict(material="gripper", patch_radius=0.1, min_patch_radius=0.1)
              for p in ARMS for f in ("left", "right")},
    )
    arm_stiffness, arm_damping, arm_force_limit = 1e3, 1e2, 100
    gripper_stiffness, gripper_damping, gripper_force_limit = 1e3, 1e2, 100

    keyframes = dict(rest=Keyframe(pose=sapien.Pose(), qpos=np.zeros(21)))

    @property
    def _controller_configs(self) -> dict:
        base = PDBaseVelControllerConfig(list(BASE_JOINTS), lower=[-1, -1, -3.14], upper=[1, 1, 3.14], damping=1000, force_limit=500)
        modes: dict = {"pd_ee_delta_pos": {}, "pd_joint_delta_pos": {}}
        for k, prefix in enumerate(ARMS):
            joints = [prefix + j for j in ARM_JOINTS]
            fingers = [prefix + j for j in FINGER_JOINTS]
            gripper = PDJointPosMimicControllerConfig(fingers, lower=-0.01, upper=0.04, stiffness=self.gripper_stiffness,
                                                      damping=self.gripper_damping, force_limit=self.gripper_force_limit,
                                                      mimic={fingers[1]: {"joint": fingers[0]}})
            ee = PDEEPosControllerConfig(joints, pos_lower=-0.1, pos_upper=0.1, stiffness=self.arm_stiffness, damping=self.arm_damping,
                                         force_limit=self.arm_force_limit, ee_link=f"{prefix}panda_hand_tcp",
                                         urdf_path=ARM_URDF_PATHS[k], root_link_name=f"{prefix}panda_link0")
            delta = PDJointPosControllerConfig(joints, lower=-0.1, upper=0.1, stiffness=self.arm_stiffness, damping=self.arm_damping,
                                               force_limit=self.arm_force_limit, use_delta=True)
            modes["pd_ee_delta_pos"].update({f"arm{k}": ee, f"gripper{k}": gripper})
            modes["pd_joint_delta_pos"].update({f"arm{k}": delta, f"gripper{k}": gripper})
        for mode in modes.values():
            mode["base"] = base
        return copy.deepcopy(modes)

    def _after_init(self) -> None:
        links = self.robot.links_map
        self.tcps: list[Link] = [links[f"{p}panda_hand_tcp"] for p in ARMS]
        self.feet: list[Link] = [links[f"{p}panda_link0"] for p in ARMS]
        self.base_link: Link = links["base_link"]
        for link in self.feet:
            link.set_collision_group_bit(group=2, bit_idx=BASE_COLLISION_BIT, bit=1)

    def rest_qpos(self, base: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """Full joint positions from the base's ``(B, 3)`` ``(x, y, yaw)`` and both arms' ``(B, 2, 9)`` joints.

        :param base: base poses
        :param arm: per arm its 7 joints then its 2 fingers
        """
        names = [j.name for j in self.robot.active_joints]
        qpos = np.zeros((len(base), len(names)), np.float32)
        for i, name in enumerate(BASE_JOINTS):
            qpos[:, names.index(name)] = base[:, i]
        for k, prefix in enumerate(ARMS):
            for i, name in enumerate(ARM_JOINTS + FINGER_JOINTS):
                qpos[:, names.index(prefix + name)] = arm[:, k, i]
        return qpos
