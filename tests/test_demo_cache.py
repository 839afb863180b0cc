"""DemoCache: a recording is read back bit for bit, keyed by its settings and the code, and a damaged entry is
recorded again; a run on cached demos is the run on fresh ones."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

import sb3_gasil.data.cache as demo_cache
from sb3_gasil.data.cache import DemoCache
from sb3_gasil.data.demos import record_expert_demos
from sb3_gasil.envs import make
from sb3_gasil.experiments.zoo import ExperimentConfig

TINY = {
    "env_kwargs": {"obs_mode": "state", "n_train": 3, "n_heldout": 1},
    "n_envs": 2, "n_timesteps": 300, "policy": "MlpPolicy", "method": "IV",
    "demos": {"episodes_per_instance": 2},
    "hyperparams": {"learning_starts": 100, "batch_size": 16, "disc_batch_size": 16, "buffer_size": 1000,
                    "train_freq": 2, "gradient_steps": 1},
}


def _same(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.instance_id == y.instance_id and x.extra["episode_seed"] == y.extra["episode_seed"]
        for name in ("actions", "terminated", "truncated", "success"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name))
        xo, yo = (x.obs, y.obs) if isinstance(x.obs, dict) else ({"obs": x.obs}, {"obs": y.obs})
        assert set(xo) == set(yo)
        for key in xo:
            assert xo[key].dtype == yo[key].dtype, key
            np.testing.assert_array_equal(xo[key], yo[key])


class _Recorder:
    def __init__(self, env, seed: int = 3):
        self.env, self.seed, self.calls = env, seed, 0

    def __call__(self):
        self.calls += 1
        return record_expert_demos(self.env, 1, seed=self.seed)


@pytest.mark.parametrize("obs_mode", ["state", "pointcloud"])
def test_a_hit_reads_back_what_was_recorded_and_records_nothing(tmp_path, obs_mode):
    env = make("GASIL-FastDrawer-v0", obs_mode=obs_mode, n_train=3, n_heldout=1)
    fresh = record_expert_demos(env, 1, seed=3)
    cache, record = DemoCache(tmp_path / "cache"), _Recorder(env)
    settings = {"env": "GASIL-FastDrawer-v0", "obs_mode": obs_mode, "seed": 3}
    first = cache.get_or_record(settings, record, env_info={"env_id": "GASIL-FastDrawer-v0"})
    again = cache.get_or_record(settings, record)
    assert record.calls == 1, "the second call is a hit"
    assert first.cache_path == again.cache_path == cache.path(settings) and cache.path(settings).is_file()
    _same(first, fresh)
    _same(again, fresh)
    assert first.env_info["env_id"] == "GASIL-FastDrawer-v0" and first.env_info["demo_cache"]["settings"] == settings


def test_the_key_follows_the_settings_and_the_code(tmp_path, monkeypatch):
    cache = DemoCache(tmp_path)
    base = {"env_id": "x", "seed": 1, "env_kwargs": {"a": 1, "b": [1, 2]}}
    assert cache.key(base) == cache.key({"env_kwargs": {"b": [1, 2], "a": 1}, "seed": 1, "env_id": "x"}), "order-free"
    assert cache.key(base) != cache.key({**base, "seed": 2})
    assert cache.key(base) != cache.key({**base, "env_kwargs": {"a": 1, "b": [1, 3]}})
    before = cache.key(base)
    monkeypatch.setattr(demo_cache, "code_fingerprint", lambda: "an edited expert")
    assert cache.key(base) != before, "edited code records afresh"
    with pytest.raises(TypeError, match="settings must be JSON values"):
        cache.key({"seed": object()})


def test_the_code_of_a_recording_is_the_recorder_the_envs_and_what_they_import_not_the_learners():
    names = {str(p.relative_to(demo_cache.Path(demo_cache.__file__).parent.parent)) for p in demo_cache.recording_sources()}
    for needed in ("data/demos.py", "common/rollout.py", "common/point_sampling.py", "common/obs.py", "envs/fast_drawer/experts.py",
                   "envs/maniskill/pointcloud.py", "envs/maniskill/mesh_sampling.py", "envs/maniskill/experts.py"):
        assert needed in names, needed
    for learner in ("algorithms/gail_sac.py", "algorithms/bc.py", "algorithms/sacfd.py", "experiments/zoo.py",
                    "policies/shared_encoder.py", "data/cache.py", "buffers/storage.py"):
        assert learner not in names, learner


def test_a_damaged_entry_is_named_and_recorded_again(tmp_path):
    env = make("GASIL-FastDrawer-v0", obs_mode="state", n_train=3, n_heldout=1)
    cache, record = DemoCache(tmp_path), _Recorder(env)
    settings = {"seed": 3}
    cache.get_or_record(settings, record)
    path = cache.path(settings)
    path.write_bytes(b"not an hdf5 file")
    with pytest.warns(UserWarning, match=rf"{path.name} could not be read .*recording the demos again"):
        again = cache.get_or_record(settings, record)
    assert record.calls == 2
    _same(again, record_expert_demos(env, 1, seed=3))
    assert not list(tmp_path.glob("*.partial")), "no half entry left"
    cache.get_or_record(settings, record)
    assert record.calls == 2, "the rewritten entry is whole"


def test_a_config_run_on_cached_demos_is_the_run_on_fresh_ones(tmp_path, monkeypatch):
    config = ExperimentConfig.from_mapping("GASIL-FastDrawer-v0", TINY, source="tiny")

    def train(demos):
        model = config.build_model(seed=0, demos=demos, verbose=0)
        model.learn(config.budget)
        return model.policy.state_dict()

    fresh = config.record_demos(seed=11)
    stored = config.record_demos(seed=11, cache=tmp_path)  # a miss: recorded, stored, read back
    import sb3_gasil.data.demos as demos_module

    def refuse(*args, **kwargs):
        raise AssertionError("a hit must not record")

    monkeypatch.setattr(demos_module, "record_expert_demos", refuse)
    hit = config.record_demos(seed=11, cache=tmp_path)
    _same(hit, fresh)
    _same(stored, fresh)
    with pytest.raises(AssertionError, match="must not record"):
        config.record_demos(seed=12, cache=tmp_path)  # another seed is another entry
    with pytest.raises(AssertionError, match="must not record"):
        config.replace(demos={"episodes_per_instance": 3}).record_demos(seed=11, cache=tmp_path)
    monkeypatch.undo()
    a, b = train(fresh), train(hit)
    assert a.keys() == b.keys()
    for key in a:
        assert th.equal(a[key], b[key]), key
