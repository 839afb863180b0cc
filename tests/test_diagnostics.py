import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC, METHODS
from sb3_gasil.adversarial.diagnostics import AdversarialDiagnosticsCallback

from .conftest import SMALL_STATE, make_env

FAST = dict(learning_starts=40, batch_size=32, disc_batch_size=32, buffer_size=4000, expert_buffer_size=2000,
            prefill_replay_with_demos=True)


def _model(demos):
    # Episodes cut at 30 steps, so that some finish within the run (time-outs: failed, with their opening).
    venv = DummyVecEnv([lambda: make_env(**SMALL_STATE, max_episode_steps=30) for _ in range(2)])
    venv.seed(0)
    return GAILSAC("MlpPolicy", venv, expert_demos=demos, seed=0, **METHODS["I"], **FAST)


def test_diagnostics_are_logged_and_leave_training_as_it_was(state_demos):
    plain = _model(state_demos)
    plain.learn(150)
    model = _model(state_demos)
    seen = []
    cb = AdversarialDiagnosticsCallback(freq=70, n_pairs=64, info_keys=("open_fraction",))
    original = cb.record

    def record():
        original()
        seen.append({**model.logger.name_to_value, "replay_rows": model.replay_buffer.size()})

    cb.record = record
    model.learn(150, callback=cb)
    for a, b in zip(plain.policy.parameters(), model.policy.parameters()):
        assert th.equal(a, b), "the diagnostics must not change the run"
    assert len(seen) == 2
    last = seen[-1]
    for key in ("diag/q_demo", "diag/q_demo_pi", "diag/q_policy", "diag/reward_demo", "diag/reward_demo_pi",
                "diag/reward_policy", "diag/bc_mse", "diag/demo_share_replay", *(f"diag/reward_swap/{d}" for d in range(4)),
                *(f"diag/policy_std/{d}" for d in range(4))):
        assert key in last and np.isfinite(last[key]), key
    n_demo = model.prefilled_demo_transitions
    assert 0 < last["diag/demo_share_replay"] <= 1
    np.testing.assert_allclose(last["diag/demo_share_replay"], n_demo / (last["replay_rows"] * 2))
    assert all(last[f"diag/policy_std/{d}"] > 0 for d in range(4))
    finished = [s for s in seen if "diag/ep_success" in s]
    assert finished and all(0.0 <= s["diag/ep_success"] <= 1.0 for s in finished)
    assert any(np.isfinite(s.get("diag/ep_reward_failed", np.nan)) for s in finished)
    assert any(0.0 <= s.get("diag/failed_final/open_fraction", -1) <= 1.0 for s in finished)
    assert all(np.isfinite(last[f"diag/entropy/{d}"]) and last[f"diag/entropy_squash/{d}"] <= 0 for d in range(4))
    np.testing.assert_allclose(last["diag/entropy"], sum(last[f"diag/entropy/{d}"] for d in range(4)), rtol=1e-5)
    assert last["diag/target_entropy"] == model.target_entropy


def test_the_entropy_split_is_sb3s_log_prob_and_sees_the_box_edge(state_demos):
    """diag/entropy is -log pi of SB3's squashed Gaussian on the same sampled actions; a mean at the box's
    edge shows as a very negative squashing share in that dimension alone."""
    from stable_baselines3.common.logger import configure

    model = _model(state_demos)
    model.set_logger(configure(None, []))
    cb = AdversarialDiagnosticsCallback(seed=3)
    cb.init_callback(model)
    obs = th.as_tensor(np.stack([model.observation_space.sample() for _ in range(256)]))
    with th.no_grad():
        model.actor.mu.bias[2] = 12.0  # dimension 2's mean far past tanh's saturation
        cb._record_entropy(model.actor, obs)
        values = dict(model.logger.name_to_value)
        mean, log_std, _ = model.actor.get_action_dist_params(obs)
        noise = th.randn(mean.shape, generator=th.Generator().manual_seed(3))
        pre_tanh = mean + log_std.exp() * noise
        dist = model.actor.action_dist.proba_distribution(mean, log_std)
        sb3 = dist.log_prob(th.tanh(pre_tanh), pre_tanh)
    np.testing.assert_allclose(values["diag/entropy"], float(-sb3.mean()), rtol=1e-4)
    assert values["diag/entropy_squash/2"] < -10 and all(values[f"diag/entropy_squash/{d}"] > -5 for d in (0, 1, 3))
