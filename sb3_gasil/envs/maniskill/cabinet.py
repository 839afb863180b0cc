"""``GASIL-OpenCabinetDrawer-v0`` and ``GASIL-OpenCabinetDoor-v0``.

One Panda arm (fixed base at the origin, facing +x, ``pd_ee_delta_pos`` by
default: 3-D TCP displacement of up to 10 cm a step plus the gripper, 4-D
actions) in front of a procedurally generated cabinet. Each episode turns the
cabinet by up to 0.25 rad and places its target handle 0.58-0.66 m in front
of the robot, within 8 cm of its midline. Success: the target drawer or door
opened to at least 90% of its range and at rest; success ends the episode.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Articulation, Link, Pose

from sb3_gasil.envs.maniskill.base import CategoryTaskEnv, yaw_pose
from sb3_gasil.envs.maniskill.builders import BuiltCabinet, build_cabinet
from sb3_gasil.envs.maniskill.experts import CabinetExpert
from sb3_gasil.envs.maniskill.instances import CabinetInstance

OPEN_FRACTION = 0.9
HANDLE_X_RANGE = (0.62, 0.70)
HANDLE_Y_RANGE = (-0.08, 0.08)
YAW_RANGE = 0.25


class _CabinetEnv(CategoryTaskEnv):
    SUPPORTED_ROBOTS = ["panda"]
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    KIND = "drawer"
    HANDLE_X_RANGE = HANDLE_X_RANGE

    def _handle_y_range(self, inst: CabinetInstance) -> tuple[float, float]:
        return HANDLE_Y_RANGE

    def __init__(self, *args: Any, robot_uids: str = "panda", control_mode: Optional[str] = "pd_ee_delta_pose", **kwargs: Any) -> None:
        super().__init__(*args, robot_uids=robot_uids, control_mode=control_mode, **kwargs)

    @classmethod
    def make_instance(cls, instance_id: int, category_seed: int) -> CabinetInstance:
        return CabinetInstance.generate(instance_id, category_seed, cls.KIND)

    def make_expert(self) -> CabinetExpert:
        return CabinetExpert(self)

    def _load_agent(self, options: dict) -> None:
        super()._load_agent(options, sapien.Pose(p=[0, 0, 0]))

    def _build_objects(self, options: dict) -> None:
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
            ps, qs = [], []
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
            self.cabinet.set_pose(Pose.create_from_pq(p=torch.tensor(np.array(ps)), q=torch.tensor(np.array(qs))))
            qlim = self.cabinet.get_qlimits()
            self.cabinet.set_qpos(qlim[env_idx, :, 0])
            self.cabinet.set_qvel(torch.zeros_like(self.cabinet.qpos[env_idx]))
            self.agent.robot.set_pose(Pose.create_from_pq(p=torch.zeros((b, 3))))
            self.agent.reset(self._robot_rest_qpos(b))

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
