import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

from sb3_gasil.common.spaces import PointCloudLayout
from sb3_gasil.envs import DrawerCategory, DrawerInstance, FastDrawerEnv
from sb3_gasil.envs.fast_drawer import N_MASKS
from sb3_gasil.experiments.evaluation import evaluate_success, random_policy

from .conftest import make_env


@pytest.mark.filterwarnings("ignore:Your observation .* has an unconventional shape")  # a custom extractor reads them
@pytest.mark.parametrize("obs_mode", ["pointcloud", "state"])
def test_check_env_passes(obs_mode):
    check_env(FastDrawerEnv(obs_mode=obs_mode, n_points=128), warn=True)


def test_observation_layout_and_masks():
    env = make_env(n_points=300)
    obs, info = env.reset(seed=3)
    layout = PointCloudLayout.from_space(env.observation_space)
    assert layout == PointCloudLayout(300, N_MASKS, 7)
    assert env.observation_space.contains(obs)
    assert obs["mask"][:, 0].sum() > 0 and obs["mask"][:, 1].sum() > 0
    assert not np.any(obs["mask"][:, 0] & obs["mask"][:, 1]), "drawer and handle masks are disjoint"
    assert "instance_id" in info and info["success"] is False


def test_same_seed_same_instance_and_heldout_differs():
    a, b = DrawerCategory(category_seed=5), DrawerCategory(category_seed=5)
    assert a.instances == b.instances
    assert DrawerCategory(category_seed=6).instances != a.instances
    train = {(i.depth, i.width, i.height, i.handle_type, i.travel) for i in (a[j] for j in a.ids("train"))}
    for j in a.ids("heldout"):
        inst = a[j]
        assert (inst.depth, inst.width, inst.height, inst.handle_type, inst.travel) not in train
    assert set(a.ids("train")).isdisjoint(a.ids("heldout"))
    assert len(a.ids("train")) == 42 and len(a.ids("heldout")) == 10


def test_instances_vary_in_geometry_and_strategy():
    cat = DrawerCategory()
    kinds = {cat[i].handle_type for i in cat.ids("all")}
    assert kinds == {"hbar", "vbar", "knob"}
    yaws = np.array([cat[i].yaw for i in cat.ids("all")])
    assert yaws.std() > 0.2


def _expert_episode(env, expert, iid, seed):
    env.reset(seed=seed, options={"instance_id": iid})
    expert.reset()
    actions, success = [], False
    for _ in range(100):
        action = expert.act()
        actions.append(action)
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            success = bool(terminated and info["success"])
            break
    return np.array(actions), success


def test_per_instance_experts_differ_by_instance_and_solve_the_category():
    from sb3_gasil.envs.fast_drawer import DrawerStrategy

    env = make_env(obs_mode="state", expert_style="per_instance")
    base = env.unwrapped
    expert = base.make_expert()
    ids = base.instance_ids("all")
    wins = [_expert_episode(env, expert, iid, seed=k)[1] for k, iid in enumerate(ids)]
    assert np.mean(wins) >= 0.9
    strategies = [DrawerStrategy.of(base.category[i], 0) for i in ids]
    assert strategies[0] == DrawerStrategy.of(base.category[0], 0), "fixed by the instance"
    for field in ("standoff", "grasp_t", "approach_gain", "pull_gain", "noise"):
        values = np.array([getattr(s, field) for s in strategies])
        assert np.std(values) > 0.15 * np.mean(np.abs(values)), field
    assert {np.sign(s.side[0]) for s in strategies} == {-1.0, 1.0}, "both approach sides occur"
    assert np.std([s.pull_lean for s in strategies]) > 0.1
    # Episode lengths spread with the strategy: demos of different instances differ in kind.
    lengths = [len(_expert_episode(env, expert, iid, seed=0)[0]) for iid in ids[:20]]
    uniform_env = make_env(obs_mode="state")
    uniform = uniform_env.unwrapped.make_expert()
    uniform_lengths = [len(_expert_episode(uniform_env, uniform, iid, seed=0)[0]) for iid in ids[:20]]
    assert np.std(lengths) > 1.5 * np.std(uniform_lengths)


def test_reset_respects_split_and_instance_option():
    env = make_env(obs_mode="state", split="heldout")
    seen = {env.reset(seed=s)[1]["instance_id"] for s in range(40)}
    assert seen <= set(env.unwrapped.instance_ids("heldout"))
    _, info = env.reset(seed=0, options={"instance_id": 7})
    assert info["instance_id"] == 7


def test_expert_solves_every_instance_and_terminates_on_success():
    env = make_env(obs_mode="state")
    ids = env.unwrapped.instance_ids("all")
    expert = env.unwrapped.make_expert()
    wins = 0
    for k, iid in enumerate(ids):
        env.reset(seed=k, options={"instance_id": iid})
        expert.reset()
        for _ in range(100):
            _, reward, terminated, truncated, info = env.step(expert.act())
            if terminated or truncated:
                break
        wins += int(terminated and info["success"])
        if terminated:
            assert reward == 1.0
    assert wins >= 0.95 * len(ids)


def test_time_limit_truncates_without_success():
    env = make_env(obs_mode="state")
    env.reset(seed=0)
    for _t in range(100):
        _, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
        assert not terminated
    assert truncated and not info["success"] and reward == 0.0


def test_random_policy_rarely_succeeds():
    env = make_env(obs_mode="state", split="heldout")
    rates = evaluate_success(random_policy(env.action_space, seed=0), env, env.unwrapped.instance_ids("heldout"), 3)
    assert np.mean(list(rates.values())) < 0.1


def test_drawer_moves_with_grasped_handle_in_cloud():
    env = make_env(n_points=200)
    obs0, _ = env.reset(seed=1, options={"instance_id": 0})
    expert = env.unwrapped.make_expert()
    for _ in range(100):
        obs, _, terminated, truncated, _ = env.step(expert.act())
        if terminated or truncated:
            break
    assert terminated
    moved = np.linalg.norm(obs["xyz"] - obs0["xyz"], axis=1)
    drawer = obs["mask"].any(axis=1)
    assert np.all(moved[drawer] > 0.1)
    inst = env.unwrapped.instance
    static = ~drawer & (moved < 1e-6)
    assert static.sum() > 0.5 * (~drawer).sum()
    assert isinstance(inst, DrawerInstance)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="expert_style"):
        make_env(expert_style="clever")
    with pytest.raises(ValueError, match="obs_mode"):
        FastDrawerEnv(obs_mode="rgbd")
    with pytest.raises(KeyError, match="instance_id 99"):
        FastDrawerEnv(instance_ids=[99])
    with pytest.raises(ValueError, match="split"):
        FastDrawerEnv(split="test")


def test_gym_make_registered():
    env = gym.make("GASIL-FastDrawer-v0")
    assert env.spec.max_episode_steps == 100


def test_expert_noise_scale_scales_the_per_instance_noise():
    def actions(scale):
        env = make_env(obs_mode="state", expert_style="per_instance", expert_noise_scale=scale)
        return _expert_episode(env, env.unwrapped.make_expert(), 3, seed=0)

    quiet, quiet_won = actions(0.0)
    again, _ = actions(0.0)
    noisy, _ = actions(1.0)
    np.testing.assert_array_equal(quiet, again)
    assert quiet_won, "without noise the strategy still opens the drawer"
    # without noise the motion action holds still between phases; with it, it changes on almost every step
    def still(a):
        return float((np.abs(np.diff(a[:, :3], axis=0)) < 1e-6).mean())

    assert still(quiet) > 0.5 and still(noisy) < 0.05
    half, _ = actions(0.5)
    assert np.abs(np.diff(half[:, :3], axis=0)).mean() < np.abs(np.diff(noisy[:, :3], axis=0)).mean()
    with pytest.raises(ValueError, match="expert_noise_scale"):
        make_env(obs_mode="state", expert_style="per_instance", expert_noise_scale=-1)
