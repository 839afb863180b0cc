"""What the four SAPIEN task families share: instance choice, splits, the robot option, parts, robot state.

A task is a ManiSkill3 ``BaseEnv``. With one env per process (the CPU
backend) every reset rebuilds the scene with a new instance, drawn from the
split with the episode's seed, or the one named by ``options["instance_id"]``.
With several parallel scenes (the GPU backend) each scene holds its own
instance, drawn once when the env is made (``reconfiguration_freq=0``, as in
ManiSkill's own cabinet tasks).

Every task takes a ``robot`` env kwarg. Its default, ``"mobile"``, names the
task's mobile robot (the paper's tasks are mobile: Fetch for the cabinets, the
dual-arm mobile Panda for the chair and the bucket); ``"panda_fixed"`` is the
fixed-base Panda (or pair of Pandas) that the earlier configs, demos and
results were made with; the robots' own names are accepted too.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building.ground import build_ground

from sb3_gasil.envs.category import check_split
from sb3_gasil.envs.maniskill.frames import base_pose, robot_parts
from sb3_gasil.envs.maniskill.instances import InstanceSplit

#: ``robot="mobile"``, every task's default: the task's mobile robot
MOBILE = "mobile"
#: the fixed-base robot(s) every task also has
PANDA_FIXED = "panda_fixed"


class CategoryTaskEnv(BaseEnv):
    """Base of the project's SAPIEN tasks (see the module docstring).

    Subclasses set ``N_TRAIN``/``N_HELDOUT``, implement ``make_instance``,
    ``_build_objects`` and the ManiSkill hooks, and fill
    ``self.part_links``: ``K`` lists (one per task mask) of per-scene link
    lists whose points belong to that mask, and name their robots in
    ``ROBOTS`` and ``MOBILE_ROBOT``.

    :param robot: ``"mobile"`` (the default: :attr:`MOBILE_ROBOT`), ``"panda_fixed"``, or a key of :attr:`ROBOTS`
    :param split: ``"train"``, ``"heldout"`` or ``"all"``: where instances are drawn from
    :param instance_ids: restrict the draw to these ids (overrides ``split``)
    :param category_seed: which category of instances
    :param camera_size: side of each rendered camera, in pixels (the camera source)
    """

    N_TRAIN = 1
    N_HELDOUT = 0
    N_MASKS = 2
    CAMERA_EYES: Sequence[Sequence[float]] = ((-0.35, -0.55, 1.1), (-0.35, 0.55, 1.1))
    CAMERA_TARGET: Sequence[float] = (0.55, 0.0, 0.35)
    #: cameras for a mobile robot, which starts further back
    MOBILE_CAMERA_EYES: Sequence[Sequence[float]] = CAMERA_EYES
    #: the ``robot`` option -> ManiSkill's agent uid(s)
    ROBOTS: dict[str, Any] = {}
    #: what ``robot="mobile"`` names
    MOBILE_ROBOT = ""

    _categories: dict[tuple[type, int], InstanceSplit] = {}

    def __init__(
        self,
        *args: Any,
        robot: str = MOBILE,
        split: str = "train",
        instance_ids: Optional[Sequence[int]] = None,
        category_seed: int = 0,
        camera_size: int = 96,
        robot_init_qpos_noise: float = 0.02,
        reconfiguration_freq: Optional[int] = None,
        num_envs: int = 1,
        **kwargs: Any,
    ) -> None:
        self.robot_name = self.resolve_robot(robot)
        if self.mobile:
            self.CAMERA_EYES = self.MOBILE_CAMERA_EYES
        self.split = check_split(split)
        self.category_seed = int(category_seed)
        self.category = self.category_of(self.category_seed)
        allowed = list(instance_ids) if instance_ids is not None else self.category.ids(split)
        for iid in allowed:
            self.category[iid]  # raises a KeyError naming a bad id
        if not allowed:
            raise ValueError(f"{type(self).__name__}: no instances to draw from (split={split!r}, instance_ids={instance_ids!r})")
        self._allowed = [int(i) for i in allowed]
        self.camera_size = int(camera_size)
        self.robot_init_qpos_noise = float(robot_init_qpos_noise)
        self._requested_instance: Optional[int] = None
        self.scene_instance_ids: list[int] = []
        self.part_links: list[list[Any]] = []
        if reconfiguration_freq is None:
            reconfiguration_freq = 1 if num_envs == 1 else 0
        super().__init__(*args, robot_uids=self.ROBOTS[self.robot_name], reconfiguration_freq=reconfiguration_freq,
                         num_envs=num_envs, **kwargs)

    # --- the robot -----------------------------------------------------------
    @classmethod
    def robot_options(cls) -> tuple[str, ...]:
        """What ``robot`` may be: ``"mobile"``, then the robots' names (``"panda_fixed"`` first)."""
        return (MOBILE, *cls.ROBOTS)

    @classmethod
    def resolve_robot(cls, robot: str) -> str:
        """The robot that ``robot`` names: ``"mobile"`` is :attr:`MOBILE_ROBOT`, any other option itself.

        :raises ValueError: for a robot this task does not have
        """
        if robot == MOBILE:
            return cls.MOBILE_ROBOT
        if robot not in cls.ROBOTS:
            raise ValueError(f"robot: expected one of {cls.robot_options()}, got {robot!r}")
        return robot

    @property
    def mobile(self) -> bool:
        """Whether the robot drives a base (the task's mobile robot)."""
        return self.robot_name == self.MOBILE_ROBOT

    # --- the category ------------------------------------------------------
    @classmethod
    def make_instance(cls, instance_id: int, category_seed: int) -> Any:
        raise NotImplementedError

    @classmethod
    def category_of(cls, category_seed: int = 0) -> InstanceSplit:
        """The fixed split of this task's instances for ``category_seed`` (cached)."""
        key = (cls, int(category_seed))
        if key not in cls._categories:
            n = cls.N_TRAIN + cls.N_HELDOUT
            cls._categories[key] = InstanceSplit([cls.make_instance(i, category_seed) for i in range(n)], cls.N_TRAIN, cls.N_HELDOUT)
        return cls._categories[key]

    def instance_ids(self, split: str) -> list[int]:
        return self.category.ids(split)

    @property
    def current_instance_id(self) -> int:
        return self.scene_instance_ids[0]

    @property
    def instances(self) -> list[Any]:
        """The instance of each parallel scene."""
        return [self.category[i] for i in self.scene_instance_ids]

    def make_expert(self) -> Any:
        raise NotImplementedError

    # --- resets ------------------------------------------------------------
    def reset(self, seed: Any = None, options: Optional[dict] = None):  # type: ignore[override]
        options = dict(options or {})
        iid = options.get("instance_id")
        if iid is not None:
            iid = int(iid)
            self.category[iid]
            self._requested_instance = iid
            if self.scene_instance_ids != [iid] * self.num_envs:
                options["reconfigure"] = True
        else:
            self._requested_instance = None
        return super().reset(seed=seed, options=options)

    def _draw_instances(self) -> list[int]:
        if self._requested_instance is not None:
            return [self._requested_instance] * self.num_envs
        picks = self._batched_episode_rng.randint(0, len(self._allowed))
        return [self._allowed[int(k)] for k in np.atleast_1d(picks)]

    def _load_scene(self, options: dict) -> None:
        self.ground = build_ground(self.scene)
        self.scene_instance_ids = self._draw_instances()
        self._build_objects(options)

    def _build_objects(self, options: dict) -> None:
        raise NotImplementedError

    def _robot_rest_qpos(self, b: int, yaw7: float = 0.0) -> torch.Tensor:
        """A Panda pose with the hand level and pointing ahead (TCP at 0.48 m ahead, 0.65 m up), plus joint noise.

        ``yaw7`` turns the wrist.
        """
        rest = np.array([0.0, -0.6, 0, -2.6, 0, 3.6, np.pi / 4 + yaw7, 0.04, 0.04])
        qpos = torch.tensor(rest, dtype=torch.float32).repeat(b, 1)
        noise = torch.randn((b, 9)) * self.robot_init_qpos_noise
        noise[:, -2:] = 0
        return qpos + noise

    # --- observations ------------------------------------------------------
    def robot_state(self, velocities: bool = True, frame: str = "world", fingers: bool = True) -> torch.Tensor:
        """Proprioception of every arm: joint positions, joint velocities (unless ``velocities=False``), TCP
        pose; ``(B, D)``. ``frame="robot"`` gives them in the robot base's frame, ``fingers=False`` without the
        finger joints (:func:`~sb3_gasil.envs.maniskill.frames.robot_parts`)."""
        agents = getattr(self.agent, "agents", [self.agent])
        parts = []
        for agent in agents:
            parts += robot_parts(agent.robot, [agent.tcp], velocities, frame, fingers)
        return torch.cat(parts, dim=-1).float()

    def robot_base_pose(self) -> torch.Tensor:
        """``(B, 3)``: the (first) robot's base ``(x, y, yaw)`` in the world, the frame of ``"robot"`` observations."""
        return base_pose(getattr(self.agent, "agents", [self.agent])[0].robot)

    @property
    def _default_sensor_configs(self):
        return [
            CameraConfig(f"camera_{i}", sapien_utils.look_at(eye=list(eye), target=list(self.CAMERA_TARGET)),
                         self.camera_size, self.camera_size, np.pi / 2.4, 0.01, 4.0)
            for i, eye in enumerate(self.CAMERA_EYES)
        ]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=[-0.6, -1.0, 1.3], target=list(self.CAMERA_TARGET))
        return CameraConfig("render_camera", pose, 384, 384, 1.0, 0.01, 10.0)

    def _info_common(self) -> dict[str, torch.Tensor]:
        return {"instance_id": torch.tensor(self.scene_instance_ids, device=self.device, dtype=torch.int64)}


def yaw_pose(p: np.ndarray | Sequence[float], yaw: float) -> sapien.Pose:
    """A pose at ``p`` turned by ``yaw`` about the world z axis."""
    return sapien.Pose(p=[float(v) for v in p], q=[float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))])
