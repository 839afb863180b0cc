import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC
from sb3_gasil.buffers.expert import InstanceBalancedExpertBuffer
from sb3_gasil.buffers.storage import SELF_SOURCE
from sb3_gasil.data.demos import DemoDataset, Trajectory

from .helpers import CountdownEnv


class CountSuccesses(BaseCallback):
    def __init__(self):
        super().__init__()
        self.done_success = []

    def _on_step(self):
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done and info["success"] and not info.get("TimeLimit.truncated", False):
                self.done_success.append(info["instance_id"])
        return True


def _demos(ids):
    trajs = []
    for k, iid in enumerate(ids):
        obs = np.array([[0, iid, -1], [1, iid, -1]], np.float32)
        trajs.append(Trajectory(obs, np.zeros((1, 1), np.float32), np.array([True]), np.array([False]), np.array([True]), iid, k))
    return DemoDataset(trajs)


def _model(venv, ids, balanced=True):
    return GAILSAC("MlpPolicy", venv, expert_demos=_demos(ids), self_imitation=True, instance_balanced=balanced,
                   learning_starts=10_000, buffer_size=1000, slot_capacity=500, seed=0)


def _self_rows(slot):
    obs, _ = slot.get(slot.order())
    return obs[slot.source[slot.order()] == SELF_SOURCE]


def test_successes_from_several_envs_land_in_their_slots_and_timeouts_never_do():
    # Instance 0 succeeds after 2 steps, instance 2 after 3; instance 1 always times out at 4.
    venv = DummyVecEnv([
        lambda i=i: CountdownEnv(instance_ids=(0, 1, 2), success_after={0: 2, 2: 3}, max_steps=4, seed_offset=i)
        for i in range(3)
    ])
    model = _model(venv, [0, 1, 2])
    counter = CountSuccesses()
    model.learn(60, callback=counter)
    buf = model.expert_buffer
    assert isinstance(buf, InstanceBalancedExpertBuffer)
    cb = model.self_imitation_callback
    assert cb.pushed_episodes == len(counter.done_success) > 0
    for iid, length in ((0, 2), (2, 3)):
        rows = _self_rows(buf.slots[iid])
        assert np.all(rows[:, 1] == iid)
        episodes, steps = np.unique(rows[:, 2], return_counts=True)
        assert np.all(steps == length), "whole episodes, s_0 .. s_{T-1}"
        assert len(episodes) == counter.done_success.count(iid)
        assert sorted(rows[rows[:, 2] == episodes[0], 0].tolist()) == list(range(length))
    assert len(_self_rows(buf.slots[1])) == 0, "timed-out episodes never enter"
    assert cb.successes.get(1, 0) == 0 and cb.episodes[1] > 0


def test_no_episode_counted_twice_across_learn_calls_and_save(tmp_path):
    make = lambda: DummyVecEnv([lambda i=i: CountdownEnv(success_after={0: 3, 1: 2}, max_steps=5, seed_offset=i) for i in range(2)])  # noqa: E731
    model = _model(make(), [0, 1], balanced=False)
    counter = CountSuccesses()
    model.learn(21, callback=counter)
    model.learn(21, callback=counter, reset_num_timesteps=False)
    cb = model.self_imitation_callback
    assert cb.pushed_episodes == len(counter.done_success)
    storage = model.expert_buffer.storage
    obs, _ = storage.get(storage.order())
    rows = obs[storage.source[storage.order()] == SELF_SOURCE]
    keys = {(r[2], r[0]) for r in rows}
    assert len(keys) == len(rows), "no transition pushed twice"
    # Each pushed episode is whole, also the one that spanned the two learn() calls.
    for ep in np.unique(rows[:, 2]):
        t = sorted(rows[rows[:, 2] == ep, 0].tolist())
        assert t == list(range(len(t))) and len(t) in (2, 3)

    model.save(tmp_path / "m.zip")
    model.save_expert_buffer(tmp_path / "expert.pkl")
    loaded = GAILSAC.load(tmp_path / "m.zip", env=make(), expert_demos=_demos([0, 1]))
    loaded.load_expert_buffer(tmp_path / "expert.pkl")
    assert loaded.self_imitation_callback.pushed_episodes == cb.pushed_episodes
    assert len(loaded.expert_buffer) == len(model.expert_buffer)
    counter2 = CountSuccesses()
    loaded.learn(20, callback=counter2, reset_num_timesteps=False)
    assert loaded.self_imitation_callback.pushed_episodes == cb.pushed_episodes + len(counter2.done_success)


def test_per_instance_buffer_statistics_are_logged(tmp_path):
    from stable_baselines3.common.logger import configure

    from sb3_gasil.experiments.plotting import read_progress

    venv = DummyVecEnv([lambda i=i: CountdownEnv(success_after={0: 2, 1: 3}, max_steps=4, seed_offset=i) for i in range(2)])
    model = GAILSAC("MlpPolicy", venv, expert_demos=_demos([0, 1]), self_imitation=True, instance_balanced=True,
                    learning_starts=20, batch_size=8, disc_batch_size=8, buffer_size=500, slot_capacity=50, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(60, log_interval=1)
    cols = read_progress(tmp_path / "progress.csv")
    for key in ("clib/slot_fill/0", "clib/demo_share/1", "clib/sample_share/1", "clib/success_rate/0",
                "clib/pushed_episodes", "disc/expert_reward", "clib/demo_share", "disc/acc_expert_demo",
                "disc/acc_expert_self", "clib/action_std_self"):
        assert key in cols, key
    assert np.nanmax(cols["clib/success_rate/0"]) == 1.0
    assert 0 < np.nanmin(cols["clib/demo_share/0"]) < 1
    # The demo share only falls as successes are pushed (nothing else leaves or enters B_E).
    share = np.asarray(cols["clib/demo_share"])
    share = share[np.isfinite(share)]
    assert share[0] > share[-1] and np.all(np.diff(share) <= 1e-12)
    assert np.allclose(np.asarray(cols["clib/sample_share/0"])[np.isfinite(cols["clib/sample_share/0"])], 0.5)
    held = np.asarray(cols["clib/slot_share/0"]) + np.asarray(cols["clib/slot_share/1"])  # what B_E holds, per slot
    assert np.allclose(held[np.isfinite(held)], 1.0)


def test_mean_actions_are_the_policys_deterministic_actions_at_the_pushed_states():
    venv = DummyVecEnv([lambda i=i: CountdownEnv(success_after={0: 2, 1: 3}, max_steps=4, seed_offset=i) for i in range(2)])
    model = GAILSAC("MlpPolicy", venv, expert_demos=_demos([0, 1]), self_imitation=True, instance_balanced=True,
                    self_imitation_actions="mean", learning_starts=10_000, buffer_size=500, slot_capacity=200, seed=0)
    model.learn(30)
    slot = model.expert_buffer.slots[0]
    held = slot.order()[slot.source[slot.order()] == SELF_SOURCE]
    obs, actions = slot.get(held)
    assert len(actions) > 0
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(actions, model.policy.scale_action(expected), atol=1e-5)
    # The default pushes what the rollout did: here warm-up's uniform random actions.
    sampled = GAILSAC("MlpPolicy", venv, expert_demos=_demos([0, 1]), self_imitation=True, instance_balanced=True,
                      learning_starts=10_000, buffer_size=500, slot_capacity=200, seed=0)
    sampled.learn(30)
    s_slot = sampled.expert_buffer.slots[0]
    s_obs, s_actions = s_slot.get(s_slot.order()[s_slot.source[s_slot.order()] == SELF_SOURCE])
    s_expected, _ = sampled.predict(s_obs, deterministic=True)
    assert not np.allclose(s_actions, sampled.policy.scale_action(s_expected), atol=1e-2)


def test_self_imitation_start_delays_pushing():
    venv = DummyVecEnv([lambda i=i: CountdownEnv(success_after={0: 2, 1: 3}, max_steps=4, seed_offset=i) for i in range(2)])
    model = GAILSAC("MlpPolicy", venv, expert_demos=_demos([0, 1]), self_imitation=True, self_imitation_start=20,
                    learning_starts=10_000, buffer_size=500, expert_buffer_size=500, seed=0)
    counter = CountSuccesses()
    model.learn(40, callback=counter)
    cb = model.self_imitation_callback
    assert cb.skipped_early > 0 and cb.pushed_episodes > 0
    assert cb.skipped_early + cb.pushed_episodes == len(counter.done_success)


def test_success_eval_during_training_logs_a_curve_and_leaves_training_as_it_was(state_demos):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_gasil.experiments.callbacks import SuccessEvalCallback

    from .conftest import SMALL_STATE, make_env

    params = []
    for with_eval in (False, True):
        venv = DummyVecEnv([lambda: make_env(**SMALL_STATE) for _ in range(2)])
        venv.seed(0)
        model = GAILSAC("MlpPolicy", venv, expert_demos=state_demos, seed=0, learning_starts=40, batch_size=16,
                        disc_batch_size=16, buffer_size=1000, expert_buffer_size=1000)
        ev = make_env(**SMALL_STATE, split="heldout")
        cb = SuccessEvalCallback(ev, ev.unwrapped.instance_ids("heldout"), eval_freq=40) if with_eval else None
        model.learn(120, callback=cb)
        params.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
        if with_eval:
            assert [s for s, _ in cb.curve] == [40, 80, 120]
            assert all(0.0 <= v <= 1.0 for _, v in cb.curve) and len(cb.seconds) == 3
    assert th.equal(params[0], params[1]), "deterministic evaluation draws no random numbers"


class _NoInstanceInfo(CountdownEnv):
    """A custom env whose infos carry no instance_id."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, {"success": info["success"]}


def test_self_imitation_refuses_envs_that_do_not_report_their_instance():
    model = _model(DummyVecEnv([lambda: _NoInstanceInfo(instance_ids=(0, 1))]), [0, 1])
    with pytest.raises(KeyError, match="env 0's info at the end of an episode has no 'instance_id'"):
        model.learn(20)


def test_slots_that_no_env_reports_are_warned_about_once():
    # Demos (and so slots) for instances 0-3, but the envs only ever run 0 and 1.
    model = _model(DummyVecEnv([lambda: CountdownEnv(instance_ids=(0, 1))]), [0, 1, 2, 3])
    model.self_imitation_callback.unreported_after = 5
    with pytest.warns(UserWarning, match=r"no env has reported instance_id \[2, 3\]") as record:
        model.learn(80)
    assert sum("no env has reported" in str(w.message) for w in record) == 1


def test_best_model_is_the_best_evaluation_not_the_last(state_demos, tmp_path, monkeypatch):
    import json

    from stable_baselines3.common.vec_env import DummyVecEnv

    import sb3_gasil.experiments.evaluation
    from sb3_gasil.experiments.callbacks import SuccessEvalCallback

    from .conftest import SMALL_STATE, make_env

    scores = iter([0.2, 0.6, 0.4])  # a run that peaks, then falls back
    snapshots = []

    def scripted(policy, env, ids, episodes, seed=0):
        snapshots.append(th.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone())
        return {i: value for i, value in zip(ids, [next(scores)] * len(ids))}

    monkeypatch.setattr(sb3_gasil.experiments.evaluation, "evaluate_success", scripted)
    venv = DummyVecEnv([lambda: make_env(**SMALL_STATE) for _ in range(2)])
    model = GAILSAC("MlpPolicy", venv, expert_demos=state_demos, seed=0, learning_starts=20, batch_size=16,
                    disc_batch_size=16, buffer_size=1000, expert_buffer_size=1000)
    ev = make_env(**SMALL_STATE, split="heldout")
    path = tmp_path / "best" / "best_model.zip"
    cb = SuccessEvalCallback(ev, ev.unwrapped.instance_ids("heldout"), eval_freq=40, best_model_save_path=path)
    model.learn(120, callback=cb)
    assert cb.best == (80, 0.6)
    assert json.loads(path.with_suffix(".json").read_text())["num_timesteps"] == 80
    best = GAILSAC.load(path)
    assert th.equal(th.nn.utils.parameters_to_vector(best.policy.parameters()), snapshots[1])
    assert not th.equal(snapshots[1], snapshots[2])
    # A resumed run knows the best so far: a lower score later does not replace it.
    again = SuccessEvalCallback(ev, ev.unwrapped.instance_ids("heldout"), eval_freq=40, best_model_save_path=path)
    assert again.best == (80, 0.6)
    with pytest.raises(ValueError, match="expected a .zip path"):
        SuccessEvalCallback(ev, [0], eval_freq=40, best_model_save_path=tmp_path / "best.pt")


def test_evaluation_runs_at_least_min_episodes(monkeypatch):
    import sb3_gasil.experiments.evaluation
    from sb3_gasil.experiments.callbacks import SuccessEvalCallback

    asked = []

    def counted(policy, env, ids, episodes, seed=0):
        asked.append((list(ids), episodes))
        return {i: 0.5 for i in ids}

    monkeypatch.setattr(sb3_gasil.experiments.evaluation, "evaluate_success", counted)
    # one task: ten episodes of it; three instances: four each (12 >= 10); many instances: one each
    assert SuccessEvalCallback(None, [0], 10, min_episodes=10).episodes_per_instance == 10
    assert SuccessEvalCallback(None, [0, 1, 2], 10, min_episodes=10).episodes_per_instance == 4
    assert SuccessEvalCallback(None, list(range(12)), 10, min_episodes=10).episodes_per_instance == 1
    assert SuccessEvalCallback(None, [0, 1], 10, episodes_per_instance=3, min_episodes=4).episodes_per_instance == 3
    cb = SuccessEvalCallback(None, [7], 10, min_episodes=10)
    from types import SimpleNamespace

    cb.model = SimpleNamespace(logger=SimpleNamespace(record=lambda *a, **k: None, dump=lambda *a, **k: None))
    monkeypatch.setattr(sb3_gasil.experiments.evaluation, "model_policy", lambda model, deterministic: None)
    assert cb.evaluate() == 0.5 and asked == [([7], 10)]
    for bad in (dict(min_episodes=0), dict(episodes_per_instance=0), dict(min_episodes=2.5)):
        with pytest.raises(ValueError, match="expected a positive integer"):
            SuccessEvalCallback(None, [0], 10, **bad)
    with pytest.raises(ValueError, match="no instances"):
        SuccessEvalCallback(None, [], 10)


def test_demo_action_error_is_a_validation_loss_that_leaves_training_alone(state_demos, tmp_path):
    from stable_baselines3.common.logger import configure

    from sb3_gasil.algorithms.bc import BC
    from sb3_gasil.data.demos import record_expert_demos, scale_demo_actions
    from sb3_gasil.experiments.callbacks import DemoActionErrorCallback

    from .conftest import SMALL_STATE, make_env

    held_out = record_expert_demos(make_env(**SMALL_STATE, split="heldout"), 2, split="heldout", seed=7)

    def bc(folder):
        model = BC("MlpPolicy", make_env(**SMALL_STATE), expert_demos=state_demos, seed=0, batch_size=32,
                   policy_kwargs=dict(net_arch=[32]))
        model.set_logger(configure(str(folder), ["csv"]))
        return model

    watched, plain = bc(tmp_path / "watched"), bc(tmp_path / "plain")
    cb = DemoActionErrorCallback(held_out, eval_freq=50, name="heldout_demos")
    watched.learn(200, callback=cb, log_interval=50)
    plain.learn(200, log_interval=50)
    for a, b in zip(watched.policy.parameters(), plain.policy.parameters()):
        assert th.equal(a, b), "measuring draws nothing and trains nothing"
    assert [step for step, _ in cb.curve] == [50, 100, 150, 200]
    assert cb.curve[-1][1] < cb.curve[0][1], "BC on these demos brings the policy nearer held-out demos too"
    # The value is the deterministic action's squared error in the policy's action scale.
    scaled = scale_demo_actions(held_out, watched.action_space)
    obs = np.concatenate([t.obs[:-1] for t in scaled.trajectories])
    act = np.concatenate([t.actions for t in scaled.trajectories])
    pred, _ = watched.predict(obs, deterministic=True)
    pred = (pred - watched.action_space.low) / (watched.action_space.high - watched.action_space.low) * 2 - 1
    assert cb.curve[-1][1] == pytest.approx(float(np.mean((pred - act) ** 2)), rel=1e-4)
    header = (tmp_path / "watched" / "progress.csv").read_text().splitlines()[0].split(",")
    assert "eval/heldout_demos_action_mse" in header and "eval/heldout_demos_action_mse/0" in header
    with pytest.raises(ValueError, match="eval_freq"):
        DemoActionErrorCallback(held_out, eval_freq=0)
