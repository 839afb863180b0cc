import json
import shutil
import warnings

import h5py
import numpy as np
import pytest

from sb3_gasil.data.demos import DemoDataset, DemoFormatError, Trajectory, load_demos, save_demos

from .conftest import SMALL_CLOUD, make_env


def test_round_trip_keeps_everything(cloud_demos, cloud_demo_file):
    loaded = load_demos(cloud_demo_file)
    assert len(loaded) == len(cloud_demos)
    for a, b in zip(cloud_demos, loaded):
        assert a.instance_id == b.instance_id
        np.testing.assert_array_equal(a.actions, b.actions)
        for key in a.obs:
            np.testing.assert_array_equal(a.obs[key], b.obs[key])
            assert a.obs[key].dtype == b.obs[key].dtype
        assert b.is_success
    assert loaded.instance_ids == [0, 1, 2, 3]
    assert {k: len(v) for k, v in loaded.by_instance().items()} == {0: 2, 1: 2, 2: 2, 3: 2}
    meta = json.loads(cloud_demo_file.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == "GASIL-FastDrawer-v0"
    assert {"episode_id", "episode_seed", "reset_kwargs", "elapsed_steps", "success"} <= set(meta["episodes"][0])
    env = make_env(**SMALL_CLOUD)
    loaded.check_spaces(env.observation_space, env.action_space)


def test_state_round_trip(state_demo_file, state_demos):
    loaded = load_demos(state_demo_file)
    assert loaded.n_transitions == state_demos.n_transitions
    assert isinstance(loaded.trajectories[0].obs, np.ndarray)


def _corrupt(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)


@pytest.mark.parametrize(
    "mutate, match, key",
    [
        (lambda f: f["traj_1"].__delitem__("actions"), "expected key 'actions'", "actions"),
        (lambda f: f["traj_1"].__delitem__("terminated"), "expected key 'terminated'", "terminated"),
        (lambda f: f["traj_1"].__delitem__("obs"), "expected key 'obs'", "obs"),
        (
            lambda f: (f["traj_1"].__delitem__("truncated"), f["traj_1"].create_dataset("truncated", data=np.zeros(2, bool))),
            "expected shape",
            "truncated",
        ),
        (
            lambda f: _replace(f["traj_1"]["obs"], "xyz", lambda a: a[:-1]),
            "observations \\(T \\+ 1\\)",
            "obs/xyz",
        ),
        (
            lambda f: _replace(f["traj_1"], "actions", lambda a: np.concatenate([a, a[:, :1]], axis=1)),
            "expected action dimension 4",
            "actions",
        ),
        (lambda f: _replace(f["traj_1"], "actions", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 3, np.nan, a)), "finite", "actions"),
        (lambda f: _replace(f["traj_1"]["obs"], "xyz", lambda a: np.full_like(a, np.inf)), "finite", "obs/xyz"),
        (lambda f: f.__delitem__("traj_1"), "listed in the .json", "traj_1"),
    ],
)
def test_bad_files_name_file_episode_and_key(cloud_demo_file, mutate, match, key):
    _corrupt(cloud_demo_file, mutate)
    with pytest.raises(DemoFormatError, match=match) as err:
        load_demos(cloud_demo_file)
    assert err.value.key == key
    assert str(cloud_demo_file) in str(err.value)
    assert err.value.episode == 1
    assert "episode 1" in str(err.value)


def _replace(group, name, fn):
    data = fn(group[name][()])
    del group[name]
    group.create_dataset(name, data=data)


def test_json_faults(cloud_demo_file):
    meta_path = cloud_demo_file.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    meta["episodes"][2]["elapsed_steps"] = 999
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DemoFormatError, match="elapsed_steps") as err:
        load_demos(cloud_demo_file)
    assert err.value.episode == 2
    meta_path.write_text("{not json")
    with pytest.raises(DemoFormatError, match="valid JSON"):
        load_demos(cloud_demo_file)
    meta_path.unlink()
    with pytest.raises(FileNotFoundError, match="drawer.json"):
        load_demos(cloud_demo_file)


def test_missing_instance_id(cloud_demo_file):
    meta_path = cloud_demo_file.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    for ep in meta["episodes"]:
        del ep["instance_id"]
        ep["reset_kwargs"] = {}
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DemoFormatError, match="instance_id"):
        load_demos(cloud_demo_file)
    assert load_demos(cloud_demo_file, default_instance_id=0).instance_ids == [0]


def test_not_hdf5(tmp_path, cloud_demo_file):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"garbage")
    shutil.copy(cloud_demo_file.with_suffix(".json"), tmp_path / "bad.json")
    with pytest.raises(DemoFormatError, match="HDF5"):
        load_demos(bad)


def test_check_spaces_refuses_other_env(cloud_demos):
    env = make_env(obs_mode="pointcloud", n_points=64)
    with pytest.raises(DemoFormatError, match=r"expected per-step shape \(64, .*got \(96"):
        cloud_demos.check_spaces(env.observation_space, env.action_space)
    with pytest.raises(DemoFormatError, match="dict observations"):
        DemoDataset([t for t in _as_state(cloud_demos)]).check_spaces(env.observation_space, env.action_space)


def _as_state(ds):
    for t in ds:
        yield Trajectory(t.obs["state"], t.actions, t.terminated, t.truncated, t.success, t.instance_id, t.episode_id)


def test_dataset_refuses_mixed_action_dims(cloud_demos):
    t0, t1 = cloud_demos.trajectories[:2]
    odd = Trajectory(t1.obs, np.zeros((len(t1), 5), np.float32), t1.terminated, t1.truncated, t1.success, 1, episode_id=7)
    with pytest.raises(DemoFormatError, match="action dimension") as err:
        DemoDataset([t0, odd])
    assert err.value.episode == 7


def test_save_is_atomic(tmp_path, cloud_demos):
    path = save_demos(cloud_demos, tmp_path / "a" / "d.h5")
    assert sorted(p.name for p in path.parent.iterdir()) == ["d.h5", "d.json"]


def test_a_full_disk_while_saving_demos_leaves_no_file(tmp_path, state_demos, monkeypatch):
    import h5py

    from sb3_gasil.data.demos import save_demos as save

    path = save(state_demos, tmp_path / "demos.h5")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = h5py.Group.create_dataset
    calls = {"n": 0}

    def fill_up(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:
            raise OSError(28, "No space left on device")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", fill_up)
    with pytest.raises(OSError, match="No space left"):
        save(state_demos, path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before, "old pair intact, no partial file"
    calls["n"] = 0
    with pytest.raises(OSError):
        save(state_demos, tmp_path / "new.h5")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before)


def _flag_from(group, name, start):
    flags = group[name][()]
    flags[start:] = True
    _replace(group, name, lambda a: flags)


def test_maniskill_end_flags_cut_at_the_first_success_or_kept_whole(state_demo_file, state_demos):
    """ManiSkill flags terminated (and truncated past the time limit) on every step from the first success on."""
    t1 = list(state_demos)[1]
    first = len(t1) - 4
    _corrupt(state_demo_file, lambda f: (_flag_from(f["traj_1"], "terminated", first), _flag_from(f["traj_1"], "success", first),
                                         _flag_from(f["traj_1"], "truncated", first - 2)))
    cut = list(load_demos(state_demo_file))[1]
    assert len(cut) == first + 1 and cut.is_success and not cut.truncated.any()
    np.testing.assert_array_equal(cut.actions, t1.actions[: first + 1])
    np.testing.assert_array_equal(cut.obs, t1.obs[: first + 2])
    whole = list(load_demos(state_demo_file, success_cut="whole"))[1]
    assert len(whole) == len(t1) and whole.is_success and whole.terminated.sum() == 1 and not whole.truncated.any()
    with pytest.raises(ValueError, match="success_cut"):
        load_demos(state_demo_file, success_cut="last")


def test_a_success_lost_again_is_cut_at_its_first_step_and_refused_whole(state_demo_file, state_demos):
    """ManiSkill's replay flags a success at every step where it holds: an episode that starts in success and
    loses it (PickCube-v1's cube at its goal from the start) has flags that drop again."""
    t1 = list(state_demos)[1]

    def toggled(group):
        flags = np.zeros(len(group["actions"]), bool)
        flags[:3] = True
        flags[len(flags) - 2:] = True
        _replace(group, "terminated", lambda a: flags)
        _replace(group, "success", lambda a: flags)

    _corrupt(state_demo_file, lambda f: toggled(f["traj_1"]))
    cut = list(load_demos(state_demo_file))[1]
    assert len(cut) == 1 and cut.is_success and cut.terminated.tolist() == [True]
    np.testing.assert_array_equal(cut.obs, t1.obs[:2])
    with pytest.raises(DemoFormatError, match=r"ends before its last step \(at step 0") as err:
        load_demos(state_demo_file, success_cut="whole")
    assert err.value.episode == 1


def test_an_end_flag_that_does_not_hold_to_the_end_is_still_refused(state_demo_file):
    _corrupt(state_demo_file, lambda f: _replace(f["traj_1"], "terminated", lambda a: np.where(np.arange(len(a)) == 2, True, a)))
    with pytest.raises(DemoFormatError, match="ends before its last step") as err:
        load_demos(state_demo_file)
    assert err.value.episode == 1 and err.value.key == "terminated"


def _maniskill_failure_then_success(group, fail_step, success_from):
    """ManiSkill's flags on an episode that fails for one step, goes on, and succeeds later: terminated at
    ``fail_step`` alone without success, then terminated and success from ``success_from`` on."""
    n = len(group["actions"])
    terminated = np.zeros(n, bool)
    terminated[fail_step] = True
    terminated[success_from:] = True
    success = np.zeros(n, bool)
    success[success_from:] = True
    _replace(group, "terminated", lambda a: terminated)
    _replace(group, "success", lambda a: success)


def test_a_failure_flagged_then_gone_on_past_is_refused_naming_it_and_how_to_skip(state_demo_file):
    _corrupt(state_demo_file, lambda f: _maniskill_failure_then_success(f["traj_1"], 2, len(f["traj_1/actions"]) - 3))
    for cut in ("first", "whole"):
        with pytest.raises(DemoFormatError, match=r"terminated at step 2 without success \(ManiSkill's terminated "
                           r"is success or fail.*on_bad_episode='skip'.*--on-bad-episode skip") as err:
            load_demos(state_demo_file, success_cut=cut)
        assert err.value.episode == 1 and err.value.key == "terminated"


def test_bad_episodes_are_skipped_on_the_users_word_and_named(state_demo_file, state_demos):
    def spoil(f):
        _maniskill_failure_then_success(f["traj_1"], 2, len(f["traj_1/actions"]) - 3)
        _replace(f["traj_4"], "actions", lambda a: np.where(np.arange(len(a))[:, None] == 1, np.nan, a))

    _corrupt(state_demo_file, spoil)
    with pytest.warns(UserWarning, match=r"skipped 2 of 8 episodes \(on_bad_episode='skip'\): episode 1 \(terminated\)"
                      r": .*; episode 4 \(actions\): expected finite values"):
        loaded = load_demos(state_demo_file, on_bad_episode="skip")
    assert [t.episode_id for t in loaded] == [0, 2, 3, 5, 6, 7]
    assert [(s["episode_id"], s["key"]) for s in loaded.skipped] == [(1, "terminated"), (4, "actions")]
    for kept, original in zip(loaded, [t for i, t in enumerate(state_demos) if i not in (1, 4)]):
        np.testing.assert_array_equal(kept.actions, original.actions)
    with pytest.raises(ValueError, match="on_bad_episode: expected one of"):
        load_demos(state_demo_file, on_bad_episode="ignore")


def test_skip_still_refuses_a_file_with_no_good_episode_or_a_fault_of_the_file(state_demo_file):
    meta_path = state_demo_file.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    _corrupt(state_demo_file, lambda f: [_replace(f[f"traj_{e['episode_id']}"], "actions",
                                                  lambda a: np.full_like(a, np.nan)) for e in meta["episodes"]])
    with pytest.raises(DemoFormatError, match="every episode is bad"):
        load_demos(state_demo_file, on_bad_episode="skip")
    meta_path.write_text("{")
    with pytest.raises(DemoFormatError, match="expected valid JSON"):
        load_demos(state_demo_file, on_bad_episode="skip")


def test_demos_longer_than_the_time_limit_load_with_a_warning_naming_lengths_and_limit(state_demo_file):
    meta_path = state_demo_file.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    lengths = [ep["elapsed_steps"] for ep in meta["episodes"]]
    limit = sorted(lengths)[len(lengths) // 2]  # about half the episodes are longer
    meta["env_info"]["max_episode_steps"] = limit
    meta_path.write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match=rf"longer than the env's time limit of {limit} steps \(the file's env_info") as w:
        demos = load_demos(state_demo_file)
    (message,) = [str(x.message) for x in w if "time limit" in str(x.message)]
    longer = [t for t in demos if len(t) > limit]
    assert longer and f"{len(longer)} of {len(demos)} demos" in message
    for traj in longer:
        assert f"episode {traj.episode_id}: {len(traj)}" in message
    assert len(demos) == len(lengths)  # kept, only warned about
    with pytest.warns(UserWarning, match=r"time limit of 3 steps \(max_episode_steps\)"):
        load_demos(state_demo_file, max_episode_steps=3)  # the training env's limit wins over the file's
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*time limit", category=UserWarning)
        load_demos(state_demo_file, max_episode_steps=max(lengths))


def test_a_single_task_file_without_instance_ids_loads_as_instance_0(state_demo_file):
    meta_path = state_demo_file.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    for ep in meta["episodes"]:
        del ep["instance_id"]
        ep["reset_kwargs"] = {"seed": ep["episode_seed"], "options": None}
    meta["env_info"] = {"env_id": "Pendulum-v1"}  # a gymnasium task: no category of instances
    meta_path.write_text(json.dumps(meta))
    assert load_demos(state_demo_file).instance_ids == [0]
    assert load_demos(state_demo_file, default_instance_id=5).instance_ids == [5]
    meta["env_info"] = {"env_id": "GASIL-FastDrawer-v0"}  # a category: which instance is not for the loader to guess
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DemoFormatError, match="instance_id"):
        load_demos(state_demo_file)


def test_execution_noise_steps_the_label_plus_seeded_noise_and_keeps_the_label():
    from sb3_gasil.data.demos import record_expert_demos
    from tests.conftest import SMALL_STATE, make_env

    env = make_env(**SMALL_STATE)
    ids = env.unwrapped.instance_ids("train")[:2]
    clean = record_expert_demos(env, 2, seed=5, instance_ids=ids)
    again = record_expert_demos(env, 2, seed=5, instance_ids=ids, execution_noise=0.0)
    for a, b in zip(again.trajectories, clean.trajectories):
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.obs, b.obs)
    sigma = np.array([0.3, 0.3, 0.3, 0.0], np.float32)
    noisy = record_expert_demos(env, 2, seed=5, instance_ids=ids, execution_noise=sigma)
    assert len(noisy) == 4
    for traj in noisy:
        # the same episode again from its seed, stepped with label + the episode's noise, gives the recorded states
        seed = traj.extra["episode_seed"]
        obs, _ = env.reset(seed=seed, options={"instance_id": traj.instance_id})
        rng = np.random.default_rng(seed)
        executed = []
        for t, label in enumerate(traj.actions):
            np.testing.assert_allclose(obs, traj.obs[t], atol=1e-6)
            executed.append(np.clip(label + rng.normal(size=label.shape) * sigma, -1, 1))
            obs, *_ = env.step(executed[-1].astype(np.float32))
        executed = np.array(executed)
        np.testing.assert_array_equal(executed[:, 3], traj.actions[:, 3])  # a dimension with no noise steps the label
        assert np.abs(executed[:, :3] - traj.actions[:, :3]).mean() > 0.05, "the labels are not the noisy steps"


@pytest.mark.parametrize("noise", [-0.1, [0.1, 0.1], float("nan"), [[0.1]]])
def test_bad_execution_noise_is_refused(noise):
    from sb3_gasil.data.demos import record_expert_demos
    from tests.conftest import SMALL_STATE, make_env

    with pytest.raises(ValueError, match="execution_noise"):
        record_expert_demos(make_env(**SMALL_STATE), 1, execution_noise=noise)
