"""Non-finite numbers are caught where they arise; buffers that cannot fit are refused before allocation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC, METHODS
from sb3_gasil.common.guards import NonFiniteError, check_buffer_memory, check_env_arrays

from .conftest import SMALL_STATE, make_env

FAST = dict(learning_starts=30, batch_size=16, disc_batch_size=16, buffer_size=2000, expert_buffer_size=1000,
            policy_kwargs=dict(net_arch=[16]), seed=0)


class Poison(gym.Wrapper):
    """Returns a NaN in the observation or the reward from step ``at`` on."""

    def __init__(self, env, what, at=5):
        super().__init__(env)
        self.what, self.at, self.t = what, at, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.t >= self.at:
            if self.what == "obs":
                obs = obs.copy()
                obs[3] = np.nan
            else:
                reward = float("nan")
        return obs, reward, terminated, truncated, info


def _venv(poison_env=None, what="obs"):
    fns = [lambda: make_env(**SMALL_STATE), lambda: make_env(**SMALL_STATE)]
    if poison_env is not None:
        fns[poison_env] = lambda: Poison(make_env(**SMALL_STATE), what)
    return DummyVecEnv(fns)


def test_a_nan_observation_is_raised_with_its_env(state_demos):
    model = GAILSAC("MlpPolicy", _venv(1, "obs"), expert_demos=state_demos, **FAST)
    with pytest.raises(NonFiniteError, match=r"env 1 returned a non-finite value in its observation"):
        model.learn(50)


def test_a_nan_env_reward_is_raised_with_its_env(state_demos):
    model = GAILSAC("MlpPolicy", _venv(0, "reward"), expert_demos=state_demos, **FAST)
    with pytest.raises(NonFiniteError, match=r"env 0 returned a non-finite reward: nan"):
        model.learn(50)


def test_nan_discriminator_weights_are_raised_with_the_parameter(state_demos):
    model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, **FAST)
    model.learn(40)
    name, param = next(iter(model.discriminator.named_parameters()))
    with th.no_grad():
        param.view(-1)[0] = float("nan")
    with pytest.raises(NonFiniteError, match=f"first non-finite discriminator parameter: {name}"):
        model.learn(40, reset_num_timesteps=False)


@pytest.mark.parametrize("policy", ["raise", "skip"])
def test_skip_draws_replay_batches_again_and_drops_d_updates(state_demos, policy):
    model = GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, nan_policy=policy, **{**FAST, **METHODS["I"]})
    disc = model.discriminator
    real_reward, real_forward = disc.reward, disc.forward
    calls = {"reward": 0, "forward": 0}

    def reward_once_nan(obs, actions, form):
        calls["reward"] += 1
        out = real_reward(obs, actions, form)
        return out * float("nan") if calls["reward"] == 3 else out

    def forward_once_nan(obs, actions):
        out = real_forward(obs, actions)
        if disc.training:  # D updates, not relabelling
            calls["forward"] += 1
            if calls["forward"] == 2:
                return out * float("nan")
        return out

    disc.reward = reward_once_nan
    disc.forward = forward_once_nan
    if policy == "raise":
        with pytest.raises(NonFiniteError, match="relabelled reward: 16 of 16 rewards"):
            model.learn(80)
        return
    model.learn(80)
    assert model.replay_buffer.nonfinite_batches == 1
    assert model.adversary.nonfinite_batches == 1
    assert model.adversary.disc_updates_done > 0, "the other D updates were applied"
    for p in list(model.policy.parameters()) + list(disc.parameters()):
        assert th.isfinite(p).all()


def test_terminal_observations_are_checked_too():
    good = np.zeros((2, 3), np.float32)
    check_env_arrays(good, np.zeros(2), [{}, {"terminal_observation": np.zeros(3, np.float32)}])
    with pytest.raises(NonFiniteError, match="env 1 returned a non-finite value in its terminal observation"):
        check_env_arrays(good, np.zeros(2), [{}, {"terminal_observation": np.array([0, np.inf, 0], np.float32)}])
    cloud = {"xyz": np.zeros((2, 4, 3), np.float32), "mask": np.ones((2, 4, 2), np.uint8)}
    cloud["xyz"][0, 1, 2] = np.nan
    with pytest.raises(NonFiniteError, match="env 0 returned a non-finite value in its observation key 'xyz'"):
        check_env_arrays(cloud, np.zeros(2), [{}, {}])


def test_buffers_larger_than_memory_are_refused_before_allocation(state_demos, monkeypatch):
    monkeypatch.setenv("SB3_GASIL_MEMORY_LIMIT", str(10_000_000))  # 10 MB
    with pytest.raises(MemoryError, match=r"the buffers need .* GiB \(replay buffer .* GiB, expert buffer"):
        GAILSAC("MlpPolicy", _venv(), expert_demos=state_demos, **{**FAST, "buffer_size": 2_000_000})
    with pytest.warns(ResourceWarning, match="the buffers will take"):
        check_buffer_memory({"replay buffer": 9_000_000})
    check_buffer_memory({"replay buffer": 1_000_000})


def test_demo_actions_at_the_box_edge_are_warned_about_by_dimension(state_demos, tmp_path):
    import warnings

    from sb3_gasil.common.guards import EdgeActionWarning, edge_action_shares, warn_edge_actions
    from sb3_gasil.data.demos import save_demos

    actions = np.array([[0.3, 1.0, -1.0], [0.2, 1.0, 0.5], [-0.9, -1.0, 0.1], [1.0, 1.0, 0.0]])
    np.testing.assert_allclose(edge_action_shares(actions), [0.25, 1.0, 0.25])
    with pytest.warns(EdgeActionWarning, match=r"demos\.h5: action dimension 1 .* 100% of the 4 demo steps.*"
                                               r"disc_kwargs=\{'action_dims': \[0, 2\]\}"):
        assert warn_edge_actions(actions, "demos.h5") == [1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert warn_edge_actions(actions[:, [0, 2]], "demos.h5") == []
        # a dimension the discriminator does not see is not warned about
        assert warn_edge_actions(actions, "demos.h5", dims=[0, 2]) == []
    with pytest.warns(EdgeActionWarning, match=r"disc_kwargs=\{'action_dims': \[2\]\}"):
        assert warn_edge_actions(actions, "demos.h5", dims=[1, 2]) == [1]
    # The FastDrawer experts command their gripper at exactly +-1: GAILSAC names the file and the dimension.
    path = tmp_path / "drawer.h5"
    save_demos(state_demos, path)
    with pytest.warns(EdgeActionWarning, match=r"drawer\.h5: action dimension 3 "):
        GAILSAC("MlpPolicy", DummyVecEnv([lambda: make_env(**SMALL_STATE)]), expert_demos=str(path), buffer_size=100,
                expert_buffer_size=1000)
    # D blind to the gripper: nothing to warn about
    with warnings.catch_warnings():
        warnings.simplefilter("error", EdgeActionWarning)
        GAILSAC("MlpPolicy", DummyVecEnv([lambda: make_env(**SMALL_STATE)]), expert_demos=str(path), buffer_size=100,
                expert_buffer_size=1000, disc_kwargs={"action_dims": [0, 1]})


def test_demo_actions_clipped_inside_the_box_reach_every_buffer_and_silence_the_warning(state_demos, tmp_path):
    """demo_action_limit: B_E, the replay buffer's demos and the BC term's pairs hold the clipped actions; the
    setting survives save / load; a value outside (0, 1] is refused."""
    import warnings

    from sb3_gasil.common.guards import EdgeActionWarning

    venv = DummyVecEnv([lambda: make_env(**SMALL_STATE)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", EdgeActionWarning)
        model = GAILSAC("MlpPolicy", venv, expert_demos=state_demos, buffer_size=2000, expert_buffer_size=2000,
                        prefill_replay_with_demos=True, demo_action_limit=0.9, bc_term={"coef": 1.0}, seed=0)
    n = model.prefilled_demo_transitions
    replay = model.replay_buffer.actions[: n // model.n_envs].reshape(-1, model.action_space.shape[0])
    expert = model.adversary.expert_buffer.sample(256).actions.numpy()
    term = model.bc_hook.sample(256).actions.numpy()
    for actions in (replay, expert, term):
        assert np.abs(actions).max() == pytest.approx(0.9)
    model.save(tmp_path / "m.zip")
    assert GAILSAC.load(tmp_path / "m.zip", env=venv, expert_demos=state_demos).demo_action_limit == 0.9
    for bad in (0.0, 1.5, True):
        with pytest.raises(ValueError, match=r"demo_action_limit: expected (None or a number in \(0, 1\]|float or None)"):
            GAILSAC("MlpPolicy", venv, expert_demos=state_demos, buffer_size=100, expert_buffer_size=1000,
                    demo_action_limit=bad)
