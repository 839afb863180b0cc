"""convert_demos: a trajectory file of env states (ManiSkill's RecordEpisode) replayed into the project's layout."""

import json

import h5py
import numpy as np
import pytest

from sb3_gasil.data.demos import DemoFormatError, load_demos
from sb3_gasil.data.maniskill import convert_demos
from sb3_gasil.envs.maniskill.recording import record_demos
from sb3_gasil.experiments.cli import main

pytestmark = pytest.mark.maniskill
TASK = "GASIL-OpenCabinetDrawer-v0"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Expert episodes with point clouds, and the same file with its observations removed (states and actions only)."""
    out = tmp_path_factory.mktemp("conversion")
    full = out / "drawer.h5"
    stats = record_demos(TASK, full, 1, instance_ids=[0, 44], n_points=256, robot="panda_fixed")  # the cases' robot
    assert stats["episodes"] == 2
    states_only = out / "drawer_states.h5"
    states_only.write_bytes(full.read_bytes())
    states_only.with_suffix(".json").write_text(full.with_suffix(".json").read_text())
    with h5py.File(states_only, "r+") as f:
        for name in f:
            del f[name]["obs"]
    return full, states_only


def _nearest(a, b):
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min(axis=1)


def test_converted_states_give_the_recorded_observations(recorded, tmp_path):
    full, states_only = recorded
    with pytest.raises(DemoFormatError, match="convert-demos"):
        load_demos(states_only)
    out = convert_demos(states_only, tmp_path / "converted.h5", n_points=256)
    converted, original = load_demos(out).trajectories, load_demos(full).trajectories
    assert [t.instance_id for t in converted] == [0, 44]
    for conv, orig in zip(converted, original):
        assert len(conv) == len(orig) and conv.is_success
        np.testing.assert_array_equal(conv.actions, orig.actions)
        np.testing.assert_allclose(conv.obs["state"], orig.obs["state"], atol=1e-5)
        # Both draw from one mesh pool moved by the same poses, so about N / pool of the points coincide exactly;
        # the drawer has moved by the end, and a wrong state would put its part's points elsewhere.
        for t in (0, len(orig)):
            exact = _nearest(conv.obs["xyz"][t], orig.obs["xyz"][t]) < 1e-4
            assert exact.mean() > 0.1
            part = conv.obs["mask"][t][:, 0].astype(bool)
            assert exact[part].mean() > 0.1
        assert conv.obs["mask"].any(axis=(0, 1)).all()


def test_the_cli_converts_and_refuses_a_file_without_states(recorded, tmp_path, capsys):
    full, states_only = recorded
    assert main(["convert-demos", str(states_only), "--out", str(tmp_path / "c.h5"), "--n-points", "128"]) == 0
    assert "2 episodes" in capsys.readouterr().out and len(load_demos(tmp_path / "c.h5")) == 2
    bare = tmp_path / "bare.h5"
    bare.write_bytes(states_only.read_bytes())
    bare.with_suffix(".json").write_text(states_only.with_suffix(".json").read_text())
    with h5py.File(bare, "r+") as f:
        del f["traj_0"]["env_states"]
    with pytest.raises(DemoFormatError, match="env states") as err:
        convert_demos(bare, tmp_path / "never.h5", n_points=64)
    assert err.value.episode == 0 and not (tmp_path / "never.h5").exists()


def test_the_file_robot_is_replayed_and_a_file_naming_none_is_refused_on_another(recorded, tmp_path):
    full, states_only = recorded
    meta = json.loads(states_only.with_suffix(".json").read_text())
    assert meta["env_info"]["env_kwargs"]["robot"] == "panda_fixed", "record_demos names the robot"
    # as a file written before the mobile robots became the default: no robot named
    del meta["env_info"]["env_kwargs"]["robot"]
    old = tmp_path / "old.h5"
    old.write_bytes(states_only.read_bytes())
    old.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(DemoFormatError, match=r"expected actions of dimension 12, got shape \(\d+, 7\) .*'fetch'") as err:
        convert_demos(old, tmp_path / "never.h5", n_points=64)
    assert err.value.episode == 0 and not (tmp_path / "never.h5").exists()
    out = convert_demos(old, tmp_path / "old_converted.h5", n_points=64, robot="panda_fixed")
    assert len(load_demos(out)) == 2
