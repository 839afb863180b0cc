"""``GASIL-PushChair-v0`` and ``GASIL-MoveBucket-v0``: two Panda arms.

Two fixed-base Pandas stand side by side at ``y = -0.35`` and ``y = +0.35``,
facing +x, each driven with ManiSkill's ``pd_ee_delta_pos`` (a TCP
displacement of up to 10 cm a step, then its gripper): the flattened action
is 8-D, arm ``panda-0`` (at -y) first. Both start tucked with their hands
pointing down.

- PushChair: a procedurally generated swivel chair stands 0.5 m ahead with
  its back to the robots; success is the chair's centre within 10 cm of a
  goal 0.15-0.25 m further out, with the chair upright (tilt under 0.2 rad).
  The goal is not visible in a point cloud, so the observation's robot state
  ends with the goal's (x, y).
- MoveBucket: a procedurally generated bucket with a ball inside stands
  0.42 m ahead, turned by up to 0.3 rad (its bail's pivots stay roughly
  ahead and behind, clear of the hands); success is the bucket standing on
  the 6 cm platform centred 0.67 m ahead, upright (tilt under 0.2 rad), at
  rest, with the ball still inside.

Success ends the episode.

The ``robot`` env kwarg picks the robot: ``"mobile_dual_panda"``, which
``"mobile"`` (the default) names (the two Pandas on one planar base,
:mod:`~sb3_gasil.envs.maniskill.mobile_dual_panda`; 11-D actions: the same 8,
then the base's forward, leftward and turning speed), or ``"panda_fixed"``
(the two fixed Pandas above, which the shipped results name).
On the mobile robot the scene is laid out as for the fixed one in a task
frame, and the base starts 0.9-1.3 m behind its fixed-robot place (within
0.5 rad of straight behind, heading for it to within 0.5 rad), so every
episode drives; PushChair's goal is then 0.5-1.0 m beyond the chair, out of
reach of flailing arms.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import sapien
import torch
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Actor, Articulation, Pose

from sb3_gasil.envs.maniskill.base import MOBILE, PANDA_FIXED, CategoryTaskEnv, yaw_pose
from sb3_gasil.envs.maniskill.builders import BuiltBucket, BuiltChair, build_bucket, build_chair
from sb3_gasil.envs.maniskill.experts import BucketExpert, ChairExpert, MobileBucketExpert, MobileChairExpert
from sb3_gasil.envs.maniskill.frames import robot_parts, turn_into
from sb3_gasil.envs.maniskill.instances import BucketInstance, ChairInstance
from sb3_gasil.envs.maniskill.mobile_dual_panda import ARM_REST, BASE_COLLISION_BIT

ARM_Y = 0.35
MAX_TILT = 0.2
MOBILE_START_DISTANCE = (0.9, 1.3)  # from the base's fixed-robot place to its start, metres
MOBILE_START_BEARING = 0.5  # the start lies within this angle (rad) of straight behind that place
MOBILE_START_HEADING = 0.5  # and the base heads for it to within this angle
MOBILE_GOAL_DISTANCE = (0.5, 1.0)  # PushChair on the mobile robot: the goal's distance from the chair


def _tilt(pose: Pose) -> torch.Tensor:
    """Angle between a body's z axis and the world's, ``(B,)``."""
    m = pose.to_transformation_matrix()
    return torch.arccos(m[:, 2, 2].clamp(-1.0, 1.0))


def _place_at_rest(art: Articulation, env_idx: torch.Tensor, ps: list, qs: list) -> None:
    """Put a free-rooted articulation at poses ``(ps, qs)`` of the reset scenes, joints at zero, nothing moving."""
    art.set_pose(Pose.create_from_pq(p=torch.tensor(np.array(ps)), q=torch.tensor(np.array(qs))))
    art.set_qpos(torch.zeros_like(art.qpos[env_idx]))
    art.set_qvel(torch.zeros_like(art.qvel[env_idx]))
    art.set_root_linear_velocity(torch.zeros((len(env_idx), 3)))
    art.set_root_angular_velocity(torch.zeros((len(env_idx), 3)))


class _TwoArmEnv(CategoryTaskEnv):
    """The chair and bucket tasks (see the module docstring).

    :param robot: ``"mobile"`` (the default) or ``"mobile_dual_panda"``: two Pandas on one mobile base;
        ``"panda_fixed"``: two fixed Pandas
    :param control_mode: one of the robot's ManiSkill controller configurations
    """

    SUPPORTED_ROBOTS = [("panda", "panda"), "mobile_dual_panda"]
    ROBOTS = {PANDA_FIXED: ("panda", "panda"), "mobile_dual_panda": "mobile_dual_panda"}
    MOBILE_ROBOT = "mobile_dual_panda"
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    CAMERA_EYES = ((-0.3, -0.7, 1.0), (-0.3, 0.7, 1.0))
    MOBILE_CAMERA_EYES = ((-1.2, -1.2, 1.6), (-1.2, 1.2, 1.6))  # the robot starts up to 1.3 m behind
    CAMERA_TARGET = (0.6, 0.0, 0.2)

    def __init__(self, *args: Any, robot: str = MOBILE, control_mode: Optional[str] = "pd_ee_delta_pos", **kwargs: Any) -> None:
        super().__init__(*args, robot=robot, control_mode=control_mode, **kwargs)

    def _load_agent(self, options: dict) -> None:
        if self.mobile:
            super()._load_agent(options, sapien.Pose())
        else:
            super()._load_agent(options, [sapien.Pose(p=[0, -ARM_Y, 0]), sapien.Pose(p=[0, ARM_Y, 0])])

    def _load_scene(self, options: dict) -> None:
        super()._load_scene(options)
        if self.mobile:  # the arms' feet stand on the floor: the base slides through its virtual joints
            self.ground.set_collision_group_bit(group=2, bit_idx=BASE_COLLISION_BIT, bit=1)

    def _reset_arms(self, b: int, rngs: Optional[list] = None) -> None:
        """Arms tucked, hands pointing down (TCP about 0.38 m ahead of its foot, 0.32 m up), plus joint noise.

        :param b: how many scenes reset
        :param rngs: on the mobile robot, the resetting scenes' episode rngs, which draw the base's start
        """
        rest = torch.tensor(ARM_REST, dtype=torch.float32).repeat(b, 2, 1)
        noise = torch.stack([torch.randn((b, 9)) for _ in range(2)], dim=1) * self.robot_init_qpos_noise
        noise[:, :, -2:] = 0
        arms = rest + noise
        if self.mobile:
            if rngs is None:
                raise ValueError("the mobile robot's reset needs the resetting scenes' episode rngs (rngs=)")
            bases = np.array([self._mobile_start(rng) for rng in rngs])
            self.agent.robot.set_pose(Pose.create_from_pq(p=torch.zeros((b, 3))))
            self.agent.reset(torch.tensor(self.agent.rest_qpos(bases, arms.numpy())))
            return
        for k, agent in enumerate(self.agent.agents):
            agent.robot.set_pose(Pose.create_from_pq(p=torch.tensor([[0.0, (2 * k - 1) * ARM_Y, 0.0]]).repeat(b, 1)))
            agent.reset(arms[:, k])

    @staticmethod
    def _mobile_start(rng: Any) -> np.ndarray:
        """The mobile base's start ``(x, y, yaw)``: behind the origin (the fixed robots' place), heading roughly for it.

        :param rng: the scene's episode rng
        """
        dist = rng.uniform(*MOBILE_START_DISTANCE)
        bearing = np.pi + rng.uniform(-MOBILE_START_BEARING, MOBILE_START_BEARING)
        yaw = bearing + np.pi + rng.uniform(-MOBILE_START_HEADING, MOBILE_START_HEADING)
        return np.array([dist * np.cos(bearing), dist * np.sin(bearing), np.angle(np.exp(1j * yaw))])

    def tcp_links(self) -> list:
        """Both arms' TCP links, arm 0 (-y) first."""
        return self.agent.tcps if self.mobile else [a.tcp for a in self.agent.agents]

    def tcp_positions(self) -> torch.Tensor:
        """``(B, 2, 3)``: both TCPs."""
        return torch.stack([link.pose.p for link in self.tcp_links()], dim=1)

    def base_pose(self) -> torch.Tensor:
        """``(B, 3)``: the mobile base's ``(x, y, yaw)``."""
        return self.agent.robot.get_qpos()[:, :3]

    def robot_state(self, velocities: bool = True, frame: str = "world", fingers: bool = True) -> torch.Tensor:
        if not self.mobile:
            return super().robot_state(velocities, frame, fingers)
        return torch.cat(robot_parts(self.agent.robot, self.tcp_links(), velocities, frame, fingers), dim=-1).float()

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        return self.compute_dense_reward(obs, action, info) / 5.0


@register_env("GASIL-PushChair-v0", max_episode_steps=150)
class PushChairEnv(_TwoArmEnv):
    """Push a procedurally generated swivel chair to a goal (26 train / 10 held-out instances)."""

    N_TRAIN = 26
    N_HELDOUT = 10
    GOAL_RADIUS = 0.1

    @classmethod
    def make_instance(cls, instance_id: int, category_seed: int) -> ChairInstance:
        return ChairInstance.generate(instance_id, category_seed)

    def make_expert(self) -> ChairExpert:
        return MobileChairExpert(self) if self.mobile else ChairExpert(self)

    def _build_objects(self, options: dict) -> None:
        self.chairs: list[BuiltChair] = [build_chair(self.scene, inst, f"chair_{i}", i) for i, inst in enumerate(self.instances)]
        self.chair = Articulation.merge([c.articulation for c in self.chairs], name="chair")
        self.part_links = [[c.seat for c in self.chairs], [c.back for c in self.chairs]]
        self.goal = torch.zeros((self.num_envs, 3), device=self.device)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        with torch.device(self.device):
            ps, qs = [], []
            for i in env_idx.tolist():
                rng = self._batched_episode_rng[i]
                inst = self.instances[i]
                yaw = float(rng.uniform(-0.2, 0.2))
                centre = np.array([0.5 + 0.5 * inst.seat_d + rng.uniform(0, 0.04), rng.uniform(-0.05, 0.05), 0.0])
                pose = yaw_pose(centre, yaw)
                ps.append(pose.p)
                qs.append(pose.q)
                dist, bearing = rng.uniform(*(MOBILE_GOAL_DISTANCE if self.mobile else (0.15, 0.25))), rng.uniform(-0.4, 0.4)
                self.goal[i] = torch.tensor([centre[0] + dist * np.cos(bearing), centre[1] + dist * np.sin(bearing), 0.0])
            _place_at_rest(self.chair, env_idx, ps, qs)
            self._reset_arms(len(env_idx), [self._batched_episode_rng[i] for i in env_idx.tolist()])

    def robot_state(self, velocities: bool = True, frame: str = "world", fingers: bool = True) -> torch.Tensor:
        goal = self.goal[:, :2]
        if frame == "robot":  # the goal from the base, along its heading
            base = self.robot_base_pose()
            goal = turn_into(goal - base[:, :2], base[:, 2])
        return torch.cat([super().robot_state(velocities, frame, fingers), goal], dim=-1)

    def chair_xy(self) -> torch.Tensor:
        return self.chair.pose.p[:, :2]

    def evaluate(self) -> dict[str, torch.Tensor]:
        dist = torch.linalg.norm(self.chair_xy() - self.goal[:, :2], dim=1)
        tilt = _tilt(self.chair.pose)
        upright = tilt < MAX_TILT
        return {
            "success": (dist < self.GOAL_RADIUS) & upright,
            "goal_distance": dist,
            "tilt": tilt,
            **self._info_common(),
        }

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        obs = {"goal_pos": self.goal[:, :2]}
        if self.obs_mode_struct.use_state:
            obs.update(chair_pose=self.chair.pose.raw_pose)
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        back = torch.stack([c.back.pose.p[0] for c in self.chairs])
        reach = 1 - torch.tanh(4 * torch.linalg.norm(self.tcp_positions() - back[:, None], dim=2).mean(dim=1))
        move = 2 * (1 - torch.tanh(5 * info["goal_distance"]))
        reward = reach + move - info["tilt"].clamp(max=1.0)
        return torch.where(info["success"], torch.full_like(reward, 5.0), reward)


@register_env("GASIL-MoveBucket-v0", max_episode_steps=150)
class MoveBucketEnv(_TwoArmEnv):
    """Lift a procedurally generated bucket, a ball inside, onto a platform (29 train / 10 held-out instances)."""

    N_TRAIN = 29
    N_HELDOUT = 10
    PLATFORM_HALF = (0.12, 0.22, 0.03)  # half extents of the platform's box
    PLATFORM_X = 0.67  # the platform's centre, ahead of the robots

    @classmethod
    def make_instance(cls, instance_id: int, category_seed: int) -> BucketInstance:
        return BucketInstance.generate(instance_id, category_seed)

    def make_expert(self) -> BucketExpert:
        return MobileBucketExpert(self) if self.mobile else BucketExpert(self)

    def _build_objects(self, options: dict) -> None:
        self.buckets: list[BuiltBucket] = [build_bucket(self.scene, inst, f"bucket_{i}", i) for i, inst in enumerate(self.instances)]
        self.bucket = Articulation.merge([b.articulation for b in self.buckets], name="bucket")
        self.part_links = [[b.body for b in self.buckets], [b.handle for b in self.buckets]]
        balls = [
            actors.build_sphere(self.scene, inst.ball_r, color=[0.9, 0.2, 0.2, 1], name=f"ball_{i}", scene_idxs=[i],
                                initial_pose=sapien.Pose(p=[0.45, 0, 0.1]))
            for i, inst in enumerate(self.instances)
        ]
        self.ball = Actor.merge(balls, name="ball")
        self.platform = actors.build_box(self.scene, list(self.PLATFORM_HALF), color=[0.5, 0.5, 0.55, 1], name="platform",
                                         body_type="static", initial_pose=sapien.Pose(p=[self.PLATFORM_X, 0, self.PLATFORM_HALF[2]]))
        self._radius = torch.tensor([inst.radius for inst in self.instances], device=self.device)
        self._height = torch.tensor([inst.height for inst in self.instances], device=self.device)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        with torch.device(self.device):
            ps, qs, balls = [], [], []
            for i in env_idx.tolist():
                rng = self._batched_episode_rng[i]
                inst = self.instances[i]
                centre = np.array([0.42 + rng.uniform(-0.02, 0.02), rng.uniform(-0.03, 0.03), 0.001])
                # the bail swings in the bucket's xz plane: keep it roughly along the robots' x, clear of the hands
                pose = yaw_pose(centre, float(rng.uniform(-0.3, 0.3)))
                ps.append(pose.p)
                qs.append(pose.q)
                balls.append(centre + np.array([0.0, 0.0, inst.wall + inst.ball_r + 0.005]))
            _place_at_rest(self.bucket, env_idx, ps, qs)
            self.ball.set_pose(Pose.create_from_pq(p=torch.tensor(np.array(balls), dtype=torch.float32)))
            self.ball.set_linear_velocity(torch.zeros((len(env_idx), 3)))
            self._reset_arms(len(env_idx), [self._batched_episode_rng[i] for i in env_idx.tolist()])

    def evaluate(self) -> dict[str, torch.Tensor]:
        p = self.bucket.pose.p
        half, top = self.PLATFORM_HALF, 2 * self.PLATFORM_HALF[2]
        on_xy = (torch.abs(p[:, 0] - self.PLATFORM_X) < half[0]) & (torch.abs(p[:, 1]) < half[1])
        on_z = torch.abs(p[:, 2] - top) < 0.02
        rel = self.ball.pose.p - p
        ball_in = (torch.linalg.norm(rel[:, :2], dim=1) < self._radius) & (rel[:, 2] > 0) & (rel[:, 2] < self._height + 0.02)
        tilt = _tilt(self.bucket.pose)
        upright = tilt < MAX_TILT
        static = torch.linalg.norm(self.bucket.root_linear_velocity, dim=1) < 0.1
        return {
            "success": on_xy & on_z & ball_in & upright & static,
            "on_platform": on_xy & on_z,
            "ball_inside": ball_in,
            "tilt": tilt,
            **self._info_common(),
        }

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        obs: dict[str, torch.Tensor] = {}
        if self.obs_mode_struct.use_state:
            obs.update(bucket_pose=self.bucket.pose.raw_pose, ball_pos=self.ball.pose.p)
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        p = self.bucket.pose.p
        target = torch.tensor([self.PLATFORM_X, 0.0, 2 * self.PLATFORM_HALF[2]], device=self.device)
        reach = 1 - torch.tanh(4 * torch.linalg.norm(self.tcp_positions() - p[:, None] - torch.tensor([0, 0, 0.1]), dim=2).mean(dim=1))
        carry = 2 * (1 - torch.tanh(4 * torch.linalg.norm(p - target, dim=1)))
        reward = reach + carry + info["ball_inside"].float() - info["tilt"].clamp(max=1.0)
        return torch.where(info["success"], torch.full_like(reward, 5.0), reward)
