"""run_episode: the one episode loop."""

import gymnasium as gym
import numpy as np
import pytest

from sb3_gasil.common.rollout import expert_actor, run_episode
from sb3_gasil.envs import FastDrawerEnv


@pytest.fixture()
def env():
    return gym.wrappers.TimeLimit(FastDrawerEnv(obs_mode="state", split="all"), 60)


def test_expert_episode_on_a_named_instance_is_kept_whole_and_succeeds(env):
    expert = env.unwrapped.make_expert()
    ep = run_episode(env, expert_actor(expert), instance_id=3, seed=5, on_reset=expert.reset, keep=True)
    assert ep.instance_id == 3 and ep.seed == 5 and env.unwrapped.current_instance_id == 3
    assert ep.success and ep.last_terminated and not ep.last_truncated
    assert ep.length == len(ep.actions) == len(ep.terminated) == len(ep.successes) == len(ep.observations) - 1
    assert ep.successes[-1] and not any(ep.terminated[:-1])


def test_seeded_episodes_repeat_and_unkept_ones_hold_no_frames(env):
    def rng_actions(seed):
        rng = np.random.default_rng(seed)
        return lambda obs: rng.uniform(-1, 1, 4).astype(np.float32)

    a = run_episode(env, rng_actions(0), seed=9, keep=True)
    b = run_episode(env, rng_actions(0), seed=9, keep=True)
    assert a.instance_id == b.instance_id and a.length == b.length
    np.testing.assert_array_equal(np.stack(a.actions), np.stack(b.actions))
    np.testing.assert_array_equal(np.stack(a.observations), np.stack(b.observations))
    c = run_episode(env, rng_actions(0), seed=9)
    assert c.length == a.length and c.observations == [] and c.actions == []
    assert not a.success and a.last_truncated  # random actions do not open the drawer in 60 steps
