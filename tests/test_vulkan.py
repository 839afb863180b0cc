"""The install's promise: a plain script that imports sb3_gasil can make a ManiSkill env."""

import os
import subprocess
import sys

from sb3_gasil import _vulkan

SCRIPT = """
import sb3_gasil
import gymnasium as gym
import mani_skill.envs  # noqa: F401
env = gym.make("PickCube-v1", obs_mode="state", num_envs=1)
obs, _ = env.reset(seed=0)
obs, *_ = env.step(env.action_space.sample())
print("OK", tuple(obs.shape))
env.close()
"""


def test_maniskill_env_builds_with_no_variable_exported():
    env = {k: v for k, v in os.environ.items() if not k.startswith("VK_") and k != "LD_LIBRARY_PATH"}
    res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "OK (1, 42)" in res.stdout


def test_driver_is_found_or_not_needed():
    has_gpu_driver = any(
        os.path.exists(p) for p in ("/usr/share/vulkan/icd.d/nvidia_icd.json", "/etc/vulkan/icd.d/nvidia_icd.json")
    )
    assert has_gpu_driver or _vulkan.find_cpu_driver() is not None
