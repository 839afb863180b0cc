"""The shared critic encoder: who trains it, how often it runs, and that every caller gets fresh features."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

from sb3_gasil import GAILSAC
from sb3_gasil.common.compiled import policy_modules
from sb3_gasil.policies.sac import SharedEncoderActor, SharedEncoderCritic
from sb3_gasil.policies.shared_encoder import SharedEncoder
from sb3_gasil.policies.torch_layers import ProgressiveHead

from .conftest import SMALL_CLOUD, TINY_DISC, TINY_EXTRACTOR, make_env

ENT_COEF = 0.1


def _sac(**policy_kwargs) -> SAC:
    kwargs = dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32], encoder_layout="shared")
    kwargs.update(policy_kwargs)
    return SAC("PointCloudPolicy", make_env(**SMALL_CLOUD), policy_kwargs=kwargs, learning_starts=16, batch_size=8,
               buffer_size=200, ent_coef=ENT_COEF, seed=0, device="cpu")


def _param_ids(optimizer: th.optim.Optimizer) -> set[int]:
    return {id(p) for group in optimizer.param_groups for p in group["params"]}


def _count_calls(module: th.nn.Module) -> list[int]:
    calls = [0]
    module.register_forward_hook(lambda *_: calls.__setitem__(0, calls[0] + 1))
    return calls


def test_the_critic_optimizer_holds_the_encoder_and_the_actor_optimizer_does_not():
    model = _sac()
    encoder = model.policy.shared_encoder
    assert isinstance(model.critic, SharedEncoderCritic) and isinstance(model.actor, SharedEncoderActor)
    assert model.actor.features_extractor.encoder is encoder
    encoder_ids = {id(p) for p in encoder.parameters()}
    assert encoder_ids <= _param_ids(model.critic.optimizer)
    assert not encoder_ids & _param_ids(model.actor.optimizer)
    assert not encoder_ids & {id(p) for p in model.actor.parameters()}
    # The target critic has its own copy, equal at the start; it keeps no memo.
    target = model.critic_target.features_extractor
    assert isinstance(target, SharedEncoder) and target is not encoder and not target.memoise and encoder.memoise
    for a, b in zip(encoder.parameters(), target.parameters()):
        assert a is not b and th.equal(a, b)
    # The action joins after pooling: the actor has none to put on the points.
    assert not model.policy.critic_action_per_point
    assert model.critic.features_extractor.extractor.backbone.extra_dim == 0


def test_share_features_extractor_cannot_be_combined():
    with pytest.raises(ValueError, match="encoder_layout='shared' and share_features_extractor=True"):
        _sac(share_features_extractor=True)
    with pytest.raises(ValueError, match="next_action_from_target_encoder=True needs shared_critic_encoder=True"):
        _sac(shared_critic_encoder=False, next_action_from_target_encoder=True)
    with pytest.raises(ValueError, match="target_q_on_online_encoder=True needs shared_critic_encoder=True"):
        _sac(shared_critic_encoder=False, target_q_on_online_encoder=True)
    with pytest.raises(ValueError, match="next_action_from_target_encoder=True and target_q_on_online_encoder=True"):
        _sac(next_action_from_target_encoder=True, target_q_on_online_encoder=True)


def test_the_old_boolean_options_name_their_layout_with_a_warning():
    from sb3_gasil.policies.sac import ENCODER_LAYOUTS, resolve_encoder_layout

    for name, options in ENCODER_LAYOUTS.items():
        with pytest.warns(DeprecationWarning, match=f"encoder_layout='{name}'"):
            assert resolve_encoder_layout(**options) == name
    with pytest.warns(DeprecationWarning, match="encoder_layout='shared'"):  # an option over a named layout
        assert resolve_encoder_layout("shared-online-next", target_q_on_online_encoder=False) == "shared"
    with pytest.raises(ValueError, match="encoder_layout: expected one of"):
        resolve_encoder_layout("shared-online")
    with pytest.warns(DeprecationWarning):
        model = _sac(encoder_layout="separate", shared_critic_encoder=True, target_q_on_online_encoder=True)
    assert model.policy.encoder_layout == "shared-online-next" and model.policy.target_q_on_online_encoder
    assert model.policy._get_constructor_parameters()["encoder_layout"] == "shared-online-next"


def test_the_target_hands_its_features_of_s_prime_only_for_the_same_tensors_and_parameters():
    model = _sac(encoder_layout="shared-next-target")
    model.learn(24)
    target = model.critic_target.features_extractor
    batch = model.replay_buffer.sample(8)
    model.policy.set_training_mode(True)
    with th.no_grad():
        model.actor.action_log_prob(batch.next_observations)
        assert target._handed is not None
        other = {k: v.clone() for k, v in batch.next_observations.items()}
        # Other tensors (equal values): the target encodes afresh, and the handed features are dropped.
        fresh = target.critic_features(other)
        assert target._handed is None
        model.actor.action_log_prob(batch.next_observations)
        handed = target._handed.features
        assert target.critic_features(batch.next_observations) is handed
        th.testing.assert_close(fresh, handed)
        # Parameters moved since: not handed.
        model.actor.action_log_prob(batch.next_observations)
        next(target.parameters()).add_(1.0)
        assert target.critic_features(batch.next_observations) is not handed


def test_the_target_q_reads_the_online_encoders_features_of_s_prime(tmp_path):
    model = _sac(encoder_layout="shared-online-next")
    model.learn(24)
    online, target = model.policy.shared_encoder, model.critic_target.features_extractor
    assert target.delegates and not online.delegates and not online.next_action_from_target
    batch = model.replay_buffer.sample(8)
    online_calls = _count_calls(online.extractor)
    model.policy.set_training_mode(True)
    with th.no_grad():
        model.actor.action_log_prob(batch.next_observations)
        # The target critic's call reuses the features the actor's a' came from: no pass of its own.
        kept = next(iter(online._entries.values())).features
        got = target.critic_features(batch.next_observations)
        assert got.data_ptr() == kept.data_ptr() and online_calls[0] == 1
    # Other tensors, or a call with gradients on: fresh online features, never a graph.
    other = {k: v.clone() for k, v in batch.next_observations.items()}
    fresh = target.critic_features(other)
    assert online_calls[0] == 2 and not fresh.requires_grad
    with th.no_grad():
        th.testing.assert_close(fresh, online.extractor(preprocess_obs(other, model.observation_space)))
    # The online parameters moved: the kept features are stale and are not handed on.
    with th.no_grad():
        next(online.parameters()).add_(0.5)
    # (the third pass was the check's own reference)
    assert target.critic_features(batch.next_observations).data_ptr() != kept.data_ptr() and online_calls[0] == 4
    # A loaded model keeps the delegation.
    model.save(tmp_path / "model.zip")
    loaded = SAC.load(tmp_path / "model.zip", env=make_env(**SMALL_CLOUD), device="cpu")
    assert loaded.policy.target_q_on_online_encoder
    assert loaded.critic_target.features_extractor.__dict__["_online"] is loaded.policy.shared_encoder
    loaded.learn(8)


def _actor_head(actor, features):
    latent = actor.latent_pi(features)
    log_std = th.clamp(actor.log_std(latent), -20, 2)
    return actor.action_dist.log_prob_from_params(actor.mu(latent), log_std)


def _q_values(critic, features, actions):
    return [q(th.cat([features, actions], dim=1)) for q in critic.q_networks]


#: where the features of s' come from, for a' and for the target Q': the policy's options for each
NEXT_LAYOUTS = {"online-target": dict(),
                "target-target": dict(encoder_layout="shared-next-target"),
                "online-online": dict(encoder_layout="shared-online-next")}


def _reference_update(model: SAC, batch, layout: str = "online-target") -> None:
    """The DrQ update written out: s encoded once for the critic (actor and actor loss on it detached),
    s' by the online encoder for a' and by the target's encoder for Q' (``layout`` names the encoder of
    each: ``"target-target"`` both by the target's, ``"online-online"`` both by the online one, DrQ-v2's)."""
    policy = model.policy
    online, target = policy.critic.features_extractor.extractor, policy.critic_target.features_extractor.extractor

    def prep(obs):
        return preprocess_obs(obs, policy.observation_space)

    features = online(prep(batch.observations))
    actions_pi, log_prob = _actor_head(policy.actor, features.detach())
    with th.no_grad():
        for_action, for_q = ({"online": online, "target": target}[name] for name in layout.split("-"))
        next_actions, next_log_prob = _actor_head(policy.actor, for_action(prep(batch.next_observations)))
        next_q = th.cat(_q_values(policy.critic_target, for_q(prep(batch.next_observations)), next_actions), dim=1)
        next_q = next_q.min(dim=1, keepdim=True).values - ENT_COEF * next_log_prob.reshape(-1, 1)
        target_q = batch.rewards + (1 - batch.dones) * model.gamma * next_q
    critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in _q_values(policy.critic, features, batch.actions))
    policy.critic.optimizer.zero_grad()
    critic_loss.backward()
    policy.critic.optimizer.step()
    q_pi = th.cat(_q_values(policy.critic, features.detach(), actions_pi), dim=1).min(dim=1, keepdim=True).values
    actor_loss = (ENT_COEF * log_prob.reshape(-1, 1) - q_pi).mean()
    policy.actor.optimizer.zero_grad()
    actor_loss.backward()
    policy.actor.optimizer.step()
    polyak_update(policy.critic.parameters(), policy.critic_target.parameters(), model.tau)


@pytest.mark.parametrize("layout", list(NEXT_LAYOUTS))
def test_an_sb3_update_is_the_drq_update_with_each_batch_encoded_once(layout):
    model = _sac(**NEXT_LAYOUTS[layout])
    model.learn(24)
    batch = model.replay_buffer.sample(8)
    model.replay_buffer.sample = lambda *args, **kwargs: batch  # type: ignore[method-assign]
    reference = copy.deepcopy(model)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    reference.policy.set_training_mode(True)
    online_calls = _count_calls(model.policy.shared_encoder.extractor)
    target_calls = _count_calls(model.critic_target.features_extractor.extractor)
    th.manual_seed(7)
    model.train(gradient_steps=1, batch_size=8)
    th.manual_seed(7)
    _reference_update(reference, batch, layout)
    # One update: s and s' through the online encoder once each, s' through the target's once; with the
    # next action from the target's features, s' only through the target's, once for a' and Q'; with the
    # target Q on the online features, s' only through the online encoder, once for a' and Q'.
    assert (online_calls[0], target_calls[0]) == {"online-target": (2, 1), "target-target": (1, 1),
                                                  "online-online": (2, 0)}[layout]
    assert model.policy.shared_encoder.n_entries == 0  # the actor's step ended the update
    assert model.critic_target.features_extractor._handed is None
    got, expected = model.policy.state_dict(), reference.policy.state_dict()
    assert sorted(got) == sorted(expected)
    for key, value in expected.items():
        th.testing.assert_close(got[key], value, rtol=0, atol=1e-7, msg=key)
    # The encoder moved (the critic loss trained it) and its target copy is the Polyak average.
    for key in before:
        if key.startswith("critic.features_extractor."):
            target_key = key.replace("critic.", "critic_target.", 1)
            th.testing.assert_close(got[target_key], (1 - model.tau) * before[target_key] + model.tau * got[key])
    assert any(not th.equal(got[k], v) for k, v in before.items() if k.startswith("critic.features_extractor."))


def _mean_action(model: SAC, obs) -> th.Tensor:
    """The actor's deterministic action computed without the memo."""
    with th.no_grad():
        features = model.policy.shared_encoder.extractor(preprocess_obs(obs, model.observation_space))
        return th.tanh(model.actor.mu(model.actor.latent_pi(features)))


def test_callers_outside_an_update_get_fresh_features():
    model = _sac()
    model.learn(24)
    encoder = model.policy.shared_encoder
    obs = {k: th.as_tensor(v) for k, v in model.replay_buffer.sample(4).observations.items()}
    model.policy.set_training_mode(False)
    model.actor(obs)
    assert encoder.n_entries == 0  # rollouts and evaluations keep nothing
    model.policy.set_training_mode(True)
    first = model.actor(obs, deterministic=True)
    assert encoder.n_entries == 1
    again = model.actor(obs, deterministic=True)
    assert th.equal(first, again)
    # Parameters changed outside an optimizer step (a load, say): the same tensors are encoded again.
    with th.no_grad():
        for p in encoder.parameters():
            p.add_(0.05)
    moved = model.actor(obs, deterministic=True)
    assert not th.allclose(first, moved)
    th.testing.assert_close(moved, _mean_action(model, obs))
    # The observations changed in place: encoded again too.
    obs["state"].add_(1.0)
    th.testing.assert_close(model.actor(obs, deterministic=True), _mean_action(model, obs))
    # The critic on a batch the actor encoded: with the graph, so the critic loss reaches the encoder.
    other = {k: v.clone() for k, v in obs.items()}
    model.actor(other)
    q = model.critic(other, th.zeros(4, 4))[0].sum()
    q.backward()
    assert all(p.grad is not None for p in encoder.extractor.backbone.pointnets[-1].parameters())


def test_a_forgotten_entry_frees_its_graph_without_the_cycle_collector():
    """An entry whose graph no backward ran through (the actor on a BC term's expert batch) goes, with its
    saved activations, when the update ends: reference counting alone frees it (no cycle through the hook)."""
    import gc
    import weakref

    model = _sac()
    model.learn(24)
    encoder = model.policy.shared_encoder
    obs = {k: th.as_tensor(v) for k, v in model.replay_buffer.sample(4).observations.items()}
    model.policy.set_training_mode(True)
    gc.collect()
    gc.disable()
    try:
        model.actor(obs, deterministic=True)
        (entry,) = encoder._entries.values()
        assert entry.has_graph
        features, kept = weakref.ref(entry.features), weakref.ref(entry)
        del entry
        encoder.after_actor_step()
        assert encoder.n_entries == 0
        assert kept() is None and features() is None, "the entry and its features are freed at once"
        # The hook still marks a live entry whose graph a backward used.
        other = {k: v.clone() for k, v in obs.items()}
        model.actor(other)
        model.critic(other, th.zeros(4, 4))[0].sum().backward()
        assert next(iter(encoder._entries.values())).graph_used
    finally:
        gc.enable()


def test_save_and_load_keep_the_sharing_and_the_predictions(tmp_path):
    model = _sac(encoder_layout="shared-next-target")
    model.learn(24)
    model.save(tmp_path / "model.zip")
    loaded = SAC.load(tmp_path / "model.zip", env=make_env(**SMALL_CLOUD), device="cpu")
    assert loaded.policy.shared_critic_encoder and loaded.policy.shared_encoder.memoise
    assert loaded.policy.next_action_from_target_encoder and loaded.policy.shared_encoder.next_action_from_target
    assert loaded.policy.shared_encoder.__dict__["_target"] is loaded.critic_target.features_extractor
    assert loaded.actor.features_extractor.encoder is loaded.critic.features_extractor
    assert not {id(p) for p in loaded.policy.shared_encoder.parameters()} & _param_ids(loaded.actor.optimizer)
    for key, value in model.policy.state_dict().items():
        assert th.equal(loaded.policy.state_dict()[key], value), key
    obs, _ = make_env(**SMALL_CLOUD).reset(seed=3)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    # The optimizer states came back too (Adam's moments of the encoder's first weight).
    w = model.policy.shared_encoder.extractor.backbone.pointnets[0].point_in.weight
    lw = loaded.policy.shared_encoder.extractor.backbone.pointnets[0].point_in.weight
    assert th.equal(model.critic.optimizer.state[w]["exp_avg"], loaded.critic.optimizer.state[lw]["exp_avg"])
    loaded.learn(8)


def test_gailsac_grows_the_shared_encoder_and_compiles_its_networks(cloud_demos):
    model = GAILSAC("PointCloudPolicy", make_env(**SMALL_CLOUD), expert_demos=cloud_demos, learning_starts=16,
                    batch_size=8, disc_batch_size=8, buffer_size=300, expert_buffer_size=300, gradient_steps=1,
                    progressive_discriminator=True, grow_generator=True, disc_kwargs=TINY_DISC, seed=0, device="cpu",
                    progressive_schedule=dict(unit="env_steps", stable_steps=8, growth_steps=16),
                    policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32], shared_critic_encoder=True))
    model.learn(40)
    heads = [m for m in model.policy.modules() if isinstance(m, ProgressiveHead)]
    assert len(heads) == 2  # the online encoder's and the target's: the actor has none of its own
    assert model.adversary.alpha > 0 and all(float(h.alpha) == model.adversary.alpha for h in heads)
    modules = policy_modules(model.policy)
    assert model.policy.shared_encoder.extractor in modules and model.critic.q_networks[0] in modules
    assert not any(isinstance(m, SharedEncoder) for m in modules)  # the memo stays out of compiled code
