import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples

from sb3_gasil.algorithms.sacfd import SACfD
from sb3_gasil.buffers.replay import DemoMixDictReplayBuffer, DemoMixReplayBuffer
from sb3_gasil.data.demos import DemoDataset, Trajectory

from .conftest import SMALL_CLOUD, SMALL_STATE, TINY_EXTRACTOR, make_env


def _fill(buffer, n, value, dict_obs=False):
    for _ in range(n):
        o = {"a": np.full((1, 2), value, np.float32)} if dict_obs else np.full((1, 2), value, np.float32)
        buffer.add(o, o, np.zeros((1, 1), np.float32), np.zeros(1), np.zeros(1), [{}])


@pytest.mark.parametrize("dict_obs", [False, True])
@pytest.mark.parametrize("ratio", [0.5, 0.25])
def test_batches_hold_the_set_share_of_demos_and_keep_sb3s_samples(dict_obs, ratio):
    obs_space = spaces.Dict({"a": spaces.Box(-9, 9, (2,))}) if dict_obs else spaces.Box(-9, 9, (2,))
    cls = DemoMixDictReplayBuffer if dict_obs else DemoMixReplayBuffer
    buffer = cls(100, obs_space, spaces.Box(-1, 1, (1,)), "cpu", demo_ratio=ratio)
    demo_obs = {"a": np.full((20, 2), 7.0, np.float32)} if dict_obs else np.full((20, 2), 7.0, np.float32)
    buffer.set_demos(demo_obs, demo_obs, np.zeros((20, 1), np.float32), np.ones(20), np.zeros(20))
    assert (buffer.sample(16).rewards == 1).all(), "all demos while the online part is empty"
    _fill(buffer, 50, 1.0, dict_obs)
    batch = buffer.sample(64)
    assert isinstance(batch, DictReplayBufferSamples if dict_obs else ReplayBufferSamples)
    obs = batch.observations["a"] if dict_obs else batch.observations
    assert obs.shape == (64, 2) and batch.rewards.shape == (64, 1) and batch.dones.shape == (64, 1)
    assert int((obs[:, 0] == 7.0).sum()) == round(ratio * 64)
    assert th.equal(batch.rewards[:, 0] == 1, obs[:, 0] == 7.0), "rewards travel with their demos"


def test_ratio_zero_samples_demos_in_proportion():
    np.random.seed(0)
    buffer = DemoMixReplayBuffer(1000, spaces.Box(-9, 9, (2,)), spaces.Box(-1, 1, (1,)), "cpu", demo_ratio=0.0)
    demo = np.full((100, 2), 7.0, np.float32)
    buffer.set_demos(demo, demo, np.zeros((100, 1), np.float32), np.ones(100), np.zeros(100))
    _fill(buffer, 300, 1.0)
    share = np.mean([(buffer.sample(256).observations[:, 0] == 7.0).float().mean().item() for _ in range(40)])
    assert share == pytest.approx(0.25, abs=0.02)
    with pytest.raises(ValueError, match="demo_ratio"):
        DemoMixReplayBuffer(10, spaces.Box(-9, 9, (2,)), spaces.Box(-1, 1, (1,)), demo_ratio=1.5)


def test_sacfd_learns_on_sparse_reward_with_layer_norm_critics(state_demos, tmp_path):
    env = make_env(**SMALL_STATE)
    model = SACfD("MlpPolicy", env, expert_demos=state_demos, seed=0, learning_starts=50, batch_size=32,
                  buffer_size=2000, policy_kwargs=dict(net_arch=[32], n_critics=3))
    assert len(model.critic.q_networks) == 3
    assert any(isinstance(m, th.nn.LayerNorm) for m in model.critic.q_networks[0])
    rewards = model.replay_buffer.demo_buffer.rewards[:, 0]
    assert rewards.sum() == len(state_demos), "1 at each demo's terminal success step"
    model.learn(120)
    model.save(tmp_path / "sacfd.zip")
    loaded = SACfD.load(tmp_path / "sacfd.zip", env=env, expert_demos=state_demos)
    assert loaded.replay_buffer.demo_buffer.size() == state_demos.n_transitions
    assert any(isinstance(m, th.nn.LayerNorm) for m in loaded.critic.q_networks[0])
    with pytest.raises(ValueError, match="no expert demonstrations"):
        SACfD("MlpPolicy", env, learning_starts=10).learn(20)


def test_sacfd_runs_the_pointcloud_policy(cloud_demos):
    env = make_env(**SMALL_CLOUD)
    model = SACfD("PointCloudPolicy", env, expert_demos=cloud_demos, seed=0, learning_starts=20, batch_size=16,
                  buffer_size=500, policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[16],
                                                      critic_layer_norm=True))
    model.learn(40)
    assert any(isinstance(m, th.nn.LayerNorm) for m in model.critic.q_networks[0])


class _Stairs(gym.Env):
    """Three stairs: an action above 0.8 climbs one; reward 1 on reaching the top, else 0; 8 steps at most."""

    observation_space = spaces.Box(0, 1, (4,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def _obs(self):
        return np.eye(4, dtype=np.float32)[self.stair]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.stair, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        self.stair += int(float(action[0]) > 0.8)
        top = self.stair == 3
        return self._obs(), float(top), top, self.t >= 8 and not top, {"is_success": top}


def _stairs_demos(n=5):
    return DemoDataset([
        Trajectory(obs=np.eye(4, dtype=np.float32), actions=np.full((3, 1), 0.9, np.float32),
                   terminated=np.array([False, False, True]), truncated=np.zeros(3, bool),
                   success=np.array([False, False, True]), instance_id=0, episode_id=i)
        for i in range(n)
    ])


def _success_rate(act, env, episodes):
    wins = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        while True:
            obs, _, terminated, truncated, _ = env.step(act(obs))
            if terminated or truncated:
                wins += int(terminated)
                break
    return wins / episodes


def test_sacfd_learns_a_sparse_task_from_demos_with_its_default_temperature():
    env = _Stairs()
    env.action_space.seed(0)
    assert _success_rate(lambda _: env.action_space.sample(), env, 200) < 0.1, "random actions must not solve it"
    model = SACfD("MlpPolicy", env, expert_demos=_stairs_demos(), seed=0, learning_starts=100, batch_size=64,
                  gamma=0.9, policy_kwargs=dict(net_arch=[32, 32]))
    assert float(model.log_ent_coef.exp()) == pytest.approx(0.01)
    model.learn(800)
    assert _success_rate(lambda o: model.predict(o, deterministic=True)[0], env, 10) == 1.0


def test_sacfd_with_the_bc_term_fits_the_demos_saves_loads_and_resumes_exactly(state_demos, tmp_path):
    """SAC + BC on the sparse reward: GAILSAC's term, on pairs from the demo part of the replay buffer."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_gasil.adversarial.bc_term import bc_loss
    from sb3_gasil.data.demos import scale_demo_actions
    from sb3_gasil.experiments.checkpoints import CheckpointCallback, load_checkpoint

    def model(**kw):
        venv = DummyVecEnv([lambda: make_env(**SMALL_STATE) for _ in range(2)])
        return SACfD("MlpPolicy", venv, expert_demos=state_demos, seed=0, learning_starts=40, batch_size=32,
                     buffer_size=2000, device="cpu", policy_kwargs=dict(net_arch=[32]), **kw)

    assert model().bc_hook is None, "off by default: plain SACfD"
    scaled = scale_demo_actions(state_demos, model().action_space)
    obs = th.as_tensor(np.concatenate([t.obs[:-1] for t in scaled.trajectories]))
    act = th.as_tensor(np.concatenate([t.actions for t in scaled.trajectories]))
    straight = model(bc_term=dict(coef=50.0), learning_rate=1e-3)
    with th.no_grad():
        before = float(bc_loss(straight.actor, obs, act))
    ckpts = CheckpointCallback(100, tmp_path / "ckpt", keep=None)
    straight.learn(200, callback=ckpts)
    with th.no_grad():
        after = float(bc_loss(straight.actor, obs, act))
    assert after < 0.5 * before, (before, after)
    assert straight.logger.name_to_value["train/bc_weight"] == 50.0
    assert straight.logger.name_to_value["train/bc_loss"] > 0
    # Without the term, the same run leaves the actor farther from the demos' actions.
    plain = model(learning_rate=1e-3)
    plain.learn(200)
    with th.no_grad():
        assert float(bc_loss(plain.actor, obs, act)) > after
    # save / load keep the term; a checkpoint resumes to the very same parameters.
    straight.save(tmp_path / "m.zip")
    loaded = SACfD.load(tmp_path / "m.zip", env=model().get_env(), expert_demos=state_demos)
    assert loaded.bc_hook is not None and loaded.bc_term.coef == 50.0
    resumed = load_checkpoint(ckpts.saved[0], device="cpu")
    assert resumed.num_timesteps == 100 and resumed.bc_hook is not None
    resumed.learn(200 - resumed.num_timesteps, reset_num_timesteps=False)
    assert resumed._n_updates == straight._n_updates > 0
    for (name, a), b in zip(straight.policy.state_dict().items(), resumed.policy.state_dict().values()):
        th.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    with pytest.raises(ValueError, match="bc_term.coef"):
        model(bc_term=dict(coef=-1.0))
    with pytest.raises(ValueError, match="SACfD's term draws from the demonstrations"):
        model(bc_term=dict(coef=1.0, source="expert_buffer"))
    with pytest.warns(DeprecationWarning, match="bc_coef"):
        assert model(bc_coef=2.0).bc_term.coef == 2.0
    bare = SACfD("MlpPolicy", make_env(**SMALL_STATE), learning_starts=0, bc_term=dict(coef=1.0))
    with pytest.raises(ValueError, match="needs the demonstrations"):
        bare._sample_demo_pairs(4)


def test_the_target_is_the_minimum_over_a_random_subset_of_the_ensemble(state_demos, tmp_path):
    """target_q_subset=k: the target critic returns k of its n Q-values, drawn anew at every call (so SB3's TD
    target is the minimum over k); the online critic returns all n; the setting survives save / load."""
    env = make_env(**SMALL_STATE)
    model = SACfD("MlpPolicy", env, expert_demos=state_demos, seed=0, learning_starts=20, batch_size=16,
                  buffer_size=2000, policy_kwargs=dict(net_arch=[16], n_critics=5, target_q_subset=2))
    obs = th.as_tensor(np.stack([env.observation_space.sample() for _ in range(4)]))
    act = th.zeros((4, *env.action_space.shape))
    with th.no_grad():
        for i, q_net in enumerate(model.critic_target.q_networks):  # distinguishable target Q-networks: Q_i = i
            q_net[-1].weight.zero_()
            q_net[-1].bias.fill_(float(i))
        assert len(model.critic(obs, act)) == 5
        drawn = [tuple(int(q[0, 0]) for q in model.critic_target(obs, act)) for _ in range(40)]
    assert all(len(d) == 2 and len(set(d)) == 2 for d in drawn)
    assert len({frozenset(d) for d in drawn}) > 3  # drawn afresh, not one fixed pair
    model.learn(40)
    model.save(tmp_path / "m.zip")
    loaded = SACfD.load(tmp_path / "m.zip", env=env, expert_demos=state_demos)
    assert loaded.policy.target_q_subset == 2 and len(loaded.critic_target(obs, act)) == 2
    with pytest.raises(ValueError, match=r"target_q_subset: expected None or an int in \[1, n_critics=2\], got 3"):
        SACfD("MlpPolicy", env, expert_demos=state_demos, policy_kwargs=dict(target_q_subset=3))
