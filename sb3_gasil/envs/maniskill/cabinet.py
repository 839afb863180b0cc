"""``GASIL-OpenCabinetDrawer-v0`` and ``GASIL-OpenCabinetDoor-v0``.

A procedurally generated cabinet, opened by one of two robots (the ``robot``
env kwarg), both with ``pd_ee_delta_pose`` control by default:

- ``"fetch"``, which ``"mobile"`` (the default) names: ManiSkill's Fetch, a
  mobile base with one arm, as in ManiSkill's ``OpenCabinetDrawer-v1``; 12-D
  actions (arm TCP displacement and rotation in the torso frame, gripper, head
  pan/tilt and torso lift deltas, base forward and turning velocity). The
  cabinet is placed as for the Panda; the robot starts 0.8-1.5 m from the
  target handle, within 0.6 rad of the handle's outward normal, heading for
  the handle to within 0.6 rad, so every episode drives the base;
- ``"panda_fixed"``: a Panda arm fixed at the origin, facing +x; 7-D actions
  (TCP displacement of up to 10 cm and rotation of up to 0.1 rad a step,
  gripper). Each episode turns the cabinet by up to 0.25 rad and places its
  target handle 0.62-0.70 m (a door's 0.70-0.76 m) in front of the robot,
  near its midline. The shipped zoo configs and results name it.

Success: the target drawer or door opened to at least 90% of its range and at
rest; success ends the episode.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import sapien
import torch
from mani_skill.agents.robots.fetch.fetch import FETCH_WHEELS_COLLISION_BIT
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Articulation, Link, Pose

from sb3_gasil.envs.maniskill.base import MOBILE, PANDA_FIXED, CategoryTaskEnv, yaw_pose
from sb3_gasil.envs.maniskill.builders import BuiltCabinet, build_cabinet
from sb3_gasil.envs.maniskill.experts import CabinetExpert, MobileCabinetExpert
from sb3_gasil.envs.maniskill.instances import CabinetInstance

OPEN_FRACTION = 0.9
HANDLE_X_RANGE = (0.62, 0.70)
HANDLE_Y_RANGE = (-0.08, 0.08)
YAW_RANGE = 0.25
MOBILE_START_DISTANCE = (0.8, 1.5)  # from the target handle to the base's centre, metres
MOBILE_START_BEARING = 0.6  # the base starts within this angle (rad) of the handle's outward normal
MOBILE_START_HEADING = 0.6  # and heads for the handle to within this angle
# Fetch's joints: base x, y, yaw, torso, head pan, shoulder pan, head tilt, shoulder lift, upper arm roll, elbow,
# forearm roll, wrist flex, wrist roll, fingers. At rest the arm folds sideways at shoulder height, the hand level,
# pointing ahead, 0.62 m ahead of the base's centre and 0.26 m to its right
FETCH_REST = (0, 0, 0, 0, 0, -1.5, 0, 0, np.pi / 2, 2.2, 0, -0.7, -np.pi / 2, 0.04, 0.04)
FETCH_ARM = [5, 7, 8, 9, 10, 11, 12]  # the arm's joints among them


class _CabinetEnv(CategoryTaskEnv):
    """The cabinet tasks (see the module docstring).

    :param robot: ``"mobile"`` (the default) or ``"fetch"``: ManiSkill's mobile Fetch; ``"panda_fixed"``: a
        Panda fixed at the origin
    :param control_mode: one of the robot's ManiSkill controller configurations
    """

    SUPPORTED_ROBOTS = ["panda", "fetch"]
    ROBOTS = {PANDA_FIXED: "panda", "fetch": "fetch"}
    MOBILE_ROBOT = "fetch"
    MOBILE_CAMERA_EYES = ((-1.3, -1.1, 1.8), (-1.3, 1.1, 1.8))  # the robot starts up to 1.5 m from the handle
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    KIND = "drawer"
    HANDLE_X_RANGE = HANDLE_X_RANGE

    def _handle_y_range(self, inst: CabinetInstance) -> tuple[float, float]:
        return HANDLE_Y_RANGE

    def __init__(self, *args: Any, robot: str = MOBILE, control_mode: Optional[str] = "pd_ee_delta_pose",
                 **kwargs: Any) -> None:
        super().__init__(*args, robot=robot, control_mode=control_mode, **kwargs)

    @classmethod
    def make_instance(cls, instance_id: int, category_seed: int) -> CabinetInstance:
        return CabinetInstance.generate(instance_id, category_seed, cls.KIND)

    def make_expert(self) -> CabinetExpert:
        return MobileCabinetExpert(self) if self.mobile else CabinetExpert(self)

    def _load_agent(self, options: dict) -> None:
        super()._load_agent(options, sapien.Pose(p=[0, 0, 0]))

    def _build_objects(self, options: dict) -> None:
        if self.mobile:  # Fetch's wheels would drag on the floor: its base is driven through its root joints
            self.ground.set_collision_group_bit(group=2, bit_idx=FETCH_WHEELS_COLLISION_BIT, bit=1)
        self.cabinets: list[BuiltCabinet] = []
        for i, inst in enumerate(self.instances):
            self.cabinets.append(build_cabinet(self.scene, inst, f"cabinet_{i}", i))
        self.cabinet = Articulation.merge([c.articulation for c in self.cabinets], name="cabinet")
        self.target_link = Link.merge([c.target_link for c in self.cabinets], name="target_link")
        self.part_links = [[c.target_link for c in self.cabinets], [c.target_handle for c in self.cabinets]]
        insts = self.instances
        grasp = [[inst.handle.standoff, 0.0, 0.0] for inst in insts]
        self._handle_grasp_local = torch.tensor(grasp, dtype=torch.float32, device=self.device)
        self._travel = torch.tensor([inst.travel for inst in insts], dtype=torch.float32, device=self.device)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        with torch.device(self.device):
            b = len(env_idx)
            ps, qs, bases = [], [], []
            for i in env_idx.tolist():
                rng = self._batched_episode_rng[i]
                inst = self.instances[i]
                yaw = float(rng.uniform(-YAW_RANGE, YAW_RANGE))
                target = np.array([rng.uniform(*self.HANDLE_X_RANGE), rng.uniform(*self._handle_y_range(inst))])
                rot = np.pi + yaw
                c, s = np.cos(rot), np.sin(rot)
                h = inst.handle_centre()[:2]
                p = target - np.array([c * h[0] - s * h[1], s * h[0] + c * h[1]])
                pose = yaw_pose([p[0], p[1], 0.0], rot)
                ps.append(pose.p)
                qs.append(pose.q)
                if self.mobile:
                    bases.append(self._mobile_start(rng, target, rot))
            self.cabinet.set_pose(Pose.create_from_pq(p=torch.tensor(np.array(ps)), q=torch.tensor(np.array(qs))))
            qlim = self.cabinet.get_qlimits()
            self.cabinet.set_qpos(qlim[env_idx, :, 0])
            self.cabinet.set_qvel(torch.zeros_like(self.cabinet.qpos[env_idx]))
            self.agent.robot.set_pose(Pose.create_from_pq(p=torch.zeros((b, 3))))
            if self.mobile:
                qpos = torch.tensor(FETCH_REST, dtype=torch.float32).repeat(b, 1)
                qpos[:, FETCH_ARM] += torch.randn((b, len(FETCH_ARM))) * self.robot_init_qpos_noise
                qpos[:, :3] = torch.tensor(np.array(bases), dtype=torch.float32)
                self.agent.reset(qpos)
            else:
                self.agent.reset(self._robot_rest_qpos(b))

    @staticmethod
    def _mobile_start(rng: Any, handle_xy: np.ndarray, rot: float) -> np.ndarray:
        """The mobile base's start ``(x, y, yaw)``: near the normal out of the handle, heading roughly for it.

        :param rng: the scene's episode rng
        :param handle_xy: the target handle's position (cabinet closed)
        :param rot: the cabinet's yaw, its front facing ``(cos rot, sin rot)``
        """
        dist = rng.uniform(*MOBILE_START_DISTANCE)
        bearing = rot + rng.uniform(-MOBILE_START_BEARING, MOBILE_START_BEARING)
        xy = handle_xy + dist * np.array([np.cos(bearing), np.sin(bearing)])
        yaw = bearing + np.pi + rng.uniform(-MOBILE_START_HEADING, MOBILE_START_HEADING)
        return np.array([xy[0], xy[1], np.angle(np.exp(1j * yaw))])

    # --- task quantities ---------------------------------------------------
    def handle_grasp_point(self) -> torch.Tensor:
        """World position of each scene's target handle grasp centre, ``(B, 3)``."""
        mats = torch.stack([c.target_handle.pose.to_transformation_matrix()[0] for c in self.cabinets])
        local = self._handle_grasp_local
        return (mats[:, :3, :3] @ local[:, :, None])[:, :, 0] + mats[:, :3, 3]

    def open_fraction(self) -> torch.Tensor:
        return self.target_link.joint.qpos.reshape(-1) / self._travel

    def evaluate(self) -> dict[str, torch.Tensor]:
        frac = self.open_fraction()
        static = (torch.linalg.norm(self.target_link.linear_velocity, dim=1) <= 0.1) & (
            torch.linalg.norm(self.target_link.angular_velocity, dim=1) <= 1.0
        )
        open_enough = frac >= OPEN_FRACTION
        return {
            "success": open_enough & static,
            "open_enough": open_enough,
            "open_fraction": frac,
            "handle_pos": self.handle_grasp_point(),
            **self._info_common(),
        }

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        obs = {"tcp_pose": self.agent.tcp.pose.raw_pose}
        if self.obs_mode_struct.use_state:
            obs.update(target_pose=self.target_link.pose.raw_pose, handle_pos=info["handle_pos"],
                       tcp_to_handle=info["handle_pos"] - self.agent.tcp.pose.p,
                       open_fraction=info["open_fraction"][:, None])
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        dist = torch.linalg.norm(self.agent.tcp.pose.p - info["handle_pos"], dim=1)
        frac = info["open_fraction"].clamp(0.0, 1.0)
        reach = 1 - torch.tanh(5 * dist)
        reach = torch.where(frac > 0.02, torch.ones_like(reach), reach)
        reward = reach + 3 * frac / OPEN_FRACTION
        reward = torch.where(info["open_enough"], torch.full_like(reward, 4.0), reward)
        return torch.where(info["success"], torch.full_like(reward, 5.0), reward)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        return self.compute_dense_reward(obs, action, info) / 5.0


@register_env("GASIL-OpenCabinetDrawer-v0", max_episode_steps=100)
class OpenCabinetDrawerEnv(_CabinetEnv):
    """Open the target drawer of a procedurally generated cabinet (42 train / 10 held-out instances)."""

    KIND = "drawer"
    N_TRAIN = 42
    N_HELDOUT = 10


@register_env("GASIL-OpenCabinetDoor-v0", max_episode_steps=150)
class OpenCabinetDoorEnv(_CabinetEnv):
    """Open the target door of a procedurally generated cabinet (25 train / 10 held-out instances)."""

    KIND = "door"
    N_TRAIN = 25
    N_HELDOUT = 10
    # the handle swings towards the robot and the hinge's side: start it further out and off to the other side
    HANDLE_X_RANGE = (0.70, 0.76)

    def _handle_y_range(self, inst: CabinetInstance) -> tuple[float, float]:
        # the cabinet faces the robot (turned by pi), so its left (+y) hinge is on the robot's right (-y)
        side = float(inst.hinge_sides[inst.target])
        lo, hi = sorted((side * 0.02, side * 0.12))
        return lo, hi
