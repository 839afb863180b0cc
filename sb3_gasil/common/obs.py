"""Observations as the project passes them around: an array, or a dict of arrays with one leading batch axis.

Every helper takes either form and gives back the same form, so a buffer, a demo reader or a callback need not ask
which one it holds.
"""

from __future__ import annotations

from typing import Any, Union

import numpy as np
import torch as th

from sb3_gasil.common.type_aliases import NpObs, TensorObs


def index_obs(obs: NpObs, idx: Any) -> NpObs:
    if isinstance(obs, dict):
        return {k: v[idx] for k, v in obs.items()}
    return obs[idx]


def stack_obs(frames: list[NpObs]) -> NpObs:
    """Stack per-step observations (arrays or dicts of arrays) along a new first axis."""
    if isinstance(frames[0], dict):
        return {k: np.stack([f[k] for f in frames]) for k in frames[0]}  # type: ignore[index]
    return np.stack(frames)  # type: ignore[arg-type]


def concat_obs(batches: list[NpObs]) -> NpObs:
    """Concatenate batches of observations (arrays or dicts of arrays) along the first axis (one: itself)."""
    if len(batches) == 1:
        return batches[0]
    if isinstance(batches[0], dict):
        return {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}  # type: ignore[index]
    return np.concatenate(batches)  # type: ignore[arg-type]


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


def to_torch_obs(obs: NpObs, device: Union[str, th.device]) -> TensorObs:
    if isinstance(obs, dict):
        return {k: th.as_tensor(v, device=device) for k, v in obs.items()}
    return th.as_tensor(obs, device=device)
