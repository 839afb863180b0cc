import pickle

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer

from sb3_gasil.buffers.replay import GAILCompactDictReplayBuffer, GAILReplayBuffer
from sb3_gasil.buffers.storage import XYZ_MAX_ERROR_M

from .helpers import ACT, LAYOUT, OBS, cloud_obs


def test_replay_buffer_relabels_and_drops_reward_fn_when_pickled():
    buf = GAILReplayBuffer(10, OBS, ACT, device="cpu", n_envs=1)
    for i in range(5):
        buf.add(np.array([[i, 0]]), np.array([[i + 1, 0]]), np.array([[0.0]]), np.array([3.0]), np.array([False]), [{}])
    with pytest.raises(RuntimeError, match="no reward model"):
        buf.sample(4)
    buf.reward_fn = lambda obs, act, r: obs[:, :1] * 10 + r
    s = buf.sample(16)
    assert th.allclose(s.rewards, s.observations[:, :1] * 10 + 3.0)
    again = pickle.loads(pickle.dumps(buf))
    assert again.reward_fn is None and again.size() == 5


def _fill(buffers, rng, steps, n_envs, constant_rgb=False):
    obs = cloud_obs(rng, n_envs)
    t = np.zeros(n_envs, int)
    for _ in range(steps):
        nxt = cloud_obs(rng, n_envs)
        if constant_rgb:  # unchanged keys of terminal observations are not kept twice
            nxt["rgb"], nxt["mask"] = obs["rgb"].copy(), obs["mask"].copy()
        t += 1
        done = rng.random(n_envs) < 0.15
        timeout = done & (rng.random(n_envs) < 0.5)
        infos = [{"TimeLimit.truncated": bool(x)} for x in timeout]
        action = rng.uniform(-1, 1, (n_envs, 4)).astype(np.float32)
        reward = rng.normal(size=n_envs).astype(np.float32)
        for b in buffers:
            b.add(obs, nxt, action, reward, done, infos)
        # After a done, the env resets: the next obs is a fresh one (not nxt).
        reset = cloud_obs(rng, n_envs)
        obs = {k: np.where(done.reshape(-1, *[1] * (v.ndim - 1)), reset[k], nxt[k]) for k, v in nxt.items()}


@pytest.mark.parametrize("n_envs, steps, constant_rgb", [(1, 30, False), (3, 30, False), (3, 100, False), (2, 80, True)])
def test_compact_replay_matches_sb3_dict_buffer(rng, n_envs, steps, constant_rgb):
    space, act = LAYOUT.space(), spaces.Box(-1, 1, (4,), np.float32)
    ours = GAILCompactDictReplayBuffer(60 * n_envs, space, act, device="cpu", n_envs=n_envs)
    ours.reward_fn = lambda o, a, r: r
    ref = DictReplayBuffer(60 * n_envs, space, act, device="cpu", n_envs=n_envs)
    _fill([ours, ref], rng, steps, n_envs, constant_rgb)
    assert ours.size() == ref.size() and ours.pos == ref.pos and ours.full == ref.full
    valid = np.array([i for i in range(ref.buffer_size if ref.full else ref.pos) if i != ours.pos or not ours.full])
    np.random.seed(3)
    a = ours._get_samples(valid)
    np.random.seed(3)
    b = ref._get_samples(valid)
    for k in ("xyz", "rgb", "mask", "state"):
        tol = XYZ_MAX_ERROR_M + 1e-6 if k == "xyz" else 0
        assert th.allclose(a.observations[k].float(), b.observations[k].float(), atol=tol), k
        assert th.allclose(a.next_observations[k].float(), b.next_observations[k].float(), atol=tol), k
    for field in ("actions", "dones", "rewards"):
        assert th.equal(getattr(a, field), getattr(b, field)), field
    assert a.dones.sum() > 0


def test_compact_replay_bytes_per_transition(rng):
    space, act = LAYOUT.space(), spaces.Box(-1, 1, (4,), np.float32)
    ours = GAILCompactDictReplayBuffer(200, space, act, device="cpu", n_envs=2)
    _fill([ours], rng, 100, 2)
    float_space = spaces.Dict({k: spaces.Box(-np.inf, np.inf, s.shape, np.float32) for k, s in space.spaces.items()})
    ref = DictReplayBuffer(200, float_space, act, device="cpu", n_envs=2)
    ref_bytes = sum(v.nbytes for v in ref.observations.values()) * 2 + ref.actions.nbytes + 3 * ref.rewards.nbytes
    assert ours.nbytes < 0.3 * ref_bytes
