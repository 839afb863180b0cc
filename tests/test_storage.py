import pickle

import numpy as np
import pytest
from gymnasium import spaces

from sb3_gasil.buffers.storage import XYZ_MAX_ERROR_M, PointCloudCodec, TransitionStorage

from .helpers import ACT, LAYOUT, OBS, cloud_obs


def test_codec_round_trip_bounds(rng):
    codec = PointCloudCodec(LAYOUT.space())
    obs = cloud_obs(rng, 64, scale=7.9)
    back = codec.decode(codec.encode(obs))
    err = np.abs(back["xyz"] - obs["xyz"]).max()
    assert err <= XYZ_MAX_ERROR_M + 1e-7 and XYZ_MAX_ERROR_M <= 0.5e-3
    assert err > 0.25 * XYZ_MAX_ERROR_M  # the bound is tight, not vacuous
    np.testing.assert_array_equal(back["rgb"], obs["rgb"])
    np.testing.assert_array_equal(back["mask"], obs["mask"])
    np.testing.assert_array_equal(back["state"], obs["state"])
    assert back["xyz"].dtype == np.float32 and back["mask"].shape == (64, 50, 2)


def test_codec_clips_far_points_with_one_warning_and_counts_them(rng):
    from sb3_gasil.buffers.storage import XYZ_LIMIT_M

    codec = PointCloudCodec(LAYOUT.space())
    obs = cloud_obs(rng, 2)
    obs["xyz"][1, 3, 0], obs["xyz"][0, 5, 2] = 9.0, -8.05
    with pytest.warns(UserWarning, match=r"observation key 'xyz': coordinates up to 9.00 m, beyond the \+-8.00 m"):
        back = codec.decode(codec.encode(obs))
    assert back["xyz"][1, 3, 0] == pytest.approx(XYZ_LIMIT_M) and back["xyz"][0, 5, 2] == pytest.approx(-XYZ_LIMIT_M)
    near = np.abs(obs["xyz"]) <= XYZ_LIMIT_M
    assert np.abs(back["xyz"][near] - obs["xyz"][near]).max() <= XYZ_MAX_ERROR_M + 1e-7
    assert codec.clipped == 2
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        codec.encode(obs)  # once per codec
    assert codec.clipped == 4
    obs["xyz"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="'xyz': expected finite coordinates"):
        codec.encode(obs)


def test_transition_storage_is_compact_for_pointclouds(rng):
    s = TransitionStorage(LAYOUT.space(), spaces.Box(-1, 1, (4,), np.float32), 10)
    assert s.obs["xyz"].dtype == np.int16
    obs = cloud_obs(rng, 3)
    s.add(obs, np.zeros((3, 4), np.float32))
    back, _ = s.get(s.order())
    assert np.abs(back["xyz"] - obs["xyz"]).max() <= XYZ_MAX_ERROR_M + 1e-7


def test_storage_fifo_replacement_order():
    s = TransitionStorage(OBS, ACT, capacity=5)
    for i in range(7):
        s.add(np.array([[i, 0]], np.float32), np.array([[i]], np.float32), source=i % 2)
    obs, acts = s.get(s.order())
    assert acts[:, 0].tolist() == [2, 3, 4, 5, 6]
    s.add(np.arange(24, dtype=np.float32).reshape(12, 2), np.arange(12, dtype=np.float32)[:, None])
    assert s.get(s.order())[1][:, 0].tolist() == [7, 8, 9, 10, 11]
    assert len(s) == 5 and s.added_total == 19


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
