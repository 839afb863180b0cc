"""SAPIEN task families (ManiSkill3), registered with ManiSkill and gymnasium on import.

``make_env("GASIL-OpenCabinetDrawer-v0", source="mesh")`` gives an env in the
project's point-cloud layout, ready for Stable-Baselines3.
"""

from sb3_gasil.envs.maniskill.bimanual import MoveBucketEnv, PushChairEnv
from sb3_gasil.envs.maniskill.cabinet import OpenCabinetDoorEnv, OpenCabinetDrawerEnv
from sb3_gasil.envs.maniskill.pointcloud import PointCloudObservationWrapper, SB3Adapter, TaskPart, make_env

TASK_IDS = (
    "GASIL-OpenCabinetDrawer-v0",
    "GASIL-OpenCabinetDoor-v0",
    "GASIL-PushChair-v0",
    "GASIL-MoveBucket-v0",
)

__all__ = [
    "TASK_IDS",
    "MoveBucketEnv",
    "OpenCabinetDoorEnv",
    "OpenCabinetDrawerEnv",
    "PointCloudObservationWrapper",
    "PushChairEnv",
    "SB3Adapter",
    "TaskPart",
    "make_env",
]
