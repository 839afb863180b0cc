"""The chair and bucket tasks on the two Pandas' mobile base (``robot="mobile_dual_panda"``): they build and step, the
base drives, the expert drives in and succeeds, resets are seeded, the SB3 env passes ``check_env``; it is the default
(``robot="mobile"``), and ``robot="panda_fixed"`` is still the two fixed Pandas."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

from sb3_gasil.envs.maniskill import make_env
from sb3_gasil.envs.maniskill.bimanual import MOBILE_GOAL_DISTANCE, MOBILE_START_DISTANCE

from .helpers import assert_expert_solves

pytestmark = pytest.mark.maniskill
TASKS = ("GASIL-PushChair-v0", "GASIL-MoveBucket-v0")
STATE_DIMS = {"GASIL-PushChair-v0": 58, "GASIL-MoveBucket-v0": 56}  # qpos 21, qvel 21, two TCP poses (+ the goal's xy)
# a training and a held-out instance per task, each solved by the mobile expert in benchmarks/studies/mobile_tasks.py's runs
EXPERT_CASES = {"GASIL-PushChair-v0": (0, 26), "GASIL-MoveBucket-v0": (1, 30)}


@pytest.fixture(scope="module", params=TASKS)
def mobile_env(request):
    env = make_env(request.param, source="mesh", n_points=128, split="all", robot="mobile_dual_panda")
    yield request.param, env
    env.close()


def _base(env):
    return env.unwrapped.base_pose()[0].numpy()


def test_builds_and_steps_and_drives_the_base(mobile_env):
    task, env = mobile_env
    assert env.action_space.shape == (11,)  # per arm TCP move 3 and gripper 1, base 3
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs["state"].shape == (STATE_DIMS[task],)
    assert isinstance(info["instance_id"], int) and info["success"] is False
    start = _base(env)
    assert MOBILE_START_DISTANCE[0] - 0.01 <= np.linalg.norm(start[:2]) <= MOBILE_START_DISTANCE[1] + 0.01
    drive = np.zeros(11, np.float32)
    drive[-3] = 0.5  # forward at 0.5 m/s
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(drive)
        assert env.observation_space.contains(obs)
        assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    moved = _base(env)
    heading = np.array([np.cos(start[2]), np.sin(start[2])])
    assert np.dot(moved[:2] - start[:2], heading) > 0.05, "the base drives forward"
    assert abs(moved[2] - start[2]) < 0.02
    assert env.unwrapped.device.type == "cpu" and not env.unwrapped.gpu_sim_enabled


def test_the_chair_goal_is_far_on_the_mobile_robot():
    env = gym.make("GASIL-PushChair-v0", obs_mode="none", sim_backend="physx_cpu", robot="mobile_dual_panda")
    for seed in range(3):
        env.reset(seed=seed)
        dist = env.unwrapped.evaluate()["goal_distance"][0].item()
        assert MOBILE_GOAL_DISTANCE[0] - 0.01 <= dist <= MOBILE_GOAL_DISTANCE[1] + 0.01
    env.close()


def test_expert_reaches_success_on_a_train_and_a_heldout_instance(mobile_env):
    task, env = mobile_env

    def drove_in_first(expert):
        assert expert.driving.phase == "work", "the base drove in first"

    assert_expert_solves(task, env, EXPERT_CASES[task], after_each=drove_in_first)


def test_seeded_reset_gives_the_same_instance_and_scene(mobile_env):
    task, env = mobile_env
    obs_a, info_a = env.reset(seed=11)
    base_a = _base(env)
    obs_b, info_b = env.reset(seed=11)
    assert info_a["instance_id"] == info_b["instance_id"]
    np.testing.assert_array_equal(base_a, _base(env))
    np.testing.assert_array_equal(obs_a["xyz"], obs_b["xyz"])
    np.testing.assert_array_equal(obs_a["state"], obs_b["state"])
    starts = set()
    for seed in range(3):
        env.reset(seed=seed, options={"instance_id": 0})
        starts.add(tuple(np.round(_base(env), 4)))
    assert len(starts) == 3, "different seeds start the base elsewhere"


def test_check_env_passes():
    env = make_env("GASIL-PushChair-v0", source="mesh", n_points=64, robot="mobile_dual_panda")
    check_env(env, warn=True)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_the_default_robot_is_the_mobile_base_the_fixed_pandas_stay_and_a_bad_one_is_refused(task):
    env = gym.make(task, obs_mode="none", sim_backend="physx_cpu")
    base = env.unwrapped
    assert base.robot_name == "mobile_dual_panda" and base.robot_uids == "mobile_dual_panda" and base.mobile
    assert gym.spaces.utils.flatdim(base.single_action_space) == 11
    env.close()
    env = gym.make(task, obs_mode="none", sim_backend="physx_cpu", robot="panda_fixed")
    base = env.unwrapped
    assert base.robot_name == "panda_fixed" and base.robot_uids == ("panda", "panda") and not base.mobile
    assert gym.spaces.utils.flatdim(base.single_action_space) == 8
    if task == "GASIL-PushChair-v0":
        env.reset(seed=0)
        assert 0.14 <= base.evaluate()["goal_distance"][0].item() <= 0.26
    env.close()
    with pytest.raises(ValueError, match=r"robot: expected one of \('mobile', 'panda_fixed', 'mobile_dual_panda'\)"):
        gym.make(task, obs_mode="none", sim_backend="physx_cpu", robot="fetch")
