"""The cabinet tasks on ManiSkill's mobile Fetch (``robot="fetch"``): they build and step, the expert drives in and
succeeds, resets are seeded, the SB3 env passes ``check_env``; Fetch is the default (``robot="mobile"``), and
``robot="panda_fixed"`` is still the fixed Panda."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.env_checker import check_env

from sb3_gasil.envs.maniskill import make_env
from sb3_gasil.envs.maniskill.cabinet import MOBILE_START_DISTANCE

from .helpers import assert_expert_solves

pytestmark = pytest.mark.maniskill
TASKS = ("GASIL-OpenCabinetDrawer-v0", "GASIL-OpenCabinetDoor-v0")
# a training and a held-out instance per task, each solved by the mobile expert in benchmarks/studies/mobile_tasks.py's runs
EXPERT_CASES = {"GASIL-OpenCabinetDrawer-v0": (3, 44), "GASIL-OpenCabinetDoor-v0": (1, 28)}


@pytest.fixture(scope="module", params=TASKS)
def mobile_env(request):
    env = make_env(request.param, source="mesh", n_points=128, split="all", robot="fetch")
    yield request.param, env
    env.close()


def _base_and_handle(env):
    base = env.unwrapped
    return base.agent.robot.get_qpos()[0, :3].numpy(), base.handle_grasp_point()[0].numpy()


def test_builds_and_steps_and_drives_the_base(mobile_env):
    task, env = mobile_env
    assert env.action_space.shape == (12,)  # arm 6, gripper 1, body 3, base 2
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs["state"].shape == (37,)
    assert isinstance(info["instance_id"], int) and info["success"] is False
    start, _ = _base_and_handle(env)
    drive = np.zeros(12, np.float32)
    drive[-2] = 0.5  # forward at 0.5 m/s
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(drive)
        assert env.observation_space.contains(obs)
        assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    moved, _ = _base_and_handle(env)
    heading = np.array([np.cos(start[2]), np.sin(start[2])])
    assert np.dot(moved[:2] - start[:2], heading) > 0.05, "the base drives forward"
    assert env.unwrapped.device.type == "cpu" and not env.unwrapped.gpu_sim_enabled


def test_the_base_starts_away_from_the_handle(mobile_env):
    task, env = mobile_env
    for seed in range(4):
        env.reset(seed=seed)
        base, handle = _base_and_handle(env)
        dist = np.linalg.norm(handle[:2] - base[:2])
        assert MOBILE_START_DISTANCE[0] - 0.01 <= dist <= MOBILE_START_DISTANCE[1] + 0.01


def test_expert_reaches_success_on_a_train_and_a_heldout_instance(mobile_env):
    task, env = mobile_env
    assert_expert_solves(task, env, EXPERT_CASES[task])


def test_seeded_reset_gives_the_same_instance_and_scene(mobile_env):
    task, env = mobile_env
    obs_a, info_a = env.reset(seed=11)
    base_a, _ = _base_and_handle(env)
    obs_b, info_b = env.reset(seed=11)
    base_b, _ = _base_and_handle(env)
    assert info_a["instance_id"] == info_b["instance_id"]
    np.testing.assert_array_equal(base_a, base_b)
    np.testing.assert_array_equal(obs_a["xyz"], obs_b["xyz"])
    np.testing.assert_array_equal(obs_a["state"], obs_b["state"])
    starts = set()
    for seed in range(3):
        env.reset(seed=seed, options={"instance_id": 0})
        starts.add(tuple(np.round(_base_and_handle(env)[0], 4)))
    assert len(starts) == 3, "different seeds start the base elsewhere"


def test_check_env_passes():
    env = make_env("GASIL-OpenCabinetDrawer-v0", source="mesh", n_points=64, robot="fetch")
    check_env(env, warn=True)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_the_default_robot_is_fetch_the_fixed_panda_stays_and_a_bad_one_is_refused(task):
    for kwargs in ({}, {"robot": "mobile"}):
        env = gym.make(task, obs_mode="none", sim_backend="physx_cpu", **kwargs)
        base = env.unwrapped
        assert base.robot_name == "fetch" and base.robot_uids == "fetch" and base.mobile
        assert base.single_action_space.shape == (12,)
        env.close()
    env = gym.make(task, obs_mode="none", sim_backend="physx_cpu", robot="panda_fixed")
    base = env.unwrapped
    assert base.robot_name == "panda_fixed" and base.robot_uids == "panda" and not base.mobile
    assert base.single_action_space.shape == (7,)
    env.close()
    with pytest.raises(ValueError, match=r"robot: expected one of \('mobile', 'panda_fixed', 'fetch'\), got 'ur5'"):
        gym.make(task, obs_mode="none", sim_backend="physx_cpu", robot="ur5")


def test_make_env_names_the_robot_it_resolved():
    from sb3_gasil.envs.maniskill.factory import task_env_kwargs

    assert task_env_kwargs("GASIL-OpenCabinetDoor-v0", {"n_points": 5}) == {"n_points": 5, "robot": "fetch"}
    assert task_env_kwargs("GASIL-OpenCabinetDoor-v0", {"robot": "panda_fixed"}) == {"robot": "panda_fixed"}
    assert task_env_kwargs("PickCube-v1", {}) == {}, "ManiSkill's own tasks are left alone"


def test_the_robot_frame_turns_points_and_state_with_the_base():
    """``point_origin="robot"``: the tcp origin's points turned by the base's yaw; the state without the base's world
    pose and with the TCP relative to the base; on the fixed Panda it is the tcp origin."""
    from sb3_gasil.envs.maniskill.frames import turn_into

    for robot, base_dims in (("fetch", 3), ("panda_fixed", 0)):
        obs = {}
        for origin in ("tcp", "robot"):
            env = make_env("GASIL-OpenCabinetDrawer-v0", source="mesh", n_points=64, robot=robot,
                           point_origin=origin, robot_velocities=False)
            obs[origin] = env.reset(seed=3)[0]
            if origin == "robot":
                base = env.unwrapped.robot_base_pose()[0]
                tcp = env.unwrapped.agent.tcp.pose.p[0]
            env.close()
        assert obs["robot"]["state"].shape[0] == obs["tcp"]["state"].shape[0] - base_dims, robot
        turned = turn_into(torch.as_tensor(obs["tcp"]["xyz"])[None], base[None, 2])[0].numpy()
        np.testing.assert_allclose(obs["robot"]["xyz"], turned, atol=1e-5)
        expected_tcp = turn_into((tcp - torch.cat([base[:2], torch.zeros(1)]))[None], base[None, 2])[0].numpy()
        np.testing.assert_allclose(obs["robot"]["state"][-7:-4], expected_tcp, atol=1e-5)
        if robot == "fetch":
            assert abs(float(base[2])) > 0.1, "a start turned away from the world's axes"
            # Fetch's hand rests 0.62 m ahead of the base's centre and 0.26 m to its right
            np.testing.assert_allclose(obs["robot"]["state"][-7:-5], [0.62, -0.26], atol=0.03)
        else:
            np.testing.assert_allclose(obs["robot"]["xyz"], obs["tcp"]["xyz"], atol=1e-6)
            np.testing.assert_allclose(obs["robot"]["state"], obs["tcp"]["state"], atol=1e-6)


def test_without_the_fingers_the_state_leaves_out_fetchs_two_finger_joints():
    obs = {}
    for fingers in (True, False):
        env = make_env("GASIL-OpenCabinetDrawer-v0", source="mesh", n_points=64, robot="fetch", robot_velocities=False,
                       robot_fingers=fingers)
        obs[fingers] = env.reset(seed=3)[0]["state"]
        env.close()
    # qpos: base 3, torso, head pan, shoulder pan, head tilt, 6 more arm joints, then the two fingers; the TCP pose
    assert obs[True].shape == (22,) and obs[False].shape == (20,)
    np.testing.assert_array_equal(obs[False], np.r_[obs[True][:13], obs[True][15:]])
    np.testing.assert_allclose(obs[True][13:15], [0.04, 0.04], atol=0.011)  # open fingers at the reset
