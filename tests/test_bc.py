import numpy as np
import pytest
import torch as th

from sb3_gasil.algorithms.bc import BC
from sb3_gasil.data.demos import record_expert_demos
from sb3_gasil.experiments.evaluation import evaluate_success, model_policy

from .conftest import SMALL_CLOUD, SMALL_STATE, TINY_EXTRACTOR, make_env


def test_bc_lowers_its_loss_and_clones_the_expert_to_success(tmp_path):
    th.manual_seed(0)
    env = make_env(**SMALL_STATE)
    demos = record_expert_demos(env, 10, seed=0)
    model = BC("MlpPolicy", env, expert_demos=demos, seed=0, policy_kwargs=dict(net_arch=[256, 256]))
    obs, actions = model._sample()
    with th.no_grad():
        before = model.loss(obs, actions)[1].item()
    model.learn(3000)
    with th.no_grad():
        after = model.loss(obs, actions)[1].item()
    assert after < 0.25 * before
    rates = evaluate_success(model_policy(model), env, [0, 1, 3], 2, seed=0)
    assert max(rates.values()) == 1.0, rates
    # save / load keep the policy and leave the demos out of the zip
    model.save(tmp_path / "bc.zip")
    loaded = BC.load(tmp_path / "bc.zip", env=env)
    o, _ = env.reset(seed=3)
    np.testing.assert_allclose(loaded.predict(o, deterministic=True)[0], model.predict(o, deterministic=True)[0])
    with pytest.raises(ValueError, match="no expert demonstrations"):
        loaded.learn(1)


def test_bc_fits_the_pointcloud_policy(cloud_demos):
    env = make_env(**SMALL_CLOUD)
    model = BC("PointCloudPolicy", env, expert_demos=cloud_demos, seed=0, batch_size=32,
               policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32]))
    obs, actions = model._sample()
    before = model.loss(obs, actions)[1].item()
    model.learn(150)
    assert model.loss(obs, actions)[1].item() < before
    assert env.action_space.contains(model.predict(env.reset(seed=0)[0])[0])


def test_bc_refuses_the_shared_critic_encoder(cloud_demos):
    # BC has no critic loss to train that encoder: the actor alone would fit a head on random features.
    with pytest.raises(ValueError, match="encoder_layout='shared': BC trains the actor alone"):
        BC("PointCloudPolicy", make_env(**SMALL_CLOUD), expert_demos=cloud_demos,
           policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, encoder_layout="shared"))


def test_bc_follows_a_learning_rate_schedule_and_a_constant_rate_trains_as_before(tmp_path):
    env = make_env(**SMALL_STATE)
    demos = record_expert_demos(env, 2, seed=0)
    from stable_baselines3.common.callbacks import BaseCallback

    class Rates(BaseCallback):
        rates: list[float] = []

        def _on_step(self) -> bool:  # after each update: the rate it ran at
            self.rates.append(self.model.policy.actor.optimizer.param_groups[0]["lr"])
            return True

    model = BC("MlpPolicy", env, expert_demos=demos, seed=0, learning_rate=lambda progress: 1e-3 * progress)
    model.learn(10, callback=Rates())
    # Update k (0-based) of 10 runs at the progress remaining before it, 1 - k / 10.
    assert Rates.rates == pytest.approx([1e-3 * (1 - k / 10) for k in range(10)])
    # A number is a constant rate: the same updates as a constant schedule of it.
    a = BC("MlpPolicy", env, expert_demos=demos, seed=0, learning_rate=3e-4).learn(20)
    b = BC("MlpPolicy", env, expert_demos=demos, seed=0, learning_rate=lambda _: 3e-4).learn(20)
    for (name, x), y in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert th.equal(x, y), name
    # A scheduled model saves and loads with its schedule.
    model.save(tmp_path / "bc.zip")
    assert BC.load(tmp_path / "bc.zip", env=env).lr_schedule(0.5) == pytest.approx(5e-4)
