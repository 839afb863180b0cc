import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC, METHODS
from sb3_gasil.adversarial.bc_term import (
    LOG_LIKELIHOOD_ACTION_BOUND,
    BCTermEncoderWarning,
    BCTermSettings,
    bc_loss,
    check_bc_args,
    fold_flat_bc_args,
)
from sb3_gasil.algorithms.gail_tqc import GAILTQC
from sb3_gasil.data.demos import scale_demo_actions

from .conftest import SMALL_CLOUD, SMALL_STATE, TINY_DISC, TINY_EXTRACTOR, make_env

FAST = dict(learning_starts=50, batch_size=32, disc_batch_size=32, buffer_size=2000, expert_buffer_size=2000)


def _venv(kwargs=SMALL_STATE, n=2):
    venv = DummyVecEnv([lambda: make_env(**kwargs) for _ in range(n)])
    venv.seed(0)
    return venv


def _demo_batch(model, demos, n=256):
    """Every demo pair (up to n) as tensors, actions in the policy's scale."""
    scaled = scale_demo_actions(demos, model.action_space)
    obs = np.concatenate([t.obs[:-1] for t in scaled.trajectories])[:n]
    act = np.concatenate([t.actions for t in scaled.trajectories])[:n]
    return th.as_tensor(obs), th.as_tensor(act)


def _bc_only(model, steps):
    """Train the actor on the BC term alone: a zero actor loss, then the actor's step (the hook adds the term)."""
    for _ in range(steps):
        model.actor.optimizer.zero_grad()
        model.critic(th.zeros((1, *model.observation_space.shape)), th.zeros((1, *model.action_space.shape)))
        model.actor.optimizer.step()


@pytest.mark.parametrize("loss", ["mse", "log_likelihood"])
def test_bc_term_fits_toy_demos(state_demos, loss):
    model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, bc_term=dict(coef=1.0, loss=loss),
                    learning_rate=1e-3, **METHODS["I"], **FAST)
    obs, act = _demo_batch(model, state_demos)
    with th.no_grad():
        before = float(bc_loss(model.actor, obs, act, loss))
    _bc_only(model, 150)
    with th.no_grad():
        after = float(bc_loss(model.actor, obs, act, loss))
    assert after < before - (0.02 if loss == "mse" else 1.0), (before, after)
    from stable_baselines3.common.logger import configure

    logger = configure(None, [])
    model.bc_hook.record(logger)
    assert logger.name_to_value["train/bc_weight"] == 1.0 and np.isfinite(logger.name_to_value["train/bc_loss"])


def test_term_is_in_the_actor_step_and_logged(state_demos):
    """The step with the term equals one Adam step on actor loss + coef * BC (here a zero actor loss)."""
    kw = dict(expert_demos=state_demos, seed=0, **METHODS["I"], **FAST)
    model = GAILSAC("MlpPolicy", _venv(), bc_term=dict(coef=3.0, batch_size=16), **kw)
    reference = GAILSAC("MlpPolicy", _venv(), bc_term=dict(batch_size=16), **kw)
    reference.policy.load_state_dict(model.policy.state_dict())
    rng_state = model.adversary.expert_buffer.rng.bit_generator.state
    model.actor.optimizer.zero_grad()
    model.actor.optimizer.step()
    # The same pairs, drawn by hand, through a plain optimiser step on 3 * BC.
    reference.adversary.expert_buffer.rng.bit_generator.state = rng_state
    scaled = reference._scaled_demos()
    from sb3_gasil.buffers.expert import ExpertBuffer

    store = ExpertBuffer(reference.observation_space, reference.action_space, scaled.n_transitions, scaled)
    store.rng = reference.adversary.expert_buffer.rng
    batch = store.sample(16)
    reference.actor.optimizer.zero_grad()
    (3.0 * bc_loss(reference.actor, batch.observations, batch.actions)).backward()
    reference.actor.optimizer.step()
    for a, b in zip(model.actor.parameters(), reference.actor.parameters()):
        th.testing.assert_close(a, b)
    # The critic's parameters are not touched by the term.
    assert all(p.grad is None or float(p.grad.abs().sum()) == 0 for p in model.critic.parameters())


def test_learn_logs_and_saves_loads_resumes(state_demos, tmp_path):
    model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, **METHODS["I"], **FAST,
                    bc_term=dict(coef=10.0, coef_final=1.0, weighting="q_scaled"))
    model.learn(80)
    values = model.logger.name_to_value
    assert values["train/bc_loss"] > 0 and np.isfinite(values["train/bc_weight"])
    assert model.bc_hook.base_weight() < 10.0  # annealed towards 1 as training went on
    model.save(tmp_path / "m.zip")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=_venv(), expert_demos=state_demos)
    assert (loaded.bc_term.coef, loaded.bc_term.coef_final, loaded.bc_term.weighting) == (10.0, 1.0, "q_scaled")
    assert loaded.bc_hook is not None
    before = [p.clone() for p in loaded.actor.parameters()]
    loaded.learn(20, reset_num_timesteps=False)
    assert "train/bc_loss" in loaded.logger.name_to_value
    assert any(not th.equal(a, b) for a, b in zip(before, loaded.actor.parameters()))


def test_resume_from_checkpoint_is_exact(state_demos, tmp_path):
    """A run stopped at a checkpoint and resumed (without passing the demos again) equals one that never stopped."""
    from sb3_gasil.experiments.checkpoints import BC_DEMO_STORE, CheckpointCallback, load_checkpoint

    def model():
        return GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, device="cpu", **METHODS["III"], **FAST,
                       bc_term=dict(coef=5.0))

    straight = model()
    ckpts = CheckpointCallback(60, tmp_path / "ckpt", keep=None)
    straight.learn(120, callback=ckpts)
    assert (ckpts.saved[0] / BC_DEMO_STORE).is_file()
    resumed = load_checkpoint(ckpts.saved[0], device="cpu")
    assert resumed.num_timesteps == 60 and len(resumed.bc_demo_store) == len(straight.bc_demo_store)
    resumed.learn(120 - resumed.num_timesteps, reset_num_timesteps=False)
    assert resumed._n_updates == straight._n_updates > 0
    for (name, a), b in zip(straight.policy.state_dict().items(), resumed.policy.state_dict().values()):
        th.testing.assert_close(a, b, rtol=0, atol=0, msg=name)


def test_expert_buffer_source_and_pointcloud_and_tqc(cloud_demos, state_demos):
    cloud = GAILSAC("PointCloudPolicy", _venv(SMALL_CLOUD), expert_demos=cloud_demos, seed=0, **METHODS["V"], **FAST,
                    policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32]), disc_kwargs=TINY_DISC,
                    progressive_schedule=dict(stable_steps=5, growth_steps=10), bc_term=dict(coef=1.0, source="expert_buffer"))
    cloud.learn(60)
    assert cloud.logger.name_to_value["train/bc_loss"] > 0
    tqc = GAILTQC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, **FAST, bc_term=dict(coef=1.0, loss="log_likelihood"))
    tqc.learn(60)
    assert np.isfinite(tqc.logger.name_to_value["train/bc_loss"])


def test_a_term_on_the_critics_shared_encoder_is_warned_about(cloud_demos):
    kwargs = dict(expert_demos=cloud_demos, seed=0, **METHODS["I"], **FAST, disc_kwargs=TINY_DISC)
    with pytest.warns(BCTermEncoderWarning, match="fits only the actor's head.*encoder_layout='separate'"):
        GAILSAC("PointCloudPolicy", _venv(SMALL_CLOUD), bc_term=dict(coef=1.0), **kwargs,
                policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32], encoder_layout="shared"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", BCTermEncoderWarning)  # neither without the term nor on separate encoders
        GAILSAC("PointCloudPolicy", _venv(SMALL_CLOUD), **kwargs,
                policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32], encoder_layout="shared"))
        GAILSAC("PointCloudPolicy", _venv(SMALL_CLOUD), bc_term=dict(coef=1.0), **kwargs,
                policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32]))


SHARED = dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32], encoder_layout="shared")


def _shared_cloud_model(cloud_demos, bc_term=None, **kwargs):
    return GAILSAC("PointCloudPolicy", _venv(SMALL_CLOUD), expert_demos=cloud_demos, seed=0, **METHODS["I"], **FAST,
                   disc_kwargs=TINY_DISC, policy_kwargs=SHARED, bc_term={"batch_size": 16, **(bc_term or {})}, **kwargs)


def test_the_encoder_term_is_in_the_critics_step_on_the_encoder_alone(cloud_demos):
    """With bc_encoder_coef the critic's step equals one Adam step on critic loss + coef * BC, the BC gradient
    taken through the shared encoder and kept on its parameters only (here a zero critic loss)."""
    model = _shared_cloud_model(cloud_demos, bc_term=dict(coef=1.0, encoder_coef=3.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BCTermEncoderWarning)
        reference, untouched = (_shared_cloud_model(cloud_demos, bc_term=dict(coef=1.0)) for _ in range(2))
    reference.policy.load_state_dict(model.policy.state_dict())
    rng_state = model.adversary.expert_buffer.rng.bit_generator.state
    encoder, ref_encoder = model.policy.shared_encoder, reference.policy.shared_encoder
    q_before = [p.clone() for p in model.critic.qf0.parameters()]
    model.critic.optimizer.zero_grad()
    model.critic.optimizer.step()
    assert all(p.grad is None for p in model.actor.parameters())  # the actor's head is not touched here
    assert all(th.equal(a, b) for a, b in zip(q_before, model.critic.qf0.parameters()))
    reference.adversary.expert_buffer.rng.bit_generator.state = rng_state
    batch = reference._bc_sampler()(16)
    reference.critic.optimizer.zero_grad()
    with ref_encoder.actor_gradients():
        (3.0 * bc_loss(reference.actor, batch.observations, batch.actions)).backward()
    reference.actor.optimizer.zero_grad()  # the head's gradient is not the critic's to step
    reference.critic.optimizer.step()
    for a, b in zip(encoder.parameters(), ref_encoder.parameters()):
        th.testing.assert_close(a, b)
    assert any(not th.equal(a, b) for a, b in zip(encoder.parameters(), untouched.policy.shared_encoder.parameters()))
    assert encoder.n_entries == 0  # the term's pass is kept nowhere


def test_the_encoder_term_fits_the_demos_better_than_the_head_alone(cloud_demos):
    """The term through the shared encoder fits the demos better than on the actor's head over a frozen one."""
    losses, batch = {}, None
    for encoder_coef in (0.0, 1.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BCTermEncoderWarning)
            model = _shared_cloud_model(cloud_demos, bc_term=dict(coef=1.0, encoder_coef=encoder_coef), learning_rate=1e-3)
        batch = batch or model._bc_sampler()(64)
        obs, act = batch.observations, batch.actions
        for _ in range(60):
            model.critic.optimizer.zero_grad()
            model.critic.optimizer.step()
            model.actor.optimizer.zero_grad()
            model.critic(obs, th.zeros((len(act), *model.action_space.shape)))
            model.actor.optimizer.step()
        with th.no_grad():
            losses[encoder_coef] = float(bc_loss(model.actor, obs, act))
    assert losses[1.0] < 0.8 * losses[0.0], losses


def test_the_encoder_term_saves_loads_and_logs(cloud_demos, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", BCTermEncoderWarning)  # the term reaches the encoder: no warning
        model = _shared_cloud_model(cloud_demos, bc_term=dict(coef=1.0, encoder_coef=2.0))
    model.learn(64)
    values = model.logger.name_to_value
    assert values["train/bc_encoder_loss"] > 0 and values["train/bc_loss"] > 0
    model.save(tmp_path / "m.zip")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=_venv(SMALL_CLOUD), expert_demos=cloud_demos)
    assert loaded.bc_term.encoder_coef == 2.0 and loaded.bc_hook.encoder_coef == 2.0
    before = [p.clone() for p in loaded.policy.shared_encoder.parameters()]
    loaded.learn(8, reset_num_timesteps=False)
    assert "train/bc_encoder_loss" in loaded.logger.name_to_value
    assert any(not th.equal(a, b) for a, b in zip(before, loaded.policy.shared_encoder.parameters()))


def test_the_encoder_term_needs_a_term_and_a_shared_encoder(cloud_demos, state_demos):
    with pytest.raises(ValueError, match=r"bc_term.encoder_coef=1.0 needs a behaviour-cloning term"):
        _shared_cloud_model(cloud_demos, bc_term=dict(encoder_coef=1.0))
    with pytest.raises(ValueError, match="bc_term.encoder_coef > 0 trains the critic's shared encoder.*has none"):
        GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, **FAST, bc_term=dict(coef=1.0, encoder_coef=1.0))
    with pytest.raises(ValueError, match="bc_term.encoder_coef: expected a finite number >= 0, got -1.0"):
        _shared_cloud_model(cloud_demos, bc_term=dict(coef=1.0, encoder_coef=-1.0))


def test_off_by_default_and_bad_settings_refused(state_demos):
    model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, **FAST)
    assert model.bc_hook is None and not model.actor.optimizer._optimizer_step_pre_hooks
    for bad in (dict(coef=-1.0), dict(coef=float("nan")), dict(loss="l1"), dict(weighting="abs"),
                dict(source="replay"), dict(batch_size=0), dict(coef_final=-2.0)):
        with pytest.raises(ValueError, match=f"bc_term.{next(iter(bad))}"):
            GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, bc_term=bad)
    with pytest.raises(ValueError, match=r"bc_term.cof: unknown setting \(unknown: \['cof'\]\); the term's settings are"):
        GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, bc_term={"cof": 1.0})
    with pytest.raises(TypeError, match="bc_term"):
        GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, bc_term=300)
    with pytest.raises(ValueError, match="bc_term.loss"):
        check_bc_args(1.0, None, "huber", "fixed")


def test_former_flat_names_still_work_with_a_warning(state_demos, tmp_path):
    """bc_coef=, bc_loss=, ... (a saved config's, an old script's) are folded into bc_term, with a warning; the
    same setting given both ways with two values is refused."""
    with pytest.warns(DeprecationWarning, match=r"\['bc_coef', 'bc_weighting'\] are deprecated: pass bc_term="):
        model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, **FAST, bc_coef=2.0,
                        bc_weighting="q_scaled")
    assert model.bc_term == BCTermSettings(coef=2.0, weighting="q_scaled") and model.bc_hook is not None
    with pytest.warns(DeprecationWarning):
        tqc = GAILTQC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, **FAST, bc_coef=1.0)
    assert tqc.bc_term.coef == 1.0
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match=r"bc_coef=2.0 and bc_term.coef=1.0"):
        GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, bc_coef=2.0, bc_term={"coef": 1.0})
    assert fold_flat_bc_args({"gamma": 0.9}) == {"gamma": 0.9}
    assert BCTermSettings(coef=3.0, encoder_coef=1.0).changed() == {"coef": 3.0, "encoder_coef": 1.0}


def test_log_likelihood_of_edge_actions_is_finite(state_demos):
    model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, **FAST)
    obs, act = _demo_batch(model, state_demos, n=8)
    edge = th.ones_like(act)
    loss = bc_loss(model.actor, obs, edge, "log_likelihood")
    clipped = bc_loss(model.actor, obs, edge * LOG_LIKELIHOOD_ACTION_BOUND, "log_likelihood")
    assert th.isfinite(loss) and th.allclose(loss, clipped)


def _fit(model, demos):
    obs, act = _demo_batch(model, demos)
    with th.no_grad():
        return float(bc_loss(model.actor, obs, act))


def test_pretraining_fits_the_actor_before_the_first_sac_update_once(state_demos, tmp_path):
    """bc_term.pretrain_updates fits the actor to the demos in learn()'s set-up, with no term in the loss
    (coef 0), before any SAC update; a saved and reloaded model does not run it again."""
    settings = dict(pretrain_updates=200, batch_size=64)
    model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, learning_rate=1e-3, bc_term=settings,
                    **METHODS["I"], **{**FAST, "learning_starts": 10_000})
    untouched = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, learning_rate=1e-3,
                        **METHODS["I"], **{**FAST, "learning_starts": 10_000})
    assert model.bc_hook is None and not model.actor_pretrained
    before = _fit(model, state_demos)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    model.learn(16)
    assert model._n_updates == 0 and model.actor_pretrained  # learning_starts not reached: BC alone moved it
    after = _fit(model, state_demos)
    untouched.learn(16)
    assert after < 0.5 * before and _fit(untouched, state_demos) == pytest.approx(before, rel=1e-6), (before, after)
    import csv

    rows = [r for r in csv.DictReader(open(tmp_path / "log" / "progress.csv")) if r.get("pretrain/updates")]
    assert [int(r["pretrain/updates"]) for r in rows] == [200] and float(rows[0]["pretrain/bc_loss"]) > 0
    assert rows[0]["time/total_timesteps"] == "0"
    for online, target in zip(model.critic.parameters(), model.critic_target.parameters()):
        assert th.equal(online, target)
    model.save(tmp_path / "m.zip")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=_venv(), expert_demos=state_demos)
    assert loaded.actor_pretrained and loaded.bc_term.pretrain_updates == 200
    loaded.learn(16, reset_num_timesteps=False)
    assert _fit(loaded, state_demos) == pytest.approx(after, rel=1e-6)  # not pretrained again


def test_pretraining_trains_a_shared_encoder_and_syncs_the_target(cloud_demos):
    model = _shared_cloud_model(cloud_demos, bc_term=dict(coef=1.0, encoder_coef=1.0, pretrain_updates=30))
    encoder = [p.clone() for p in model.policy.shared_encoder.parameters()]
    model.learn(8)
    assert model.actor_pretrained
    assert any(not th.equal(a, b) for a, b in zip(encoder, model.policy.shared_encoder.parameters()))
    target = model.critic_target.state_dict()
    for name, value in model.critic.state_dict().items():
        assert th.equal(value, target[name]), name  # learning_starts not reached: the pretraining's sync stands


def test_pretraining_in_sacfd_and_bad_counts_refused(state_demos):
    from sb3_gasil.algorithms.sacfd import SACfD

    model = SACfD("MlpPolicy", _venv(), expert_demos=state_demos, seed=0, learning_rate=1e-3, learning_starts=10_000,
                  batch_size=32, buffer_size=2000, bc_term=dict(pretrain_updates=150, batch_size=64))
    before = _fit(model, state_demos)
    model.learn(8)
    assert model.actor_pretrained and _fit(model, state_demos) < 0.5 * before
    # every log_interval updates, a row of its own with that window's mean loss
    from stable_baselines3.common.logger import configure

    from sb3_gasil.adversarial.bc_term import pretrain_actor

    model.set_logger(configure(None, []))
    dumped = []
    model.logger.dump = lambda step=0: dumped.append(dict(model.logger.name_to_value))
    means = pretrain_actor(model, model._sample_demo_pairs, 120, 32, log_interval=50)
    assert len(means) == 3 and [d["pretrain/updates"] for d in dumped] == [50, 100, 120]
    assert [d["pretrain/bc_loss"] for d in dumped] == means
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match=r"bc_term.pretrain_updates: expected an int >= 0"):
            BCTermSettings(pretrain_updates=bad)
