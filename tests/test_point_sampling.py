"""The part-balanced rule: the authors' numbers at 1200 points, its minimum and share at other sizes, short
supplies, and seeded draws that follow it (numpy and torch)."""

import numpy as np
import pytest
import torch

from sb3_gasil.common.point_sampling import (
    balanced_choice,
    balanced_counts,
    balanced_indices,
    check_sampling,
    mask_minimum,
    mask_share,
    proportional_counts,
)


def test_the_authors_numbers_and_other_sizes():
    assert (mask_share(1200), mask_minimum(1200)) == (800, 50)
    assert (mask_share(256), mask_minimum(256)) == (171, 11)
    assert mask_minimum(64) == 3 and mask_share(3) == 2


def test_large_masks_share_800_of_1200_minimum_first_then_by_size():
    counts = balanced_counts([1000, 3000], 10_000, 1200)
    # 50 each, the other 700 in proportion 1:3
    np.testing.assert_array_equal(counts, [50 + 175, 50 + 525, 400])
    # a mask of 20 points gives all of them; the rest of the 800 go to the other mask
    np.testing.assert_array_equal(balanced_counts([20, 5000], 10_000, 1200), [20, 780, 400])
    # a mask larger than its share is never asked for more than it holds
    np.testing.assert_array_equal(balanced_counts([60, 70], 10_000, 1200), [60, 70, 1070])


def test_areas_have_no_cap_and_a_surface_of_area_zero_gets_nothing():
    counts = balanced_counts([0.01, 0.5], 3.0, 256, finite=False)
    assert counts.sum() == 256 and counts[2] == 256 - 171 and counts[0] >= 11
    assert counts[0] == 11 + round(149 * 0.01 / 0.51)
    np.testing.assert_array_equal(balanced_counts([0.0, 0.5], 3.0, 256, finite=False), [0, 171, 85])


def test_short_supplies():
    # too few other points: the masks make up the difference, in proportion to their sizes
    np.testing.assert_array_equal(balanced_counts([500, 1500], 100, 1200), [50 + 175 + 75, 50 + 525 + 225, 100])
    # fewer candidates than N: every one once
    np.testing.assert_array_equal(balanced_counts([10, 10], 5, 1200), [10, 10, 5])
    # more masks than N has minima for
    assert balanced_counts([5, 5, 5], 0, 2).sum() == 2
    with pytest.raises(ValueError, match="expected sizes >= 0"):
        balanced_counts([-1], 3, 10)


def test_proportional_counts_fill_and_share_again():
    np.testing.assert_array_equal(proportional_counts([1, 1, 1], 10, [100, 100, 100]), [4, 3, 3])
    np.testing.assert_array_equal(proportional_counts([1, 9], 10, [100, 2]), [8, 2])
    np.testing.assert_array_equal(proportional_counts([1, 1], 10, [3, 2]), [3, 2])


@pytest.mark.parametrize("n_points", [256, 1200])
def test_draws_follow_the_rule_without_repeats_and_are_seeded(n_points):
    groups = np.repeat([0, 1, 2], [7, 300, 4000])  # a small handle, its drawer, everything else
    np.random.default_rng(0).shuffle(groups)
    expected = balanced_counts([7, 300], 4000, n_points)
    idx = balanced_choice(groups, 2, n_points, np.random.default_rng(1))
    assert len(idx) == n_points == len(set(idx.tolist()))
    np.testing.assert_array_equal(np.bincount(groups[idx], minlength=3), expected)
    assert np.bincount(groups[idx])[0] == 7, "a mask smaller than the minimum gives all of its points"
    np.testing.assert_array_equal(idx, balanced_choice(groups, 2, n_points, np.random.default_rng(1)))
    assert not np.array_equal(idx, balanced_choice(groups, 2, n_points, np.random.default_rng(2)))

    t_groups = torch.from_numpy(groups)
    t_idx = balanced_indices(t_groups, 2, n_points, torch.Generator().manual_seed(3))
    assert len(set(t_idx.tolist())) == n_points
    np.testing.assert_array_equal(torch.bincount(t_groups[t_idx], minlength=3).numpy(), expected)
    np.testing.assert_array_equal(t_idx, balanced_indices(t_groups, 2, n_points, torch.Generator().manual_seed(3)))


def test_too_few_candidates_are_all_taken_then_repeated():
    groups = np.array([0, 1, 1, 2, 2])
    idx = balanced_choice(groups, 2, 12, np.random.default_rng(0))
    assert len(idx) == 12 and set(idx[:5].tolist()) == set(range(5))
    t_idx = balanced_indices(torch.from_numpy(groups), 2, 12, torch.Generator().manual_seed(0))
    assert len(t_idx) == 12 and set(t_idx[:5].tolist()) == set(range(5))


def test_unknown_rules_are_refused():
    assert check_sampling("area") == "area"
    with pytest.raises(ValueError, match="sampling: expected one of"):
        check_sampling("uniform")
