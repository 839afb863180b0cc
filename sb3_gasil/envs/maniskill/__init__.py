"""SAPIEN task families (ManiSkill3), registered with ManiSkill and gymnasium on import.

``make_env("GASIL-OpenCabinetDrawer-v0", source="mesh")`` gives an env in the
project's point-cloud layout, ready for Stable-Baselines3.
"""

from sb3_gasil.envs.ids import MANISKILL_TASK_IDS as TASK_IDS
from sb3_gasil.envs.maniskill.bimanual import MoveBucketEnv, PushChairEnv
from sb3_gasil.envs.maniskill.cabinet import OpenCabinetDoorEnv, OpenCabinetDrawerEnv
from sb3_gasil.envs.maniskill.factory import SB3Adapter, make_env
from sb3_gasil.envs.maniskill.parts import TaskPart
from sb3_gasil.envs.maniskill.pointcloud import PointCloudObservationWrapper

__all__ = ["TASK_IDS", "MoveBucketEnv", "OpenCabinetDoorEnv", "OpenCabinetDrawerEnv", "PointCloudObservationWrapper",
           "PushChairEnv", "SB3Adapter", "TaskPart", "make_env"]
