"""The four SAPIEN tasks on the fixed Panda(s): they build and step on CPU, their experts succeed, resets are seeded.

The mobile robots, the tasks' default, have their own modules (test_maniskill_mobile, test_maniskill_bimanual_mobile);
here every env pins ``robot="panda_fixed"``: the action sizes and expert cases are the fixed robots'."""

import numpy as np
import pytest

from sb3_gasil.envs.maniskill import TASK_IDS, make_env

from .helpers import assert_expert_solves

pytestmark = pytest.mark.maniskill
FIXED = dict(robot="panda_fixed")
ACTION_DIMS = {"GASIL-OpenCabinetDrawer-v0": 7, "GASIL-OpenCabinetDoor-v0": 7, "GASIL-PushChair-v0": 8, "GASIL-MoveBucket-v0": 8}
# a training and a held-out instance per task, each solved by the expert in the runs of benchmarks/maniskill_tasks.py
EXPERT_CASES = {
    "GASIL-OpenCabinetDrawer-v0": (3, 44),
    "GASIL-OpenCabinetDoor-v0": (1, 28),
    "GASIL-PushChair-v0": (0, 30),
    "GASIL-MoveBucket-v0": (2, 30),
}


@pytest.fixture(scope="module", params=TASK_IDS)
def task_env(request):
    env = make_env(request.param, source="mesh", n_points=128, split="all", **FIXED)
    yield request.param, env
    env.close()


def test_builds_and_steps_on_cpu(task_env):
    task, env = task_env
    assert env.action_space.shape == (ACTION_DIMS[task],)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert isinstance(info["instance_id"], int) and info["success"] is False
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert env.observation_space.contains(obs)
        assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert env.unwrapped.device.type == "cpu" and not env.unwrapped.gpu_sim_enabled


def test_expert_reaches_success_on_a_train_and_a_heldout_instance(task_env):
    task, env = task_env
    assert_expert_solves(task, env, EXPERT_CASES[task])


def test_seeded_reset_gives_the_same_instance_and_scene(task_env):
    task, env = task_env
    obs_a, info_a = env.reset(seed=11)
    obs_b, info_b = env.reset(seed=11)
    assert info_a["instance_id"] == info_b["instance_id"]
    np.testing.assert_array_equal(obs_a["xyz"], obs_b["xyz"])
    np.testing.assert_array_equal(obs_a["state"], obs_b["state"])
    seen = {env.reset(seed=s)[1]["instance_id"] for s in range(6)}
    assert len(seen) > 1, "different seeds draw different instances"


def test_reset_on_a_named_instance_and_a_bad_one(task_env):
    task, env = task_env
    base = env.unwrapped
    iid = base.instance_ids("heldout")[0]
    _, info = env.reset(seed=0, options={"instance_id": iid})
    assert info["instance_id"] == iid == base.current_instance_id
    with pytest.raises(KeyError, match="instance_id 999"):
        env.reset(seed=0, options={"instance_id": 999})


def test_split_restricts_the_draw():
    env = make_env("GASIL-OpenCabinetDoor-v0", source="mesh", n_points=64, split="heldout", **FIXED)
    heldout = set(env.unwrapped.instance_ids("heldout"))
    assert {env.reset(seed=s)[1]["instance_id"] for s in range(8)} <= heldout
    env.close()
    with pytest.raises(ValueError, match="split"):
        make_env("GASIL-OpenCabinetDoor-v0", split="test", **FIXED)


def test_success_and_dense_reward_follow_the_drawer_state():
    env = make_env("GASIL-OpenCabinetDrawer-v0", source="mesh", n_points=64, reward_mode="dense", instance_ids=[5], **FIXED)
    base = env.unwrapped
    env.reset(seed=0)
    _, r_closed, *_ = env.step(np.zeros(7, np.float32))
    info = base.evaluate()
    assert not bool(info["success"][0]) and float(info["open_fraction"][0]) < 0.05
    qpos = base.cabinet.get_qpos()
    qpos[:, base.instances[0].target] = base.instances[0].travel  # fully open, at rest
    base.cabinet.set_qpos(qpos)
    base.cabinet.set_qvel(qpos * 0)
    info = base.evaluate()
    assert bool(info["success"][0]) and float(info["open_fraction"][0]) == pytest.approx(1.0, abs=1e-4)
    assert float(base.compute_dense_reward(None, None, info)[0]) == 5.0 > r_closed
    env.close()
