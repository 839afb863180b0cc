import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_gasil.adversarial.discriminator import Discriminator
from sb3_gasil.adversarial.trainer import DiscriminatorTrainer
from sb3_gasil.buffers.expert import ExpertBuffer, GeneratedBuffer


def test_warm_attention_trains_the_attention_branch_while_alpha_is_zero():
    obs_space = spaces.Box(-1, 1, (6,))
    act_space = spaces.Box(-1, 1, (2,))
    rng = np.random.default_rng(0)
    grads = {}
    for warm in (False, True):
        th.manual_seed(0)
        disc = Discriminator(obs_space, act_space, progressive=True, width=8, mlp_hidden=(8,), n_heads=2,
                             flat_token_groups=[[0, 3], [3, 6]], warm_attention=warm)
        expert = ExpertBuffer(obs_space, act_space, 100, seed=0)
        expert.add(rng.normal(size=(50, 6)).astype(np.float32), rng.uniform(-1, 1, (50, 2)).astype(np.float32), 0)
        generated = GeneratedBuffer(obs_space, act_space, 100, seed=0)
        generated.add(rng.normal(size=(50, 6)).astype(np.float32), rng.uniform(-1, 1, (50, 2)).astype(np.float32))
        before = [p.detach().clone() for p in disc.head.attention_pool.parameters()]
        DiscriminatorTrainer(disc, expert, generated, batch_size=16, n_updates=3).train()
        assert disc.alpha == 0.0
        grads[warm] = any(not th.equal(b, p) for b, p in zip(before, disc.head.attention_pool.parameters()))
    assert grads == {False: False, True: True}
    with pytest.raises(ValueError, match="warm_attention"):
        Discriminator(obs_space, act_space, flat_tokens=2, warm_attention=True)


def test_the_discriminator_rests_in_eval_mode_and_relabels_alike_in_either_mode():
    obs_space = spaces.Box(-1, 1, (6,))
    act_space = spaces.Box(-1, 1, (2,))
    rng = np.random.default_rng(1)
    th.manual_seed(0)
    disc = Discriminator(obs_space, act_space, progressive=True, width=8, mlp_hidden=(8,), n_heads=2,
                         flat_token_groups=[[0, 3], [3, 6]])
    expert = ExpertBuffer(obs_space, act_space, 100, seed=0)
    expert.add(rng.normal(size=(50, 6)).astype(np.float32), rng.uniform(-1, 1, (50, 2)).astype(np.float32), 0)
    generated = GeneratedBuffer(obs_space, act_space, 100, seed=0)
    generated.add(rng.normal(size=(50, 6)).astype(np.float32), rng.uniform(-1, 1, (50, 2)).astype(np.float32))
    trainer = DiscriminatorTrainer(disc, expert, generated, batch_size=16, n_updates=2)
    assert not disc.training  # from construction on
    obs, act = th.as_tensor(rng.normal(size=(8, 6)), dtype=th.float32), th.zeros(8, 2)
    resting = trainer.reward(obs, act)
    disc.train()  # a user's train(): the relabelling still runs D in eval mode, and gives D its mode back
    assert th.allclose(trainer.reward(obs, act), resting, atol=1e-6) and disc.training
    trainer.train()
    assert not disc.training and trainer.disc_updates_done == 2


def _separable(seed, n=200):
    """Expert and generated pairs that D can tell apart (shifted observations)."""
    obs_space, act_space = spaces.Box(-5, 5, (6,)), spaces.Box(-1, 1, (2,))
    rng = np.random.default_rng(seed)
    expert = ExpertBuffer(obs_space, act_space, 1000, seed=0)
    expert.add((rng.normal(size=(n, 6)) + 1.0).astype(np.float32), rng.uniform(-1, 1, (n, 2)).astype(np.float32), 0)
    generated = GeneratedBuffer(obs_space, act_space, 1000, seed=0)
    return obs_space, act_space, expert, generated, rng


def test_the_r1_penalty_is_the_mean_squared_input_gradient_and_keeps_d_flatter():
    obs_space, act_space, expert, generated, rng = _separable(2)
    th.manual_seed(0)
    disc = Discriminator(obs_space, act_space, width=16, mlp_hidden=(32,), flat_tokens=2)
    trainer = DiscriminatorTrainer(disc, expert, generated, batch_size=64, grad_penalty=10.0)
    obs = th.as_tensor(rng.normal(size=(5, 6)), dtype=th.float32).requires_grad_()
    act = th.zeros(5, 2, requires_grad=True)
    g_obs, g_act = th.autograd.grad(disc(obs, act).sum(), [obs, act])
    expected = (g_obs.pow(2).sum(1) + g_act.pow(2).sum(1)).mean()
    th.testing.assert_close(trainer._r1_penalty(obs.detach(), act.detach()), expected)
    gaps = {}
    for gamma in (0.0, 10.0):
        th.manual_seed(0)
        disc = Discriminator(obs_space, act_space, width=16, mlp_hidden=(32,), flat_tokens=2)
        trainer = DiscriminatorTrainer(disc, expert, generated, batch_size=64, n_updates=50, grad_penalty=gamma)
        for _ in range(4):
            trainer.generated_buffer.add((rng.normal(size=(200, 6)) - 1.0).astype(np.float32),
                                         rng.uniform(-1, 1, (200, 2)).astype(np.float32))
            stats = trainer.train()
        assert ("disc/grad_penalty" in stats) == bool(gamma)
        with th.no_grad():
            e = disc(th.as_tensor(rng.normal(size=(500, 6)) + 1.0, dtype=th.float32), th.zeros(500, 2))
            g = disc(th.as_tensor(rng.normal(size=(500, 6)) - 1.0, dtype=th.float32), th.zeros(500, 2))
        gaps[gamma] = float(g.mean() - e.mean())  # generated logits are high
    assert 0 < gaps[10.0] < 0.5 * gaps[0.0], gaps  # still told apart, far less confidently
    with pytest.raises(ValueError, match="grad_penalty: expected a number >= 0"):
        DiscriminatorTrainer(disc, expert, generated, grad_penalty=-1.0)


def test_gailsac_takes_the_penalty_on_point_clouds_and_logs_it(cloud_demos):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_gasil import GAILSAC, METHODS

    from .conftest import SMALL_CLOUD, TINY_DISC, TINY_EXTRACTOR, make_env

    venv = DummyVecEnv([lambda: make_env(**SMALL_CLOUD) for _ in range(2)])
    model = GAILSAC("PointCloudPolicy", venv, expert_demos=cloud_demos, seed=0, **METHODS["I"], learning_starts=32,
                    batch_size=16, disc_batch_size=16, buffer_size=2000, expert_buffer_size=2000, disc_kwargs=TINY_DISC,
                    policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[16]), disc_grad_penalty=10.0)
    model.learn(64)
    assert model.adversary.grad_penalty == 10.0 and model.logger.name_to_value["disc/grad_penalty"] > 0


def test_the_rms_scale_divides_d_reward_by_its_running_root_mean_square_and_survives_a_state_dict():
    from sb3_gasil.adversarial.trainer import RMS_MOMENTUM

    obs_space, act_space, expert, generated, rng = _separable(3)
    th.manual_seed(0)
    disc = Discriminator(obs_space, act_space, width=16, mlp_hidden=(32,), flat_tokens=2)
    plain = DiscriminatorTrainer(disc, expert, generated, batch_size=64, reward_form="logit")
    scaled = DiscriminatorTrainer(disc, expert, generated, batch_size=64, reward_form="logit", reward_scale="rms",
                                  env_reward_coef=0.5)
    obs, act = th.as_tensor(rng.normal(size=(32, 6)) * 3, dtype=th.float32), th.zeros(32, 2)
    env_r = th.ones(32)
    assert scaled.reward_rms == 1.0  # nothing relabelled yet: the reward as it is
    th.testing.assert_close(scaled.reward(obs, act, env_r), plain.reward(obs, act) + 0.5)
    raw = [plain.reward(obs[i:i + 8], act[i:i + 8]) for i in range(0, 32, 8)]
    for i in range(0, 32, 8):
        out = scaled.relabel(obs[i:i + 8], act[i:i + 8], env_r[i:i + 8])
    # the bias-corrected exponential average of the batches' mean squared reward
    weights = [RMS_MOMENTUM * (1 - RMS_MOMENTUM) ** (3 - k) for k in range(4)]
    expected = np.sqrt(sum(w * float(r.pow(2).mean()) for w, r in zip(weights, raw)) / sum(weights))
    assert scaled.reward_rms == pytest.approx(expected, rel=1e-5)
    # D's part divided by the scale, the env term added unscaled; the signs and the order are kept
    th.testing.assert_close(out, raw[-1] / expected + 0.5)
    # reward() alone (the diagnostics) leaves the scale where it is
    scaled.reward(obs, act)
    assert scaled.reward_rms == pytest.approx(expected, rel=1e-5)
    again = DiscriminatorTrainer(disc, expert, generated, reward_form="logit", reward_scale="rms")
    again.load_state_dict(scaled.state_dict())
    assert again.reward_rms == scaled.reward_rms
    state = scaled.state_dict()
    del state["reward_sq"]  # a trainer saved before the scale existed
    again.load_state_dict(state)
    assert again.reward_rms == 1.0
    with pytest.raises(ValueError, match="reward_scale: expected one of"):
        DiscriminatorTrainer(disc, expert, generated, reward_scale="std")


def test_gailsac_scales_the_critic_targets_and_logs_the_scale(state_demos):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_gasil import GAILSAC, METHODS

    from .conftest import SMALL_STATE, make_env

    venv = DummyVecEnv([lambda: make_env(**SMALL_STATE)])
    model = GAILSAC("MlpPolicy", venv, expert_demos=state_demos, seed=0, **METHODS["I"], learning_starts=32,
                    batch_size=16, disc_batch_size=16, buffer_size=2000, expert_buffer_size=2000,
                    policy_kwargs=dict(net_arch=[16]), disc_reward_form="logit", disc_reward_scale="rms")
    assert model.replay_buffer.reward_fn == model.adversary.relabel
    model.learn(96)
    rms = model.adversary.reward_rms
    assert rms != 1.0 and model.logger.name_to_value["disc/reward_rms"] > 0
    batch = model.replay_buffer.sample(64)
    raw = model.adversary.discriminator.reward(batch.observations, batch.actions, "logit")
    th.testing.assert_close(batch.rewards, raw / model.adversary.reward_rms)
    with pytest.raises(ValueError, match="disc_reward_scale: expected one of"):
        GAILSAC("MlpPolicy", venv, expert_demos=state_demos, disc_reward_scale="batch")
