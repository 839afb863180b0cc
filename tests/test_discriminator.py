import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from torch.nn import functional as F

from sb3_gasil.adversarial.discriminator import Discriminator

from .conftest import SMALL_STATE, TINY_DISC, make_env


def test_label_convention_and_stable_reward():
    assert Discriminator.logits_generated_is_high
    box = spaces.Box(-1, 1, (3,), np.float32)
    d = Discriminator(box, spaces.Box(-1, 1, (2,), np.float32), mlp_hidden=(8,))
    logits = th.tensor([[-200.0], [0.0], [200.0]])
    with th.no_grad():
        d.mlp[-1].weight.zero_()
    for value in logits:
        with th.no_grad():
            d.mlp[-1].bias.copy_(value)
        r = d.reward(th.zeros(1, 3), th.zeros(1, 2))
        assert th.isfinite(r).all()
        expected = -th.log(th.sigmoid(value.double())).float() if value > -50 else -value
        assert th.allclose(r.squeeze(), expected.squeeze(), atol=1e-4)


def test_loss_falls_on_separable_data_and_reward_prefers_expert():
    th.manual_seed(0)
    obs_space = spaces.Box(-5, 5, (4,), np.float32)
    act_space = spaces.Box(-1, 1, (2,), np.float32)
    d = Discriminator(obs_space, act_space, mlp_hidden=(32, 32))
    opt = th.optim.Adam(d.parameters(), lr=1e-2)
    expert_obs, gen_obs = th.randn(256, 4) + 2.0, th.randn(256, 4) - 2.0
    acts = th.zeros(256, 2)
    first = None
    for _ in range(100):
        loss = Discriminator.loss(d(expert_obs, acts), d(gen_obs, acts))
        first = loss.item() if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.1 * first
    assert d.reward(expert_obs, acts).mean() > d.reward(gen_obs, acts).mean() + 1.0


def test_loss_is_bce_with_expert_zero_generated_one():
    le, lg = th.tensor([[0.3], [-1.0]]), th.tensor([[2.0], [0.1]])
    expected = 0.5 * (F.binary_cross_entropy(th.sigmoid(le), th.zeros_like(le)) + F.binary_cross_entropy(th.sigmoid(lg), th.ones_like(lg)))
    assert th.allclose(Discriminator.loss(le, lg), expected, atol=1e-6)


def test_pointcloud_discriminator_uses_action_per_point():
    env = make_env(n_points=64)
    d = Discriminator(env.observation_space, env.action_space, progressive=True, **TINY_DISC)
    assert d.backbone is not None and d.backbone.extra_dim == 4
    obs, _ = env.reset(seed=0)
    batch = {k: th.as_tensor(np.stack([v, v])) for k, v in obs.items()}
    acts = th.tensor([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]])
    out = d(batch, acts)
    assert out.shape == (2, 1) and out[0] != out[1]
    assert d.alpha == 0.0
    d.set_alpha(0.5)
    assert d.alpha == 0.5


def test_progressive_needs_pointclouds_or_flat_tokens():
    env = make_env(obs_mode="state")
    with pytest.raises(ValueError, match="flat_tokens > 0"):
        Discriminator(env.observation_space, env.action_space, progressive=True)
    d = Discriminator(env.observation_space, env.action_space, progressive=True, flat_tokens=3, width=16, mlp_hidden=(16,))
    obs = th.randn(5, env.observation_space.shape[0])
    d.set_alpha(0.0)
    max_only = d.mlp(d.backbone(obs, th.zeros(5, 4)).amax(1))
    assert th.allclose(d(obs, th.zeros(5, 4)), max_only)
    d.set_alpha(1.0)
    assert not th.allclose(d(obs, th.zeros(5, 4)), max_only)


@pytest.mark.parametrize("kind", ["pointcloud", "flat", "flat_tokens"])
def test_action_dims_are_all_that_d_sees_of_the_action(kind):
    """D with action_dims=[0, 2] is blind to dimensions 1 and 3 and sees 0; [] is a state-only D."""
    th.manual_seed(0)
    if kind == "pointcloud":
        env = make_env(n_points=64)
        obs, _ = env.reset(seed=0)
        batch = {k: th.as_tensor(np.stack([v, v])) for k, v in obs.items()}
        obs_space, act_space, kw = env.observation_space, env.action_space, dict(TINY_DISC)
    else:
        obs_space, act_space = spaces.Box(-5, 5, (3,), np.float32), spaces.Box(-1, 1, (4,), np.float32)
        batch = th.randn(1, 3).repeat(2, 1)
        kw = dict(mlp_hidden=(8,), **({"flat_tokens": 2, "width": 8} if kind == "flat_tokens" else {}))
    d = Discriminator(obs_space, act_space, action_dims=[0, 2], **kw)
    with th.no_grad():
        other = d(batch, th.tensor([[0.5, 1.0, 0.5, -1.0], [0.5, -1.0, 0.5, 1.0]]))
        seen = d(batch, th.tensor([[0.5, 0.0, 0.5, 0.0], [-0.5, 0.0, 0.5, 0.0]]))
    assert th.allclose(other[0], other[1], rtol=0, atol=1e-6), "dimensions 1 and 3 are not seen"
    assert abs(float(seen[0] - seen[1])) > 1e-4, "dimension 0 is"
    blind = Discriminator(obs_space, act_space, action_dims=[], **kw)
    with th.no_grad():
        out = blind(batch, th.tensor([[1.0, 1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, -1.0]]))
    assert th.allclose(out[0], out[1], rtol=0, atol=1e-6), "a state-only D"
    assert "_action_index" not in d.state_dict(), "the settings rebuild the index: state_dicts stay as they were"


def test_bad_action_dims_are_refused_by_name():
    obs_space, act_space = spaces.Box(-5, 5, (3,), np.float32), spaces.Box(-1, 1, (4,), np.float32)
    for bad, error, match in (([4], ValueError, r"action_dims: \[4\] not dimensions of the 4-D action"),
                              ([1, 1], ValueError, "names a dimension twice"), ("03", TypeError, "action_dims"),
                              ([0.5], ValueError, r"action_dims: \[0.5\]")):
        with pytest.raises(error, match=match):
            Discriminator(obs_space, act_space, action_dims=bad)


def test_a_gailsac_model_with_action_dims_trains_saves_and_loads(tmp_path, state_demos):
    from sb3_gasil import GAILSAC, METHODS

    model = GAILSAC("MlpPolicy", make_env(**SMALL_STATE), expert_demos=state_demos, seed=0, learning_starts=40,
                    batch_size=16, disc_batch_size=16, buffer_size=500, disc_train_freq=4, **METHODS["I"],
                    disc_kwargs=dict(mlp_hidden=[8], action_dims=[0, 1, 2]))
    model.learn(80)
    assert model.adversary.discriminator.action_dims == (0, 1, 2)
    model.save(tmp_path / "m.zip")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=make_env(**SMALL_STATE), expert_demos=state_demos)
    assert loaded.adversary.discriminator.action_dims == (0, 1, 2)
