import copy
import inspect
import zipfile

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_gasil import GAILSAC, METHODS
from sb3_gasil.adversarial.gail import AdversarialImitationMixin
from sb3_gasil.buffers.replay import GAILCompactDictReplayBuffer, GAILReplayBuffer
from sb3_gasil.data.demos import DemoDataset, DemoFormatError, Trajectory

from .conftest import SMALL_CLOUD, SMALL_STATE, TINY_DISC, TINY_EXTRACTOR, make_env
from .helpers import CountdownEnv

FAST = dict(learning_starts=50, batch_size=32, disc_batch_size=32, buffer_size=2000, expert_buffer_size=2000)


def _state_venv(n=2, seed=0):
    venv = DummyVecEnv([lambda: make_env(**SMALL_STATE) for _ in range(n)])
    venv.seed(seed)
    return venv


def _cloud_venv(n=2, seed=0):
    venv = DummyVecEnv([lambda: make_env(**SMALL_CLOUD) for _ in range(n)])
    venv.seed(seed)
    return venv


def _cloud_model(demos, **kw):
    return GAILSAC(
        "PointCloudPolicy", _cloud_venv(), expert_demos=demos, seed=0,
        policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32]), disc_kwargs=TINY_DISC,
        **{**FAST, **kw},
    )


def test_paper_defaults():
    model = GAILSAC("MlpPolicy", _state_venv(), _init_setup_model=False)
    assert (model.gamma, model.tau, model.batch_size, model.buffer_size) == (0.95, 0.005, 1024, 600_000)
    assert (model.n_disc_updates, model.disc_batch_size, model.disc_learning_rate) == (5, 1024, 5e-4)
    assert (model.gradient_steps, model.learning_starts, model.env_reward_coef) == (4, 4000, 0.0)


def test_short_pointcloud_learn_end_to_end(cloud_demo_file):
    model = _cloud_model(cloud_demo_file, **METHODS["V"], progressive_schedule=dict(stable_steps=5, growth_steps=10))
    assert isinstance(model.replay_buffer, GAILCompactDictReplayBuffer)
    model.learn(80)
    # Iterations run at 52, 54, ..., 80 env steps (2 envs, after learning_starts=50).
    assert model.adversary.disc_updates_done == 5 * ((80 - 50) // 2)
    assert model.adversary.alpha == 1.0
    for key in ("disc/loss", "disc/acc_expert", "disc/acc_generated", "disc/expert_reward", "disc/alpha"):
        assert key in model.logger.name_to_value, key
    assert len(model.adversary.generated_buffer) == 0 or len(model.adversary.generated_buffer) <= 2


def test_rewards_sampled_after_disc_update_reflect_new_discriminator(state_demos):
    model = GAILSAC("MlpPolicy", _state_venv(), expert_demos=state_demos, seed=0, **FAST)
    model.learn(60)
    disc = model.adversary.discriminator
    before = copy.deepcopy(disc)
    for _ in range(3):
        model.adversary.observe(*_gen_batch(model))
        model.adversary.train()
    batch = model.replay_buffer.sample(256)
    with th.no_grad():
        expected = th.nn.functional.softplus(-disc(batch.observations, batch.actions))
        stale = th.nn.functional.softplus(-before(batch.observations, batch.actions))
    assert th.allclose(batch.rewards, expected, atol=1e-6)
    assert not th.allclose(batch.rewards, stale, atol=1e-4)


def _gen_batch(model):
    data = model.replay_buffer
    n = data.size()
    return data.observations[:n, 0], data.actions[:n, 0]


def test_env_reward_coefficient_adds_env_reward(state_demos):
    model = GAILSAC("MlpPolicy", _state_venv(), expert_demos=state_demos, env_reward_coef=0.5, seed=0, **FAST)
    model.learn(60)
    model.replay_buffer.rewards[:] = 2.0
    batch = model.replay_buffer.sample(64)
    with th.no_grad():
        expected = model.adversary.discriminator.reward(batch.observations, batch.actions) + 1.0
    assert th.allclose(batch.rewards, expected, atol=1e-6)


def test_terminal_success_vs_timeout_bootstrapping():
    venv = DummyVecEnv([lambda i=i: CountdownEnv(success_after={0: 2}, max_steps=4, seed_offset=i) for i in range(2)])
    model = GAILSAC("MlpPolicy", venv, expert_demos=_countdown_demos(), learning_starts=10_000, buffer_size=1000, seed=0)
    model.learn(40)
    rb = model.replay_buffer
    n = rb.size()
    obs, nxt = rb.observations[:n].reshape(-1, 3), rb.next_observations[:n].reshape(-1, 3)
    dones, timeouts = rb.dones[:n].reshape(-1), rb.timeouts[:n].reshape(-1)
    success = (nxt[:, 1] == 0) & (nxt[:, 0] == 2)
    timeout = (nxt[:, 1] == 1) & (nxt[:, 0] == 4)
    assert success.sum() > 3 and timeout.sum() > 3
    # The terminal next-observation is the episode's last one, not the next episode's reset.
    assert np.all(nxt[:, 2] == obs[:, 2])
    assert np.all(dones[success] == 1) and np.all(timeouts[success] == 0)
    assert np.all(dones[timeout] == 1) and np.all(timeouts[timeout] == 1)
    assert np.all(dones[~(success | timeout)] == 0)
    batch = model.replay_buffer.sample(512)
    bn = batch.next_observations.numpy()
    sampled_done = batch.dones.numpy().ravel()
    assert np.all(sampled_done[(bn[:, 1] == 0) & (bn[:, 0] == 2)] == 1)  # success: no bootstrap
    assert np.all(sampled_done[(bn[:, 1] == 1)] == 0)  # time-out and mid-episode: bootstrap


def test_save_load_round_trip(tmp_path, cloud_demos):
    model = _cloud_model(cloud_demos, **METHODS["V"], progressive_schedule=dict(stable_steps=5, growth_steps=1000))
    model.learn(70)
    path = tmp_path / "model.zip"
    model.save(path)
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        assert "adversary.pth" in names
        assert sum(i.file_size for i in zf.infolist()) < 5_000_000
        data = zf.read("data").decode()
        assert "expert_demos" not in data
    loaded = GAILSAC.load(path, env=_cloud_venv(), expert_demos=cloud_demos)
    obs = loaded.env.reset()
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(a1, a2, atol=1e-6)
    for (k1, v1), (k2, v2) in zip(model.adversary.discriminator.state_dict().items(), loaded.adversary.discriminator.state_dict().items()):
        assert k1 == k2 and th.equal(v1, v2)
    assert loaded.adversary.disc_updates_done == model.adversary.disc_updates_done
    assert loaded.adversary.alpha == model.adversary.alpha > 0
    assert loaded.adversary.discriminator.alpha == model.adversary.alpha
    opt1, opt2 = model.adversary.optimizer.state_dict(), loaded.adversary.optimizer.state_dict()
    assert all(th.equal(opt1["state"][k]["exp_avg"], opt2["state"][k]["exp_avg"]) for k in opt1["state"])
    assert th.equal(model.log_ent_coef, loaded.log_ent_coef)
    assert loaded.critic.optimizer.state_dict()["state"].keys() == model.critic.optimizer.state_dict()["state"].keys()
    assert loaded.self_imitation_callback.state_dict() == model.self_imitation_callback.state_dict()
    steps = loaded.num_timesteps
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps == steps + 20
    assert loaded.adversary.disc_updates_done > model.adversary.disc_updates_done


def test_load_without_demos_predicts_but_refuses_to_learn(tmp_path, state_demos):
    model = GAILSAC("MlpPolicy", _state_venv(), expert_demos=state_demos, seed=0, **FAST)
    model.learn(60)
    model.save(tmp_path / "m.zip")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=_state_venv())
    loaded.predict(loaded.env.reset())
    with pytest.raises(ValueError, match="no expert demonstrations"):
        loaded.learn(10)
    loaded.set_expert_demos(state_demos)
    loaded.learn(10, reset_num_timesteps=False)


def test_prefill_puts_every_demo_transition_in_replay(state_demos):
    model = GAILSAC("MlpPolicy", _state_venv(), expert_demos=state_demos, prefill_replay_with_demos=True, **FAST)
    assert isinstance(model.replay_buffer, GAILReplayBuffer)
    rb = model.replay_buffer
    n = rb.size()
    stored = {(tuple(o), tuple(a)) for o, a in zip(rb.observations[:n].reshape(n * 2, -1), rb.actions[:n].reshape(n * 2, -1))}
    for traj in state_demos:
        for t in range(len(traj)):
            assert (tuple(traj.obs[t]), tuple(traj.actions[t])) in stored
    real_ends = (rb.dones[:n] == 1) & (rb.timeouts[:n] == 0)
    assert real_ends.sum() == len(state_demos)  # each demo ends by success: no bootstrap
    padded = rb.timeouts[:n] == 1  # padding steps bootstrap
    assert np.all(rb.dones[:n][padded] == 1)
    assert n * 2 == state_demos.n_transitions + padded.sum()


def test_boundary_errors(state_demos, cloud_demos):
    with pytest.raises(ValueError, match="VecNormalize"):
        GAILSAC("MlpPolicy", VecNormalize(_state_venv()), expert_demos=state_demos, **FAST).learn(10)
    with pytest.raises(ValueError, match="no expert demonstrations"):
        GAILSAC("MlpPolicy", _state_venv(), **FAST).learn(10)
    with pytest.raises(DemoFormatError, match="expected dict observations"):
        GAILSAC("MultiInputPolicy", _cloud_venv(), expert_demos=state_demos, **FAST)
    from stable_baselines3.common.buffers import ReplayBuffer

    with pytest.raises(TypeError, match="replay_buffer_class"):
        GAILSAC("MlpPolicy", _state_venv(), expert_demos=state_demos, replay_buffer_class=ReplayBuffer, **FAST)


def test_the_adversarial_part_drives_tqc_too(tmp_path, state_demos):
    from sb3_contrib import TQC

    from sb3_gasil.algorithms.gail_tqc import GAILTQC

    model = GAILTQC("MlpPolicy", _state_venv(), expert_demos=state_demos, instance_balanced=True, self_imitation=True,
                    seed=0, **FAST)
    assert isinstance(model, TQC) and isinstance(model.replay_buffer, GAILReplayBuffer)
    model.learn(70)
    assert model.adversary.disc_updates_done == 5 * ((70 - 50) // 2)
    model.save(tmp_path / "tqc.zip")
    loaded = GAILTQC.load(tmp_path / "tqc.zip", env=_state_venv(), expert_demos=state_demos)
    obs = loaded.env.reset()
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0], atol=1e-6)
    assert loaded.adversary.disc_updates_done == model.adversary.disc_updates_done


def test_grow_generator_follows_the_discriminator_schedule(tmp_path, cloud_demos):
    from sb3_gasil.policies.torch_layers import ProgressiveHead

    model = _cloud_model(cloud_demos, **METHODS["II"], grow_generator=True,
                         progressive_schedule=dict(stable_steps=5, growth_steps=100))
    heads = [m for m in model.policy.modules() if isinstance(m, ProgressiveHead)]
    assert len(heads) == 3  # actor, critic, critic target
    model.learn(70)
    assert 0 < model.adversary.alpha < 1
    assert all(h.alpha.item() == model.adversary.alpha for h in heads)
    model.save(tmp_path / "g.zip")
    loaded = GAILSAC.load(tmp_path / "g.zip", env=_cloud_venv(), expert_demos=cloud_demos)
    assert all(m.alpha.item() == model.adversary.alpha for m in loaded.policy.modules() if isinstance(m, ProgressiveHead))
    with pytest.raises(ValueError, match="progressive_discriminator=True"):
        GAILSAC("MlpPolicy", _state_venv(), grow_generator=True)


def test_subprocess_vector_env(state_demos):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id" makes each worker process import sb3_gasil, which registers the env there.
    venv = make_vec_env("sb3_gasil:GASIL-FastDrawer-v0", n_envs=2, env_kwargs=SMALL_STATE, vec_env_cls=SubprocVecEnv, seed=0)
    try:
        model = GAILSAC("MlpPolicy", venv, expert_demos=state_demos, self_imitation=True, instance_balanced=True, **FAST)
        model.learn(70)
        assert model.adversary.disc_updates_done > 0
    finally:
        venv.close()


def _countdown_demos(ids=(0, 1)):
    trajs = []
    for k, iid in enumerate(ids):
        for rep in range(1 + iid):  # instance 1 has twice instance 0's demo transitions
            obs = np.array([[0, iid, -1], [1, iid, -1], [2, iid, -1]], np.float32)
            trajs.append(Trajectory(obs, np.zeros((2, 1), np.float32), np.array([False, True]), np.array([False, False]),
                                    np.array([False, True]), iid, 10 * k + rep))
    return DemoDataset(trajs)


def test_episode_triggered_disc_phase_holds_every_transition_since_the_last():
    venv = DummyVecEnv([lambda i=i: CountdownEnv(success_after={0: 2, 1: 3}, max_steps=5, seed_offset=i) for i in range(3)])
    model = GAILSAC("MlpPolicy", venv, expert_demos=_countdown_demos(), seed=0, learning_starts=0, batch_size=8,
                    disc_batch_size=8, buffer_size=1000, n_disc_updates=1, train_freq=2, gradient_steps=1,
                    disc_train_freq=(4, "episode"))
    phases, finished = [], [0]
    trainer = model.adversary
    original = trainer.train

    def spy(num_timesteps=0, logger=None):
        phases.append((model.num_timesteps, len(trainer.generated_buffer), finished[0]))
        return original(num_timesteps, logger)

    trainer.train = spy

    iterations = []  # (env steps, episodes finished) at the end of every rollout, just before train()

    class CountEpisodes(BaseCallback):
        def _on_step(self):
            finished[0] += int(np.sum(self.locals["dones"]))
            return True

        def _on_rollout_end(self):
            iterations.append((self.num_timesteps, finished[0]))

    model.learn(120, callback=CountEpisodes())
    assert len(phases) >= 3
    last_steps = 0
    for steps, held, _ in phases:
        assert held == steps - last_steps, "B_G holds exactly the transitions since the last phase"
        last_steps = steps
    # A phase runs at exactly those iterations where >= 4 episodes have finished since the last one.
    expected, since = [], 0
    for steps, episodes in iterations:
        if episodes - since >= 4:
            expected.append(steps)
            since = episodes
    assert [p[0] for p in phases] == expected[: len(phases)]
    assert len(expected) - len(phases) <= 1  # the last rollout may end the run before its train()


def test_disc_train_freq_spellings():
    from sb3_gasil.adversarial.gail import parse_disc_train_freq

    assert parse_disc_train_freq(3) == (3, "step")
    assert parse_disc_train_freq((8, "episode")) == (8, "episode")
    assert parse_disc_train_freq([8, "episode"]) == (8, "episode")  # as YAML gives it
    for bad in (0, (2, "episodes"), (1.5, "step"), (1, 2, 3)):
        with pytest.raises(ValueError, match="disc_train_freq"):
            parse_disc_train_freq(bad)


def test_auto_buffer_sizes_follow_the_demos():
    from sb3_gasil.buffers.expert import InstanceBalancedExpertBuffer

    demos = _countdown_demos()  # instance 0: 2 transitions, instance 1: 4
    venv = DummyVecEnv([lambda: CountdownEnv()])
    clib = GAILSAC("MlpPolicy", venv, expert_demos=demos, **METHODS["IV"], slot_capacity="auto", buffer_size=100)
    assert isinstance(clib.expert_buffer, InstanceBalancedExpertBuffer)
    assert {len(s) for s in clib.expert_buffer.slots.values()} == {2, 4}
    assert all(s.capacity == 9 for s in clib.expert_buffer.slots.values())  # ceil(3 x mean 3)
    fifo = GAILSAC("MlpPolicy", venv, expert_demos=demos, **METHODS["III"], expert_buffer_size="auto", buffer_size=100)
    assert fifo.expert_buffer.storage.capacity == 9  # ceil(1.5 x 6)
    more = DemoDataset(list(demos) * 3)
    fifo.set_expert_demos(more)
    assert fifo.expert_buffer.storage.capacity == 27, "sized again from the new demos"
    assert fifo.expert_buffer_size == "auto", "kept as given, so a loaded model sizes its buffer again"
    with pytest.raises(ValueError, match="slot_capacity"):
        GAILSAC("MlpPolicy", venv, expert_demos=demos, slot_capacity="big")


def test_clib_model_loaded_without_demos_keeps_its_slots_and_predicts(tmp_path, state_demos):
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy

    model = GAILSAC("MlpPolicy", _state_venv(), expert_demos=state_demos, seed=0, **METHODS["IV"],
                    **{**FAST, "slot_capacity": 500})
    model.learn(60)
    model.save(tmp_path / "m.zip")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=_state_venv())
    assert loaded.expert_buffer.instance_ids == sorted(set(state_demos.instance_ids))
    assert len(loaded.expert_buffer) == 0
    env = make_env(**SMALL_STATE)
    rates = evaluate_success(model_policy(loaded), env, env.unwrapped.instance_ids("heldout")[:2], episodes_per_instance=1)
    assert len(rates) == 2
    with pytest.raises(ValueError, match="no expert demonstrations"):
        loaded.learn(10)
    loaded.set_expert_demos(state_demos)
    loaded.learn(10, reset_num_timesteps=False)


#: SAC arguments that GAILSAC does not take, and why
EXCLUDED_SAC_ARGS = {"n_steps": "an n-step return sums the stored env rewards, while GAIL's reward is D's at each (s, a) "
                                "when sampled; SB3 also ignores n_steps once replay_buffer_class is set, as GAILSAC does"}


def test_gailsac_takes_every_sac_argument_but_the_listed_exclusions():
    assert set(inspect.signature(SAC).parameters) - set(inspect.signature(GAILSAC).parameters) == set(EXCLUDED_SAC_ARGS)


def test_gailsac_gail_defaults_are_those_of_init_adversarial():
    gail = {n: p for n, p in inspect.signature(AdversarialImitationMixin._init_adversarial).parameters.items() if n != "self"}
    ours = inspect.signature(GAILSAC).parameters
    assert {name: p.default for name, p in gail.items()} == {name: ours[name].default for name in gail}


def test_bf16_autocast_runs_the_updates_in_bfloat16_and_keeps_float32_parameters(state_demos):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from .conftest import SMALL_STATE, make_env

    model = GAILSAC("MlpPolicy", DummyVecEnv([lambda: make_env(**SMALL_STATE)] * 2), expert_demos=state_demos, amp="bf16",
                    learning_starts=20, batch_size=16, disc_batch_size=16, buffer_size=1000, expert_buffer_size=1000,
                    policy_kwargs=dict(net_arch=[16]), seed=0)
    seen: dict[str, set] = {"critic": set(), "disc": set()}
    critic_linear = next(m for m in model.critic.modules() if isinstance(m, th.nn.Linear))
    disc_linear = next(m for m in model.adversary.discriminator.modules() if isinstance(m, th.nn.Linear))
    critic_linear.register_forward_hook(lambda m, i, o: seen["critic"].add(o.dtype))
    disc_linear.register_forward_hook(lambda m, i, o: seen["disc"].add(o.dtype))
    model.learn(60)
    assert th.bfloat16 in seen["critic"] and th.bfloat16 in seen["disc"]
    assert model._n_updates > 0 and model.adversary.disc_updates_done > 0
    assert all(p.dtype == th.float32 and th.isfinite(p).all() for p in model.policy.parameters())
    # rollouts are not autocast: the action the policy predicts is float32 from float32 nets
    obs = model.env.reset()
    seen["critic"].clear()
    model.critic(th.as_tensor(obs, dtype=th.float32), th.zeros((2, 4)))
    assert seen["critic"] == {th.float32}
    with pytest.raises(ValueError, match="amp"):
        GAILSAC("MlpPolicy", make_env(**SMALL_STATE), expert_demos=state_demos, amp="fp16")
