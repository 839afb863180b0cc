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
