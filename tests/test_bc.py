import numpy as np
import pytest
import torch as th

from sb3_gasil.bc import BC
from sb3_gasil.demos import record_expert_demos
from sb3_gasil.evaluation import evaluate_success, model_policy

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
    with pytest.raises(ValueError, match="shared_critic_encoder=True: BC trains the actor alone"):
        BC("PointCloudPolicy", make_env(**SMALL_CLOUD), expert_demos=cloud_demos,
           policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, shared_critic_encoder=True))
