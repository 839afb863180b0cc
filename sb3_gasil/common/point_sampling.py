"""How many of a point cloud's N points each task mask gets: the part-balanced rule, and the draws that follow it.

The rule (``sampling="balanced"``, the default of every point source) is the one of the ManiSkill benchmark's
authors, who keep 1200 points of which 800 are drawn from the task masks, every mask at least 50:

- a share of the N points, :func:`mask_share` (2/3 of N, 800 of 1200), goes to the task masks;
- each mask first gets :func:`mask_minimum` points (ceil(N / 24): 50 of 1200, 11 of 256), or all of its points if
  it has fewer;
- the rest of the share goes to the masks in proportion to their sizes (never more than a mask holds);
- the remaining points come from everything else (the ground is not a candidate);
- when one side runs short, the other makes up the difference; when there are fewer candidates than N in all,
  every candidate is taken once and the rest are drawn again with replacement.

``sampling="area"`` is the earlier draw: N points uniformly over all candidates (for the mesh source: over the
bodies' surfaces by area), which leaves a thin handle without a point in many frames.

The candidates of each draw are told apart by a *group* id per candidate: ``k`` for a point on task mask ``k``
(``0 <= k < K``), ``K`` for everything else. A point on several masks (ManiSkill's PartNet cabinets, where the
handle lies inside the target link) belongs to the last of them.
"""

from __future__ import annotations

import math
from typing import Sequence, Union

import numpy as np
import numpy.typing as npt
import torch

#: sizes or weights: a sequence or an array of numbers
Sizes = Union[Sequence[float], npt.NDArray[np.number]]

#: the point-sampling rules: part-balanced (the default) and the earlier area-proportional draw
SAMPLINGS = ("balanced", "area")
#: the default rule
BALANCED = "balanced"
#: the earlier rule, kept so that results made with it can be reproduced
AREA = "area"


def check_sampling(sampling: str) -> str:
    """``sampling`` itself, if it is one of :data:`SAMPLINGS`.

    :raises ValueError: for any other rule
    """
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling: expected one of {SAMPLINGS}, got {sampling!r}")
    return sampling


def mask_share(n_points: int) -> int:
    """Points for the task masks together: 2/3 of ``n_points``, rounded to the nearest (800 of 1200, 171 of 256)."""
    return (2 * int(n_points) + 1) // 3


def mask_minimum(n_points: int) -> int:
    """Points each task mask gets first (all of its points if it has fewer): ceil(N / 24), 50 of 1200, 11 of 256."""
    return math.ceil(int(n_points) / 24)


def proportional_counts(weights: Sizes, total: int, capacity: Sizes) -> np.ndarray:
    """Integers ``<= capacity`` that sum to ``min(total, sum(capacity))``, in proportion to ``weights``: a group
    that its share would overfill is filled and the rest shared again; the last points go by largest remainder
    (ties to the earlier group). Groups of weight 0 get points only when no weighted group has room left."""
    w = np.asarray(weights, dtype=np.float64)
    cap = np.asarray(capacity, dtype=np.float64)
    counts = np.zeros(len(w), dtype=np.int64)
    remaining = int(min(float(total), float(cap.sum()))) if len(w) else 0
    while remaining > 0:
        room = cap - counts
        active = (room > 0) & (w > 0)
        if not active.any():  # only weightless groups have room: share evenly among them
            active = room > 0
            weight = active.astype(np.float64)
        else:
            weight = np.where(active, w, 0.0)
        quota = remaining * weight / weight.sum()
        full = active & (quota >= room)
        if full.any():
            counts[full] += room[full].astype(np.int64)
            remaining -= int(room[full].sum())
            continue
        floor = np.floor(quota).astype(np.int64)
        counts += floor
        left = remaining - int(floor.sum())
        order = np.argsort(-(quota - floor), kind="stable")  # largest fractional part first
        counts[order[:left]] += 1
        remaining = 0
    return counts


def balanced_counts(mask_sizes: Sizes, n_other: float, n_points: int, finite: bool = True) -> np.ndarray:
    """Points for each of the K task masks, then for everything else, ``(K + 1,)`` int64, by the balanced rule.

    :param mask_sizes: each mask's candidates: a count of points (``finite``), or a surface area (not ``finite``:
        a surface has as many points as asked for, and one of area 0 has none)
    :param n_other: the candidates not on any mask, counted the same way
    :param n_points: N
    :param finite: whether the sizes are counts of points, which cap what a group can give
    :return: counts that sum to ``min(N, all candidates)``
    """
    sizes = np.asarray(mask_sizes, dtype=np.float64).reshape(-1)
    if (sizes < 0).any() or n_other < 0 or n_points < 1:
        raise ValueError(f"expected sizes >= 0 and n_points >= 1, got mask sizes {sizes.tolist()}, others {n_other}, "
                         f"n_points {n_points}")
    if finite:
        cap, cap_other = sizes, float(n_other)
    else:
        cap, cap_other = np.where(sizes > 0, np.inf, 0.0), (np.inf if n_other > 0 else 0.0)
    target = int(min(float(n_points), float(cap.sum()) + cap_other))
    masks = np.minimum(cap, mask_minimum(n_points)).astype(np.int64)
    masks += proportional_counts(sizes, mask_share(n_points) - int(masks.sum()), cap - masks)
    if masks.sum() > target:  # more masks than N has minima for: share N evenly
        masks = proportional_counts(np.ones(len(masks)), target, masks)
    other = int(min(cap_other, target - int(masks.sum())))
    masks += proportional_counts(sizes, target - int(masks.sum()) - other, cap - masks)  # too few others: masks make up
    return np.concatenate([masks, [other]]).astype(np.int64)


def balanced_choice(groups: np.ndarray, n_masks: int, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """``n_points`` indices into the candidates whose group ids are ``groups`` ``(n,)``, by the balanced rule:
    each group's points without replacement, masks first; with replacement only for what is missing when there
    are fewer than ``n_points`` candidates in all.

    :param groups: ``k`` for a point on mask ``k``, ``n_masks`` for everything else
    :param n_masks: K
    :param n_points: N
    :param rng: draws the points
    """
    sizes = np.bincount(groups, minlength=n_masks + 1)
    counts = balanced_counts(sizes[:n_masks], int(sizes[n_masks]), n_points)
    picked = [rng.choice(np.flatnonzero(groups == g), int(c), replace=False) for g, c in enumerate(counts) if c > 0]
    idx = np.concatenate(picked) if picked else np.zeros(0, np.int64)
    if len(idx) < n_points:
        idx = np.concatenate([idx, rng.choice(len(groups), n_points - len(idx), replace=True)])
    return idx.astype(np.int64)


def balanced_indices(groups: torch.Tensor, n_masks: int, n_points: int, generator: torch.Generator) -> torch.Tensor:
    """:func:`balanced_choice` for a tensor of group ids ``(n,)``, drawn with a torch generator on its device.

    :return: ``(n_points,)`` int64 indices, on the generator's device
    """
    device = generator.device
    groups = groups.to(device)
    sizes = torch.bincount(groups, minlength=n_masks + 1).cpu().numpy()
    counts = balanced_counts(sizes[:n_masks], int(sizes[n_masks]), n_points)
    picked = []
    for g, c in enumerate(counts.tolist()):  # K + 1 groups, not scenes
        if c > 0:
            members = torch.nonzero(groups == g).reshape(-1)
            picked.append(members[torch.randperm(len(members), generator=generator, device=device)[:c]])
    idx = torch.cat(picked) if picked else torch.zeros(0, dtype=torch.int64, device=device)
    if len(idx) < n_points:
        extra = torch.randint(0, len(groups), (n_points - len(idx),), generator=generator, device=device)
        idx = torch.cat([idx, extra])
    return idx
