"""NativeLayout on a small file in ManiSkill's nested layout: the balanced draw by default, the area draw on request."""

import h5py
import numpy as np
import pytest

from sb3_gasil.common.point_sampling import balanced_counts, mask_minimum
from sb3_gasil.data.native_obs import NativeLayout

GROUND, HANDLE, DRAWER = 1, 7, 8


@pytest.fixture()
def native_obs(tmp_path):
    """Three frames of 4000 camera points: 6 to 40 on a handle, 400 on its drawer, 1000 on the ground, some empty."""
    rng = np.random.default_rng(0)
    frames, n = 3, 4000
    seg = np.full((frames, n), 3)
    xyzw = np.concatenate([rng.normal(size=(frames, n, 3)), np.ones((frames, n, 1))], axis=2).astype(np.float32)
    for t, n_handle in enumerate((6, 20, 40)):
        seg[t, :1000] = GROUND
        seg[t, 1000:1400] = DRAWER
        seg[t, 1400:1400 + n_handle] = HANDLE
        xyzw[t, 3800:, 3] = 0  # empty pixels
        rng.shuffle(seg[t])
    path = tmp_path / "native.h5"
    with h5py.File(path, "w") as f:
        obs = f.create_group("obs")
        obs.create_dataset("agent/qpos", data=np.zeros((frames, 9), np.float32))
        obs.create_dataset("pointcloud/xyzw", data=xyzw)
        obs.create_dataset("pointcloud/rgb", data=np.zeros((frames, n, 3), np.uint8))
        obs.create_dataset("pointcloud/segmentation", data=seg[..., None])
    return path, seg, xyzw[..., 3] > 0


@pytest.mark.parametrize("n_points", [256, 1200])
def test_the_balanced_draw_is_the_default_and_gives_each_mask_its_share(native_obs, n_points):
    path, seg, valid = native_obs
    layout = NativeLayout(n_points=n_points, part_ids=((DRAWER,), (HANDLE,)), exclude_ids=(GROUND,), seed=2)
    assert layout.sampling == "balanced"
    with h5py.File(path) as f:
        out = layout.read(f["obs"], str(path), 0)
        again = layout.read(f["obs"], str(path), 0)
    np.testing.assert_array_equal(out["xyz"], again["xyz"])  # seeded by (seed, episode, frame)
    for t in range(3):
        keep = valid[t] & (seg[t] != GROUND)
        sizes = [int((keep & (seg[t] == DRAWER)).sum()), int((keep & (seg[t] == HANDLE)).sum())]
        expected = balanced_counts(sizes, int(keep.sum()) - sum(sizes), n_points)
        np.testing.assert_array_equal(out["mask"][t].sum(axis=0), expected[:2])
        assert out["mask"][t, :, 1].sum() >= min(sizes[1], mask_minimum(n_points))
        assert len(np.unique(out["xyz"][t], axis=0)) == n_points, "no point twice"


def test_the_area_draw_is_the_earlier_uniform_one(native_obs):
    path, seg, valid = native_obs
    layout = NativeLayout(n_points=256, part_ids=((DRAWER,), (HANDLE,)), exclude_ids=(GROUND,), seed=2, sampling="area")
    with h5py.File(path) as f:
        out = layout.read(f["obs"], str(path), 0)
        xyzw = f["obs/pointcloud/xyzw"][()]
    for t in range(3):
        keep = np.flatnonzero(valid[t] & (seg[t] != GROUND))
        idx = np.random.default_rng([2, 0, t]).choice(keep, 256, replace=False)
        np.testing.assert_array_equal(out["xyz"][t], xyzw[t, idx, :3])
    with pytest.raises(ValueError, match="sampling"):
        NativeLayout(sampling="even")


def test_the_tcp_origin_moves_each_frame_by_its_tcp_and_needs_one(native_obs):
    path, _, _ = native_obs
    world = NativeLayout(n_points=256, part_ids=((DRAWER,), (HANDLE,)), exclude_ids=(GROUND,), seed=2)
    tcp = NativeLayout(n_points=256, part_ids=((DRAWER,), (HANDLE,)), exclude_ids=(GROUND,), seed=2, origin="tcp")
    with h5py.File(path, "r+") as f:
        with pytest.raises(Exception, match="obs/extra/tcp_pose"):
            tcp.read(f["obs"], str(path), 0)
        pose = np.zeros((3, 7), np.float32)
        pose[:, :3] = [[0.1, 0.2, 0.3], [0.0, -0.5, 1.0], [2.0, 0.0, 0.0]]
        pose[:, 3] = 1.0
        f["obs"].create_dataset("extra/tcp_pose", data=pose)
        a, b = world.read(f["obs"], str(path), 0), tcp.read(f["obs"], str(path), 0)
        del f["obs/extra/tcp_pose"]
        f["obs"].create_dataset("extra/tcp_pose", data=pose[:2])
        with pytest.raises(Exception, match=r"obs/extra/tcp_pose.*expected 3 frames|expected 3 frames.*obs/extra/tcp_pose"):
            tcp.read(f["obs"], str(path), 0)
    np.testing.assert_allclose(b["xyz"], a["xyz"] - pose[:, None, :3], atol=1e-6)
    np.testing.assert_array_equal(b["mask"], a["mask"])
    with pytest.raises(ValueError, match="origin"):
        NativeLayout(origin="hand")


def test_without_velocities_the_state_leaves_out_agent_qvel(native_obs):
    path, _, _ = native_obs
    with h5py.File(path, "r+") as f:
        f["obs"].create_dataset("agent/qvel", data=np.full((3, 9), 7.0, np.float32))
        full = NativeLayout(n_points=64).read(f["obs"], str(path), 0)["state"]
        short = NativeLayout(n_points=64, velocities=False).read(f["obs"], str(path), 0)["state"]
    assert full.shape == (3, 18) and short.shape == (3, 9)
    np.testing.assert_array_equal(short, np.zeros((3, 9)))  # qpos only
    assert (full == 7.0).sum() == 27
