import pickle

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy import stats

from sb3_gasil.buffers import (
    ExpertBuffer,
    GAILReplayBuffer,
    GeneratedBuffer,
    InstanceBalancedExpertBuffer,
    TransitionStorage,
)
from sb3_gasil.demos import DemoDataset, Trajectory

OBS = spaces.Box(-np.inf, np.inf, (2,), np.float32)
ACT = spaces.Box(-1, 1, (1,), np.float32)


def _traj(iid, length, tag=0.0, episode_id=0):
    obs = np.stack([np.full(length + 1, float(iid)), np.arange(length + 1) + tag], axis=1).astype(np.float32)
    term = np.zeros(length, bool)
    term[-1] = True
    return Trajectory(obs, np.zeros((length, 1), np.float32), term, np.zeros(length, bool), term.copy(), iid, episode_id)


def test_storage_fifo_replacement_order():
    s = TransitionStorage(OBS, ACT, capacity=5)
    for i in range(7):
        s.add(np.array([[i, 0]], np.float32), np.array([[i]], np.float32), source=i % 2)
    obs, acts = s.get(s.order())
    assert acts[:, 0].tolist() == [2, 3, 4, 5, 6]
    s.add(np.arange(24, dtype=np.float32).reshape(12, 2), np.arange(12, dtype=np.float32)[:, None])
    assert s.get(s.order())[1][:, 0].tolist() == [7, 8, 9, 10, 11]
    assert len(s) == 5 and s.added_total == 19


def test_expert_buffer_fifo_and_shares():
    demos = DemoDataset([_traj(0, 4), _traj(1, 4, episode_id=1)])
    buf = ExpertBuffer(OBS, ACT, capacity=10, demos=demos, seed=0)
    assert len(buf) == 8
    buf.add_trajectory(_traj(2, 4))
    assert len(buf) == 10
    shares = buf.instance_shares()
    assert shares == pytest.approx({0: 0.2, 1: 0.4, 2: 0.4})
    assert buf.storage.source_counts() == (6, 4)


def test_clib_sampling_is_uniform_over_instances_despite_skew():
    demos = DemoDataset([_traj(0, 1)] + [_traj(1, 1, episode_id=i) for i in range(1000)] + [_traj(2, 3)])
    buf = InstanceBalancedExpertBuffer(OBS, ACT, slot_capacity=2000, demos=demos, seed=1)
    counts = np.zeros(3)
    for _ in range(200):
        batch = buf.sample(100)  # 100 = 3 * 33 + 1: the remainder goes to a random slot
        ids, c = np.unique(batch.observations[:, 0].numpy().astype(int), return_counts=True)
        counts[ids] += c
    assert counts.sum() == 20000
    chi2 = stats.chisquare(counts).pvalue
    assert chi2 > 0.01, counts
    # A single FIFO with the same data is dominated by the big instance: the same test fails there.
    fifo = ExpertBuffer(OBS, ACT, capacity=2000, demos=demos, seed=1)
    ids = fifo.sample(20000).observations[:, 0].numpy().astype(int)
    assert stats.chisquare(np.bincount(ids, minlength=3)).pvalue < 1e-6


def test_clib_remainder_is_spread_at_random():
    demos = DemoDataset([_traj(i, 2, episode_id=i) for i in range(4)])
    buf = InstanceBalancedExpertBuffer(OBS, ACT, slot_capacity=10, demos=demos, seed=0)
    extra = np.zeros(4)
    for _ in range(400):
        counts = buf.slot_counts(10)
        assert sorted(counts.values()) == [2, 2, 3, 3]
        extra += np.array([counts[i] - 2 for i in range(4)])
    assert extra.min() > 150


def test_clib_slot_fifo_and_errors():
    demos = DemoDataset([_traj(0, 3), _traj(1, 3, episode_id=1)])
    with pytest.raises(ValueError, match=r"instances \[2\] have no demonstrations"):
        InstanceBalancedExpertBuffer(OBS, ACT, instance_ids=[0, 1, 2], demos=demos)
    buf = InstanceBalancedExpertBuffer(OBS, ACT, slot_capacity=4, demos=demos)
    buf.add_trajectory(_traj(0, 2, tag=100.0))
    slot = buf.slots[0]
    obs, _ = slot.get(slot.order())
    assert obs[:, 1].tolist() == [1, 2, 100, 101]
    assert len(slot) == 4 and slot.source_counts() == (2, 2)
    with pytest.raises(KeyError, match="instance 5 has no slot"):
        buf.add_trajectory(_traj(5, 2))


def test_buffers_pickle_and_reload(tmp_path):
    demos = DemoDataset([_traj(0, 3), _traj(1, 3, episode_id=1)])
    buf = InstanceBalancedExpertBuffer(OBS, ACT, slot_capacity=4, demos=demos, seed=0)
    path = tmp_path / "b.pkl"
    buf.save(path)
    again = InstanceBalancedExpertBuffer.load(path)
    assert again.instance_ids == [0, 1] and len(again) == len(buf)
    with pytest.raises(TypeError, match="expected a pickled ExpertBuffer"):
        ExpertBuffer.load(path)


def test_generated_buffer_clear_and_replacement_sampling():
    g = GeneratedBuffer(OBS, ACT, capacity=100, seed=0)
    g.add(np.zeros((3, 2), np.float32), np.ones((3, 1), np.float32))
    assert g.sample(50).actions.shape == (50, 1)
    g.clear()
    assert len(g) == 0
    with pytest.raises(RuntimeError, match="empty"):
        g.sample(1)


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


def test_storage_pickles_only_the_rows_in_use_and_grows_as_before():
    big = TransitionStorage(OBS, ACT, capacity=100_000)
    big.add(np.ones((10, 2), np.float32), np.ones((10, 1), np.float32), source=1)
    blob = pickle.dumps(big)
    assert len(blob) < 2_000, "10 rows, not 100k"
    back = pickle.loads(blob)
    assert back.capacity == 100_000 and len(back.actions) == 100_000 and len(back) == 10
    np.testing.assert_array_equal(back.get(back.order())[0], big.get(big.order())[0])
    for s in (big, back):
        s.add(np.full((3, 2), 7, np.float32), np.full((3, 1), 7, np.float32))
    np.testing.assert_array_equal(back.get(back.order())[1], big.get(big.order())[1])
    assert back.source_counts() == big.source_counts() == (3, 10)
    full = TransitionStorage(OBS, ACT, capacity=4)
    full.add(np.arange(12, dtype=np.float32).reshape(6, 2), np.arange(6, dtype=np.float32)[:, None])
    again = pickle.loads(pickle.dumps(full))
    assert again.pos == full.pos and again.get(again.order())[1][:, 0].tolist() == [2, 3, 4, 5]
