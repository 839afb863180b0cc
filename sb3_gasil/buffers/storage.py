"""Storage: the one place where the project lays observations out in memory (SB3's own arrays aside).

:class:`TransitionStorage` is the ring of (observation, action) pairs that GAIL's
(s, a) buffers (:mod:`sb3_gasil.buffers.expert`) are made of. :class:`PointCloudCodec`
keeps one observation of the project's layout in about a seventh of its float32 size:

- ``xyz``: int16 multiples of ``XYZ_QUANTUM_M`` (2^-12 m, about 0.24 mm), so the
  round-trip error is at most half of that, 0.122 mm, for ``|xyz| < 8 m``. A coordinate
  beyond that (a mobile robot that drove away from the scene, its points measured from
  its gripper) is stored clipped to +-8 m, with a warning naming the key and the distance
  the first time; :attr:`PointCloudCodec.clipped` counts the coordinates clipped. A
  non-finite coordinate is refused;
- ``rgb``: uint8, lossless;
- ``mask``: one bit per point and part, lossless;
- ``state``: float32, unchanged.

:class:`IdentityCodec` stores observations as their space's dtype (flat spaces).
SAC's point-cloud replay buffer (:class:`~sb3_gasil.buffers.replay.GAILCompactDictReplayBuffer`)
keeps its observations with :class:`PointCloudCodec` too; the flat ones stay in SB3's arrays.
"""

from __future__ import annotations

import warnings
from typing import Any, Union

import numpy as np
from gymnasium import spaces

from sb3_gasil.common.obs import assign_obs, index_obs, obs_nbytes
from sb3_gasil.common.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout, is_pointcloud_space
from sb3_gasil.common.type_aliases import NpObs

XYZ_QUANTUM_M = 2.0**-12
XYZ_MAX_ERROR_M = XYZ_QUANTUM_M / 2
XYZ_LIMIT_M = 32767 * XYZ_QUANTUM_M

DEMO_SOURCE = 0
SELF_SOURCE = 1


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
        #: coordinates stored clipped to +-XYZ_LIMIT_M so far
        self.clipped = 0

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
        largest = float(np.abs(xyz).max()) if xyz.size else 0.0  # one pass: NaN and inf show here too
        if not np.isfinite(largest):
            raise ValueError(f"observation key '{XYZ_KEY}': expected finite coordinates for compact storage, got NaN or inf")
        if largest > XYZ_LIMIT_M:
            far = np.abs(xyz) > XYZ_LIMIT_M
            if not self.clipped:
                warnings.warn(
                    f"observation key '{XYZ_KEY}': coordinates up to {largest:.2f} m, beyond the "
                    f"+-{XYZ_LIMIT_M:.2f} m that compact storage keeps: they are stored clipped to it (a robot that "
                    f"drove away from the scene; compact_storage=False keeps them as they are). Counted in the "
                    f"codec's clipped attribute; this warning is given once per buffer", stacklevel=3)
            self.clipped += int(far.sum())
            xyz = np.clip(xyz, -XYZ_LIMIT_M, XYZ_LIMIT_M)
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


class TransitionStorage:
    """A fixed-capacity FIFO ring of (observation, action) pairs, each tagged :data:`DEMO_SOURCE` or :data:`SELF_SOURCE`.

    :param observation_space: the env's observation space (arrays take its shapes and dtypes)
    :param action_space: the env's action space
    :param capacity: transitions kept; the oldest are overwritten first
    :param compact: point clouds in :class:`PointCloudCodec`'s form (else as the space's dtypes)
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, capacity: int, compact: bool = True) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: expected >= 1, got {capacity}")
        self.observation_space = observation_space
        self.action_space = action_space
        self.capacity = int(capacity)
        self.codec = make_codec(observation_space, compact)
        self.obs: NpObs = self.codec.empty(self.capacity)
        self.actions = np.zeros((self.capacity, *action_space.shape), dtype=np.float32)
        self.source = np.zeros(self.capacity, dtype=np.int8)
        self.pos = 0
        self.size = 0
        self.added_total = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: NpObs, actions: np.ndarray, source: int = DEMO_SOURCE) -> None:
        """Append a batch ``(n, ...)`` of transitions, overwriting the oldest when full."""
        n = int(actions.shape[0])
        if n == 0:
            return
        self.added_total += n
        if n > self.capacity:  # only the newest capacity items survive anyway
            obs = index_obs(obs, slice(n - self.capacity, n))
            actions = actions[n - self.capacity :]
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        assign_obs(self.obs, idx, self.codec.encode(obs))  # type: ignore[arg-type]
        self.actions[idx] = actions
        self.source[idx] = source
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def order(self) -> np.ndarray:
        """Storage indices from oldest to newest."""
        start = self.pos if self.size == self.capacity else 0
        return (start + np.arange(self.size)) % self.capacity

    def get(self, idx: np.ndarray) -> tuple[NpObs, np.ndarray]:
        """Decoded observations and actions at storage indices ``idx``."""
        return self.codec.decode(index_obs(self.obs, idx)), self.actions[idx]  # type: ignore[arg-type]

    def clear(self) -> None:
        self.pos = 0
        self.size = 0

    def source_counts(self) -> tuple[int, int]:
        """(demonstration, self-generated) transitions held now."""
        held = self.source[self.order()]
        n_self = int(np.sum(held == SELF_SOURCE))
        return self.size - n_self, n_self

    @property
    def nbytes(self) -> int:
        return obs_nbytes(self.obs) + int(self.actions.nbytes + self.source.nbytes)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle only the rows in use: until the ring wraps they are ``[0, size)``, after it all of them.

        Rows past ``size`` are never read before they are written again, so the buffer unpickles to
        one that samples and grows exactly as the original (a B_G of 100k capacity holding a few
        hundred transitions pickles to a few hundred rows).
        """
        state = self.__dict__.copy()
        used = self.capacity if self.size == self.capacity else self.size
        state["obs"] = index_obs(self.obs, slice(0, used))
        state["actions"], state["source"] = self.actions[:used], self.source[:used]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        used = len(self.actions)
        if used < self.capacity:
            obs, self.obs = self.obs, self.codec.empty(self.capacity)
            assign_obs(self.obs, np.arange(used), obs)  # type: ignore[arg-type]
            actions, source = self.actions, self.source
            self.actions = np.zeros((self.capacity, *actions.shape[1:]), dtype=actions.dtype)
            self.source = np.zeros(self.capacity, dtype=source.dtype)
            self.actions[:used], self.source[:used] = actions, source
