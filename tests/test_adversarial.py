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
