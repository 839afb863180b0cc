"""Demo files that ManiSkill's own tools wrote: its motion planner (env states only) and replay_trajectory (point clouds)."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from sb3_gasil.data.demos import DemoFormatError, load_demos
from sb3_gasil.data.native_obs import NativeLayout

pytestmark = pytest.mark.maniskill


def _run(args, cwd):
    res = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=600, cwd=cwd)
    assert res.returncode == 0, res.stderr[-3000:]


@pytest.fixture(scope="module")
def maniskill_files(tmp_path_factory):
    """One PickCube-v1 episode from ManiSkill's motion planner, and its replay with obs_mode='pointcloud'."""
    out = tmp_path_factory.mktemp("maniskill_demos")
    _run(["mani_skill.examples.motionplanning.panda.run", "-e", "PickCube-v1", "-n", "1", "--record-dir", str(out)], out)
    (planned,) = [p for p in out.rglob("*.h5")]
    _run(["mani_skill.trajectory.replay_trajectory", "--traj-path", str(planned), "-o", "pointcloud", "--save-traj",
          "--use-env-states", "-b", "physx_cpu"], out)
    (cloud,) = [p for p in out.rglob("*.pointcloud.*.h5")]
    return planned, cloud


def test_the_planner_file_holds_no_observations_and_the_error_says_how_to_convert(maniskill_files):
    planned, _ = maniskill_files
    with pytest.raises(DemoFormatError, match="convert-demos") as err:
        load_demos(planned, default_instance_id=0)
    assert str(planned) in str(err.value) and err.value.episode == 0 and err.value.key == "obs"


def test_replayed_point_clouds_load_in_the_project_layout_cut_at_the_first_success(maniskill_files):
    _, cloud = maniskill_files
    with h5py.File(cloud) as f:
        terminated = f["traj_0/terminated"][()]
        seg = f["traj_0/obs/pointcloud/segmentation"][()]
        raw_state_dim = sum(int(np.prod(f[f"traj_0/obs/{g}/{k}"].shape[1:])) for g in ("agent", "extra") for k in f[f"traj_0/obs/{g}"])
    first = int(np.flatnonzero(terminated)[0])
    assert terminated[first:].all() and first < len(terminated) - 1, "ManiSkill flags every step after the first success"
    part = int(np.unique(seg)[1])
    layout = NativeLayout(n_points=256, part_ids=((part,),), seed=3)
    (traj,) = list(load_demos(cloud, default_instance_id=0, native=layout))
    assert len(traj) == first + 1 and traj.is_success and not traj.truncated.any()
    assert traj.obs["xyz"].shape == (first + 2, 256, 3) and traj.obs["rgb"].dtype == np.uint8
    assert traj.obs["mask"].shape == (first + 2, 256, 1) and traj.obs["mask"].any()
    assert traj.obs["state"].shape == (first + 2, raw_state_dim) and np.isfinite(traj.obs["state"]).all()
    (again,) = list(load_demos(cloud, default_instance_id=0, native=layout))
    np.testing.assert_array_equal(traj.obs["xyz"], again.obs["xyz"])  # the draw is seeded
    (whole,) = list(load_demos(cloud, default_instance_id=0, native=layout, success_cut="whole"))
    assert len(whole) == len(terminated) and whole.terminated.sum() == 1 and whole.is_success
