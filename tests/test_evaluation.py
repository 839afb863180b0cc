"""expert_gap: the policy's and the scripted expert's actions side by side, on the policy's or the expert's states."""

import numpy as np
import pytest

from sb3_gasil.experiments.evaluation import evaluate_success, expert_gap
from tests.conftest import SMALL_STATE, make_env


def _expert_policy(env):
    """A second expert of the same env, as an obs -> action policy: it says what the asked expert says."""
    twin = env.unwrapped.make_expert()
    return twin, lambda obs: twin.act()


def test_a_policy_that_is_the_expert_has_no_gap_on_either_drive():
    env = make_env(**SMALL_STATE)
    ids = env.unwrapped.instance_ids("train")
    for drive in ("policy", "expert"):
        twin, policy = _expert_policy(env)
        episodes = []
        for k, iid in enumerate(ids):
            twin.reset()
            episodes += expert_gap(policy, env, [iid], seed=100 + k, drive=drive)
        assert [e.instance_id for e in episodes] == list(ids)
        for e in episodes:
            assert e.drive == drive and e.success
            assert e.policy_actions.shape == e.expert_actions.shape == (len(e.phases), env.action_space.shape[0])
            np.testing.assert_array_equal(e.squared_error, 0.0)
            assert e.phases[0] == type(twin).FIRST_PHASE


def test_a_still_policy_fails_on_its_own_states_and_the_expert_succeeds_on_its_own():
    env = make_env(**SMALL_STATE)
    ids = env.unwrapped.instance_ids("train")
    still = lambda obs: np.zeros(env.action_space.shape, np.float32)  # noqa: E731
    own = expert_gap(still, env, ids, episodes_per_instance=2, seed=7)
    shown = expert_gap(still, env, ids, episodes_per_instance=2, seed=7, drive="expert")
    assert len(own) == len(shown) == 2 * len(ids)
    assert not any(e.success for e in own), "standing still opens no drawer"
    assert [e.seed for e in own] == list(range(7, 7 + 2 * len(ids)))
    # the expert's episodes are those evaluate_success gives the expert on the same seeds
    expert = env.unwrapped.make_expert()
    rates = evaluate_success(lambda obs: expert.act(), env, ids, 2, seed=7)
    assert np.mean([e.success for e in shown]) == np.mean(list(rates.values())) > 0
    # on its own states the still policy never leaves the expert's first phase for long; the error is the expert's action
    for e in own:
        np.testing.assert_allclose(e.squared_error, np.clip(e.expert_actions, -1, 1) ** 2)
    assert {p for e in shown for p in e.phases} > {p for e in own for p in e.phases}


def test_bad_arguments_are_refused():
    env = make_env(**SMALL_STATE)
    with pytest.raises(ValueError, match="drive"):
        expert_gap(lambda obs: np.zeros(3), env, [0], drive="both")
    with pytest.raises(ValueError, match="episodes_per_instance"):
        expert_gap(lambda obs: np.zeros(3), env, [0], episodes_per_instance=0)
    import gymnasium as gym

    with pytest.raises(TypeError, match="no scripted expert"):
        expert_gap(lambda obs: np.zeros(1), gym.make("Pendulum-v1"), [0])


def test_a_probe_reads_the_env_before_every_step():
    env = make_env(**SMALL_STATE)
    base = env.unwrapped
    twin, policy = _expert_policy(env)
    (episode,) = expert_gap(policy, env, [base.instance_ids("train")[0]], seed=3, drive="policy",
                            probe=lambda: np.array(base.pos, copy=True))
    assert episode.probes.shape == (len(episode.phases), 3)
    obs, _ = env.reset(seed=3, options={"instance_id": int(base.instance_ids("train")[0])})
    np.testing.assert_array_equal(episode.probes[0], base.pos)  # the first probe is the reset state's
    assert not np.allclose(episode.probes[-1], episode.probes[0]), "the hand moved"
    assert expert_gap(policy, env, [0], seed=3)[0].probes is None
