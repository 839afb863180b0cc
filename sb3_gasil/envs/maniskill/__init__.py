"""SAPIEN task families (ManiSkill3), registered with ManiSkill and gymnasium on import."""

from sb3_gasil.envs.maniskill.cabinet import OpenCabinetDoorEnv, OpenCabinetDrawerEnv

__all__ = ["OpenCabinetDoorEnv", "OpenCabinetDrawerEnv"]
