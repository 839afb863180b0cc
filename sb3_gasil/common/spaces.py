"""The point-cloud observation layout shared by every env of the project.

Policies, buffers and the discriminator only ever see this layout, whichever env
produced it (the numpy ``GASIL-FastDrawer-v0`` or a ManiSkill task behind the
observation wrapper):

- ``xyz``: ``(N, 3)`` float32, world frame, metres;
- ``rgb``: ``(N, 3)`` uint8;
- ``mask``: ``(N, K)`` uint8 in {0, 1}, one column per task part (for a drawer:
  the target drawer, then its handle);
- ``state``: ``(D,)`` float32, the robot's proprioception.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

XYZ_KEY = "xyz"
RGB_KEY = "rgb"
MASK_KEY = "mask"
STATE_KEY = "state"
POINTCLOUD_KEYS = (XYZ_KEY, RGB_KEY, MASK_KEY, STATE_KEY)


@dataclass(frozen=True)
class PointCloudLayout:
    """Sizes of a point-cloud observation.

    :param n_points: points per observation (N)
    :param n_masks: task part masks per point (K)
    :param state_dim: length of the robot-state vector (D)
    """

    n_points: int
    n_masks: int
    state_dim: int

    def __post_init__(self) -> None:
        for name in ("n_points", "n_masks", "state_dim"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"PointCloudLayout.{name}: expected a positive int, got {value!r}")

    def space(self, xyz_bound: float = 10.0) -> spaces.Dict:
        """The gymnasium space of this layout."""
        n, k, d = self.n_points, self.n_masks, self.state_dim
        return spaces.Dict(
            {
                XYZ_KEY: spaces.Box(-xyz_bound, xyz_bound, (n, 3), np.float32),
                RGB_KEY: spaces.Box(0, 255, (n, 3), np.uint8),
                MASK_KEY: spaces.Box(0, 1, (n, k), np.uint8),
                STATE_KEY: spaces.Box(-np.inf, np.inf, (d,), np.float32),
            }
        )

    @classmethod
    def from_space(cls, space: spaces.Space) -> PointCloudLayout:
        """Read the layout off an observation space, with a clear error if it is not one."""
        if not isinstance(space, spaces.Dict):
            raise TypeError(f"expected a Dict observation space with keys {POINTCLOUD_KEYS}, got {space}")
        missing = [k for k in POINTCLOUD_KEYS if k not in space.spaces]
        if missing:
            raise KeyError(f"observation space lacks point-cloud keys {missing}; it has {list(space.spaces)}")
        xyz, rgb, mask, state = (tuple(space.spaces[k].shape or ()) for k in POINTCLOUD_KEYS)
        n = xyz[0] if xyz else 0
        if xyz != (n, 3) or rgb != (n, 3) or len(mask) != 2 or mask[0] != n:
            raise ValueError(f"inconsistent point-cloud shapes: xyz {xyz}, rgb {rgb}, mask {mask}")
        if len(state) != 1:
            raise ValueError(f"expected a 1-D state space, got shape {state}")
        return cls(int(n), int(mask[1]), int(state[0]))


def is_pointcloud_space(space: spaces.Space) -> bool:
    """Whether ``space`` has the project's point-cloud layout."""
    try:
        PointCloudLayout.from_space(space)
    except (TypeError, KeyError, ValueError):
        return False
    return True
