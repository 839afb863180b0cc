import pickle

import numpy as np
import pytest
from scipy import stats

from sb3_gasil import buffers
from sb3_gasil.buffers.expert import ExpertBuffer, GeneratedBuffer, InstanceBalancedExpertBuffer
from sb3_gasil.buffers.storage import TransitionStorage
from sb3_gasil.data.demos import DemoDataset, Trajectory

from .helpers import ACT, OBS


def _traj(iid, length, tag=0.0, episode_id=0):
    obs = np.stack([np.full(length + 1, float(iid)), np.arange(length + 1) + tag], axis=1).astype(np.float32)
    term = np.zeros(length, bool)
    term[-1] = True
    return Trajectory(obs, np.zeros((length, 1), np.float32), term, np.zeros(length, bool), term.copy(), iid, episode_id)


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


def test_old_import_path_and_pickles_that_name_it_still_load():
    assert all(getattr(buffers, c.__name__) is c for c in (ExpertBuffer, InstanceBalancedExpertBuffer, GeneratedBuffer, TransitionStorage))
    blob = pickle.dumps(ExpertBuffer(OBS, ACT, capacity=4, demos=DemoDataset([_traj(0, 3)])), protocol=2)  # b"module\nname\n"
    for new, name in ((b"sb3_gasil.buffers.expert", b"ExpertBuffer"), (b"sb3_gasil.buffers.storage", b"TransitionStorage")):
        blob = blob.replace(new + b"\n" + name + b"\n", b"sb3_gasil.buffers\n" + name + b"\n")
    again = pickle.loads(blob)
    assert blob.count(b"sb3_gasil.buffers\n") == 2 and type(again) is ExpertBuffer and len(again) == 3
