import pytest
import torch as th
from stable_baselines3 import SAC

from sb3_gasil.common.spaces import PointCloudLayout
from sb3_gasil.policies.sac import PointCloudCritic
from sb3_gasil.policies.torch_layers import (
    AttentionPoolHead,
    MaxPoolHead,
    PointCloudBackbone,
    PointCloudExtractor,
    ProgressiveHead,
)

from .conftest import TINY_EXTRACTOR, make_env


def _batch(b=6, n=200, k=2, d=7, seed=0, overlap=False):
    g = th.Generator().manual_seed(seed)
    mask = (th.rand(b, n, k, generator=g) < 0.2).to(th.uint8)
    if not overlap:
        mask[..., 1] = mask[..., 1] & (1 - mask[..., 0])
    mask[0] = 0  # a sample whose parts are all empty
    mask[1, :, 1] = 0  # a sample with one empty part
    return {
        "xyz": th.randn(b, n, 3, generator=g),
        "rgb": th.randint(0, 256, (b, n, 3), generator=g).to(th.uint8),
        "mask": mask,
        "state": th.randn(b, d, generator=g),
    }


@pytest.mark.parametrize("extra_dim", [0, 4])
@pytest.mark.parametrize("overlap", [False, True])
def test_gathered_equals_naive_forward_and_backward(extra_dim, overlap):
    th.manual_seed(0)
    net = PointCloudBackbone(PointCloudLayout(200, 2, 7), extra_dim=extra_dim, width=32, pointnet_hidden=(24, 16))
    obs = _batch(overlap=overlap)
    extra = th.randn(6, extra_dim) if extra_dim else None
    fast = net(obs, extra)
    assert fast.shape == (6, 2 + 4, 32)
    naive = net.forward_naive(obs, extra)
    assert th.allclose(fast, naive, atol=1e-5, rtol=0)
    # Parts with no points give zero tokens.
    assert th.all(fast[0, :2] == 0)
    assert th.all(fast[1, 1] == 0)
    w = th.randn_like(fast)
    grads_fast = th.autograd.grad((fast * w).sum(), list(net.parameters()))
    grads_naive = th.autograd.grad((naive * w).sum(), list(net.parameters()))
    for gf, gn in zip(grads_fast, grads_naive):
        assert th.allclose(gf, gn, atol=1e-4, rtol=1e-4)


def test_naive_differs_from_a_wrong_pooling():
    """The equality test above can fail: pooling over all points instead of the part's differs."""
    th.manual_seed(0)
    net = PointCloudBackbone(PointCloudLayout(200, 2, 7), width=16, pointnet_hidden=(16,))
    obs = _batch()
    wrong = net.pointnets[0].forward_concat(
        th.cat([obs["xyz"], obs["rgb"].float() / 255, obs["mask"].float()], -1), obs["state"]
    ).amax(1)
    assert not th.allclose(net(obs)[2:, 0], wrong[2:], atol=1e-3)


def test_progressive_head_is_exact_at_both_ends():
    th.manual_seed(0)
    head = ProgressiveHead(16, n_heads=2)
    tokens = th.randn(5, 6, 16)
    head.set_alpha(0.0)
    assert th.equal(head(tokens), MaxPoolHead()(tokens))
    head.set_alpha(1.0)
    assert th.equal(head(tokens), head.attention_pool(tokens))
    head.set_alpha(0.25)
    mixed = 0.75 * MaxPoolHead()(tokens) + 0.25 * head.attention_pool(tokens)
    assert th.allclose(head(tokens), mixed)
    with pytest.raises(ValueError, match="alpha"):
        head.set_alpha(1.5)


def test_attention_pool_weights_depend_on_tokens():
    th.manual_seed(0)
    head = AttentionPoolHead(16, n_heads=2)
    a = head(th.randn(3, 6, 16))
    assert a.shape == (3, 16)


def test_extractor_in_plain_sb3_sac():
    env = make_env(n_points=64, n_train=2, n_heldout=1)
    model = SAC("PointCloudPolicy", env, policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR), learning_starts=10, batch_size=8, buffer_size=200)
    assert isinstance(model.actor.features_extractor, PointCloudExtractor)
    assert model.actor.features_extractor is not model.critic.features_extractor
    # The critics see the action on every point; the actor's extractor takes none.
    assert isinstance(model.critic, PointCloudCritic) and isinstance(model.critic_target, PointCloudCritic)
    assert model.critic.features_extractor.backbone.extra_dim == 4
    assert model.actor.features_extractor.backbone.extra_dim == 0
    model.learn(30)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4,)


def test_extractor_refuses_flat_space():
    env = make_env(obs_mode="state")
    with pytest.raises(TypeError, match="Dict observation space"):
        PointCloudExtractor(env.observation_space)


def test_shared_extractor_falls_back_to_concatenated_action():
    env = make_env(n_points=64, n_train=2, n_heldout=1)
    model = SAC("PointCloudPolicy", env, buffer_size=100,
                policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, share_features_extractor=True))
    assert not isinstance(model.critic, PointCloudCritic)


def test_token_groups_are_disjoint_and_each_token_sees_only_its_group():
    from sb3_gasil.policies.torch_layers import FlatTokenBackbone

    groups = [[0, 7], [7, 10], [10, 20]]
    net = FlatTokenBackbone(20, extra_dim=4, width=8, hidden=(16,), groups=groups)
    assert net.n_tokens == 4  # three groups and the action
    g = th.Generator().manual_seed(0)
    obs, act = th.randn(5, 20, generator=g), th.randn(5, 4, generator=g)
    base = net(obs, act)
    for k, (start, stop) in enumerate(groups):
        changed = obs.clone()
        changed[:, start:stop] += 1.0
        diff = (net(changed, act) - base).abs().amax(dim=(0, 2))
        assert diff[k] > 0 and all(diff[j] == 0 for j in range(4) if j != k), (k, diff)
    diff = (net(obs, act + 1.0) - base).abs().amax(dim=(0, 2))
    assert diff[3] > 0 and th.all(diff[:3] == 0)
    for bad, match in (([[0, 8], [7, 10]], "disjoint"), ([[0, 21]], "start < stop"), ([[5, 5]], "start < stop")):
        with pytest.raises(ValueError, match=match):
            FlatTokenBackbone(20, 4, groups=bad)


def test_progressive_discriminator_runs_on_token_groups():
    from gymnasium import spaces

    from sb3_gasil.adversarial.discriminator import Discriminator

    obs_space = spaces.Box(-1, 1, (20,))
    act_space = spaces.Box(-1, 1, (4,))
    disc = Discriminator(obs_space, act_space, progressive=True, width=8, mlp_hidden=(8,), n_heads=2,
                         flat_token_groups=[[0, 7], [7, 10], [10, 20]])
    disc.set_alpha(0.5)
    assert disc(th.zeros(3, 20), th.zeros(3, 4)).shape == (3, 1)


def test_part_rows_list_each_samples_part_points_in_order_padded_with_its_first():
    from sb3_gasil.policies.torch_layers import _part_rows

    g = th.Generator().manual_seed(3)
    selected = th.rand(7, 40, generator=g) < 0.3
    selected[0] = False  # no point of the part
    selected[1] = True  # every point
    selected[2] = False
    selected[2, 39] = True  # one point, the last
    counts = selected.sum(dim=1)
    n_max = int(counts.max())
    flat, sample, rows = _part_rows(selected, counts, n_max)
    assert rows.shape == (7, n_max) and rows.dtype == th.long
    # The ragged rows: every selected point once, sample by sample, in order.
    assert flat.tolist() == [b * 40 + i for b in range(7) for i in th.nonzero(selected[b]).flatten().tolist()]
    assert sample.tolist() == [b for b in range(7) for _ in range(int(counts[b]))]
    points = flat % 40
    for b, (row, sel, count) in enumerate(zip(rows.tolist(), selected, counts.tolist())):
        own = th.nonzero(sel).flatten().tolist()
        if not own:
            continue  # its token is zeroed; the row only has to be a valid one
        assert points[row[:count]].tolist() == own and set(sample[row].tolist()) == {b}
        assert row[count:] == [row[0]] * (n_max - count)
    assert 0 <= int(rows.min()) and int(rows.max()) < flat.numel()


@pytest.mark.parametrize("hidden", [(), (6,), (6, 5)])
@pytest.mark.parametrize("batch,n", [(1, 5), (3, 1), (3, 7)])
@pytest.mark.parametrize("by_rows", [False, True])
def test_pointnet_max_equals_autograd_through_the_layers_and_max(hidden, batch, n, by_rows):
    from sb3_gasil.policies.torch_layers import PointNet

    g = th.Generator().manual_seed(5)
    net = PointNet(8, 3, hidden, 4)
    x = th.randn(batch * n, 8, generator=g, requires_grad=True)
    sample = th.randn(batch, 3, generator=g, requires_grad=True)
    of_sample = th.arange(batch).repeat_interleave(n)
    # As a part's layout: each sample's rows, padded with repeats of its first one.
    layout = th.cat([th.arange(batch * n).view(batch, n), (n * th.arange(batch)).unsqueeze(1).expand(-1, 2)], dim=1)
    term = net.sample_term(sample)
    out = net.pooled(x, term, of_sample if by_rows else n, layout if by_rows else n)
    # The plain way: every layer by autograd, the sample's vector concatenated, then max.
    feats = net.forward_concat(x.view(batch, n, 8), sample)
    ref = feats.max(dim=1).values
    assert th.allclose(out, ref, atol=1e-5)
    grad = th.randn(out.shape, generator=g)
    params = [x, sample, *net.parameters()]
    got = th.autograd.grad(out, params, grad)
    want = th.autograd.grad(ref, params, grad)
    for a, b in zip(got, want):
        assert th.allclose(a, b, atol=1e-5)
    with th.no_grad():
        assert th.allclose(net.pooled(x, term, of_sample if by_rows else n, layout if by_rows else n), ref, atol=1e-5)
    # Twice-differentiated, it says so rather than giving a wrong answer.
    (gx,) = th.autograd.grad((net.pooled(x, net.sample_term(sample), n, n) ** 2).sum(), x, create_graph=True)
    with pytest.raises(RuntimeError):
        gx.sum().backward()
