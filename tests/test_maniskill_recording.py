"""Demonstrations of the SAPIEN tasks through ManiSkill's RecordEpisode, and back through load_demos, on every task
and robot."""

import json

import h5py
import numpy as np
import pytest

from sb3_gasil.data.demos import load_demos
from sb3_gasil.envs.maniskill.recording import record_demos
from sb3_gasil.experiments.cli import main

pytestmark = pytest.mark.maniskill
# per task: an instance its experts solve on both robots, and the action size on the mobile robot / the fixed Panda(s)
CASES = {
    "GASIL-OpenCabinetDrawer-v0": (3, {"mobile": 12, "panda_fixed": 7}),
    "GASIL-OpenCabinetDoor-v0": (1, {"mobile": 12, "panda_fixed": 7}),
    "GASIL-PushChair-v0": (0, {"mobile": 11, "panda_fixed": 8}),
    "GASIL-MoveBucket-v0": (2, {"mobile": 11, "panda_fixed": 8}),
}
MOBILE = {"GASIL-OpenCabinetDrawer-v0": "fetch", "GASIL-OpenCabinetDoor-v0": "fetch",
          "GASIL-PushChair-v0": "mobile_dual_panda", "GASIL-MoveBucket-v0": "mobile_dual_panda"}


def test_demos_subcommand_records_point_clouds_with_record_episode(tmp_path, capsys):
    out = tmp_path / "drawer.h5"
    rc = main(["demos", "--env", "GASIL-OpenCabinetDrawer-v0", "--episodes-per-instance", "1", "--instances", "0", "1",
               "--out", str(out), "--env-kwargs", "n_points=128", "robot=panda_fixed"])
    assert rc == 0 and "with RecordEpisode" in capsys.readouterr().out
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == "GASIL-OpenCabinetDrawer-v0" and meta["source_type"] == "scripted_expert"
    assert meta["env_info"]["env_kwargs"]["robot"] == "panda_fixed"
    assert [e["reset_kwargs"]["options"]["instance_id"] for e in meta["episodes"]] == [0, 1]
    assert all(e["success"] for e in meta["episodes"])
    with h5py.File(out, "r") as f:
        assert set(f["traj_0"]["obs"]) == {"xyz", "rgb", "mask", "state"}
        assert "env_states" in f["traj_0"], "env states are kept, so ManiSkill's tools can replay the episode"
    demos = load_demos(out)
    assert demos.instance_ids == [0, 1] and len(demos) == 2
    traj = demos.trajectories[0]
    assert traj.obs["xyz"].shape == (len(traj) + 1, 128, 3) and traj.actions.shape == (len(traj), 7)
    assert traj.success[-1] and traj.terminated[-1]
    assert np.all(traj.obs["mask"].sum(axis=(0, 1)) > 0)


@pytest.mark.parametrize("robot", ["mobile", "panda_fixed"])
@pytest.mark.parametrize("task", list(CASES))
def test_demos_subcommand_works_on_every_task_and_robot(tmp_path, capsys, task, robot):
    """One episode at the smallest size through ``sb3-gasil demos`` and back; ``mobile`` is the default, not passed."""
    iid, action_dims = CASES[task]
    out = tmp_path / "demo.h5"
    kwargs = ["n_points=16"] + ([] if robot == "mobile" else [f"robot={robot}"])
    assert main(["demos", "--env", task, "--episodes-per-instance", "1", "--instances", str(iid), "--out", str(out),
                 "--env-kwargs", *kwargs]) == 0
    capsys.readouterr()
    meta = json.loads(out.with_suffix(".json").read_text())
    # the file names the robot it was made with, so a later default cannot change what it means
    assert meta["env_info"]["env_kwargs"]["robot"] == (MOBILE[task] if robot == "mobile" else robot)
    demos = load_demos(out)
    assert demos.instance_ids == [iid]
    traj = demos.trajectories[0]
    assert traj.actions.shape == (len(traj), action_dims[robot]) and traj.obs["xyz"].shape[1:] == (16, 3)
    assert traj.success[-1] and traj.terminated[-1]


def test_failed_episodes_are_not_kept(tmp_path):
    # a step limit too short for the expert: every attempt fails and nothing is written
    stats = record_demos("GASIL-MoveBucket-v0", tmp_path / "bucket.h5", 1, instance_ids=[0], n_points=64,
                         max_attempts_per_episode=2, max_episode_steps=5)
    assert stats["episodes"] == 0 and stats["attempts"] == 2 and stats["per_instance"] == {0: (0, 2)}
    meta = json.loads((tmp_path / "bucket.json").read_text())
    assert meta["episodes"] == []


def test_bad_output_path_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"\.h5"):
        record_demos("GASIL-OpenCabinetDrawer-v0", tmp_path / "drawer.hdf", 1)
