"""Compact storage of point-cloud observations, for every buffer of the project.

:class:`PointCloudCodec` keeps one observation of the project's layout in about
a seventh of its float32 size:

- ``xyz``: int16 multiples of ``XYZ_QUANTUM_M`` (2^-12 m, about 0.24 mm), so the
  round-trip error is at most half of that, 0.122 mm, for ``|xyz| < 8 m``
  (coordinates outside are refused at encoding, naming the key);
- ``rgb``: uint8, lossless;
- ``mask``: one bit per point and part, lossless;
- ``state``: float32, unchanged.

:class:`IdentityCodec` stores observations as their space's dtype (flat spaces).
"""

from __future__ import annotations

from typing import Any, Union

import numpy as np
from gymnasium import spaces

from sb3_gasil.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout, is_pointcloud_space

XYZ_QUANTUM_M = 2.0**-12
XYZ_MAX_ERROR_M = XYZ_QUANTUM_M / 2
XYZ_LIMIT_M = 32767 * XYZ_QUANTUM_M

NpObs = Union[np.ndarray, dict[str, np.ndarray]]


class IdentityCodec:
    """Stores observations as they come, in the space's dtype."""

    def __init__(self, observation_space: spaces.Space) -> None:
        self.observation_space = observation_space

    def empty(self, n: int) -> NpObs:
        space = self.observation_space
        if isinstance(space, spaces.Dict):
            return {k: np.zeros((n, *(s.shape or ())), dtype=s.dtype) for k, s in space.spaces.items()}
        return np.zeros((n, *(space.shape or ())), dtype=space.dtype)

    def encode(self, obs: NpObs) -> NpObs:
        return obs

    def decode(self, stored: NpObs) -> NpObs:
        return stored


class PointCloudCodec:
    """int16 xyz, uint8 rgb, bit-packed masks, float32 state (see the module docstring).

    :param observation_space: a space with the project's point-cloud layout
    """

    def __init__(self, observation_space: spaces.Dict) -> None:
        self.observation_space = observation_space
        self.layout = PointCloudLayout.from_space(observation_space)
        self._mask_bytes = (self.layout.n_points * self.layout.n_masks + 7) // 8

    def empty(self, n: int) -> dict[str, np.ndarray]:
        lay = self.layout
        return {
            XYZ_KEY: np.zeros((n, lay.n_points, 3), np.int16),
            RGB_KEY: np.zeros((n, lay.n_points, 3), np.uint8),
            MASK_KEY: np.zeros((n, self._mask_bytes), np.uint8),
            STATE_KEY: np.zeros((n, lay.state_dim), np.float32),
        }

    def encode(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch ``(n, ...)`` of observations to their compact form."""
        xyz = np.asarray(obs[XYZ_KEY], dtype=np.float32)
        if xyz.size and float(np.abs(xyz).max()) >= XYZ_LIMIT_M:
            raise ValueError(
                f"observation key '{XYZ_KEY}': expected coordinates within +-{XYZ_LIMIT_M:.2f} m for compact "
                f"storage, got {float(np.abs(xyz).max()):.2f} m"
            )
        n = xyz.shape[0]
        mask = np.asarray(obs[MASK_KEY]).reshape(n, -1) > 0
        return {
            XYZ_KEY: np.rint(xyz / XYZ_QUANTUM_M).astype(np.int16),
            RGB_KEY: np.asarray(obs[RGB_KEY], dtype=np.uint8),
            MASK_KEY: np.packbits(mask, axis=1),
            STATE_KEY: np.asarray(obs[STATE_KEY], dtype=np.float32),
        }

    def decode(self, stored: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Compact observations back to the layout's dtypes (xyz float32)."""
        lay = self.layout
        n = stored[XYZ_KEY].shape[0]
        bits = np.unpackbits(stored[MASK_KEY], axis=1, count=lay.n_points * lay.n_masks)
        return {
            XYZ_KEY: stored[XYZ_KEY].astype(np.float32) * np.float32(XYZ_QUANTUM_M),
            RGB_KEY: stored[RGB_KEY],
            MASK_KEY: bits.reshape(n, lay.n_points, lay.n_masks),
            STATE_KEY: stored[STATE_KEY],
        }


AnyCodec = Union[IdentityCodec, PointCloudCodec]


def make_codec(observation_space: spaces.Space, compact: bool = True) -> AnyCodec:
    """The compact codec for point-cloud layouts (if ``compact``), else the identity."""
    if compact and is_pointcloud_space(observation_space):
        return PointCloudCodec(observation_space)  # type: ignore[arg-type]
    return IdentityCodec(observation_space)


def index_obs(obs: NpObs, idx: Any) -> NpObs:
    if isinstance(obs, dict):
        return {k: v[idx] for k, v in obs.items()}
    return obs[idx]


def stack_obs(frames: list[NpObs]) -> NpObs:
    """Stack per-step observations (arrays or dicts of arrays) along a new first axis."""
    if isinstance(frames[0], dict):
        return {k: np.stack([f[k] for f in frames]) for k in frames[0]}  # type: ignore[index]
    return np.stack(frames)  # type: ignore[arg-type]


def assign_obs(target: NpObs, idx: Any, value: NpObs) -> None:
    if isinstance(target, dict):
        for k, arr in target.items():
            arr[idx] = value[k]  # type: ignore[index]
    else:
        target[idx] = value


def obs_nbytes(obs: NpObs) -> int:
    if isinstance(obs, dict):
        return int(sum(v.nbytes for v in obs.values()))
    return int(obs.nbytes)
