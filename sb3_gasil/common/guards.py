"""Guards against training on garbage: non-finite numbers where they arise, buffers larger than the RAM.

``nan_policy`` (a GAILSAC argument) says what a non-finite number does:

- ``"raise"`` (default): :class:`NonFiniteError` at once, naming its source - the env index and
  observation key, the env reward, the relabelled reward of a replay batch, D's loss and its first
  non-finite parameter, or a SAC loss;
- ``"skip"``: a replay batch whose relabelled reward is not finite is drawn again, and a
  discriminator update whose loss is not finite is not applied; each is counted in
  ``train/nonfinite_batches``. Observations, env rewards and SAC losses still raise: there is no
  batch to skip there (the env produced the number, or SB3's update already applied it).

Nothing non-finite is ever trained on silently.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Mapping
from typing import Any, Optional, Sequence

import numpy as np
import torch as th

NAN_POLICIES = ("raise", "skip")
#: warn when the buffers would take more than this share of the available memory
MEMORY_WARN_SHARE = 0.8


class NonFiniteError(FloatingPointError):
    """A NaN or an infinity where training would have used it."""


def check_nan_policy(policy: str) -> str:
    if policy not in NAN_POLICIES:
        raise ValueError(f"nan_policy: expected one of {NAN_POLICIES}, got {policy!r}")
    return policy


def _first_bad(arr: np.ndarray) -> Optional[int]:
    """Index (along axis 0) of the first row holding a non-finite value, or ``None``."""
    if not np.issubdtype(arr.dtype, np.floating):
        return None
    bad = ~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else None


def check_env_arrays(new_obs: Any, rewards: np.ndarray, infos: Iterable[Mapping[str, Any]]) -> None:
    """Raise if a vector-env step returned a non-finite observation (or terminal one) or reward."""
    items = new_obs.items() if isinstance(new_obs, dict) else [(None, new_obs)]
    for key, arr in items:
        i = _first_bad(np.asarray(arr))
        if i is not None:
            where = f"observation key {key!r}" if key is not None else "observation"
            raise NonFiniteError(f"env {i} returned a non-finite value in its {where}: {np.asarray(arr)[i].ravel()[:8]}...")
    rewards = np.asarray(rewards, dtype=np.float64).reshape(-1)
    if not np.isfinite(rewards).all():
        i = int(np.argmax(~np.isfinite(rewards)))
        raise NonFiniteError(f"env {i} returned a non-finite reward: {rewards[i]}")
    for i, info in enumerate(infos):
        terminal = info.get("terminal_observation")
        if terminal is None:
            continue
        parts = terminal.items() if isinstance(terminal, dict) else [(None, terminal)]
        for key, arr in parts:
            arr = np.asarray(arr)
            if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
                where = f"key {key!r} of its terminal observation" if key is not None else "its terminal observation"
                raise NonFiniteError(f"env {i} returned a non-finite value in {where}")


def first_nonfinite_parameter(module: th.nn.Module) -> Optional[str]:
    for name, p in module.named_parameters():
        if not th.isfinite(p).all():
            return name
    return None


def available_memory() -> Optional[int]:
    """Bytes of memory available to new allocations (``MemAvailable``), or ``None`` where unknown."""
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except ImportError:
        pass
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _gib(n: float) -> str:
    return f"{n / 2**30:.2f} GiB"


def check_buffer_memory(sizes: Mapping[str, int], available: Optional[int] = None) -> None:
    """Refuse buffers that would not fit in memory; warn when they would take most of it.

    The buffers' arrays are allocated lazily (``np.zeros``), so their ``nbytes`` can be checked before
    a page is touched.

    :param sizes: bytes per buffer, by name
    :param available: bytes available (default: :func:`available_memory`; the env variable
        ``SB3_GASIL_MEMORY_LIMIT`` in bytes overrides it)
    :raises MemoryError: naming every buffer's bytes and the bytes available
    """
    if os.environ.get("SB3_GASIL_MEMORY_LIMIT"):
        available = int(os.environ["SB3_GASIL_MEMORY_LIMIT"])
    if available is None:
        available = available_memory()
    if available is None:
        return
    total = sum(sizes.values())
    detail = ", ".join(f"{name} {_gib(n)}" for name, n in sizes.items())
    if total > available:
        raise MemoryError(
            f"the buffers need {_gib(total)} ({detail}) but {_gib(available)} is available; lower buffer_size, "
            "expert_buffer_size / slot_capacity or the point count, or keep compact_storage=True"
        )
    if total > MEMORY_WARN_SHARE * available:
        warnings.warn(f"the buffers will take {_gib(total)} ({detail}) of {_gib(available)} available memory",
                      ResourceWarning, stacklevel=3)


def replay_nbytes(buffer: Any) -> int:
    """Bytes of an SB3 replay buffer's arrays (the compact buffer reports its own)."""
    own = getattr(buffer, "nbytes", None)
    if isinstance(own, (int, np.integer)):
        return int(own)
    total = 0
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        arr = getattr(buffer, name, None)
        if isinstance(arr, dict):
            total += sum(int(v.nbytes) for v in arr.values())
        elif isinstance(arr, np.ndarray):
            total += int(arr.nbytes)
    return total


#: the share of demo steps at the action box's edge above which a dimension is warned about
EDGE_ACTION_SHARE = 0.5


class EdgeActionWarning(UserWarning):
    """Demonstrations whose actions sit on the action box's edge in most steps."""


def edge_action_shares(actions: np.ndarray, atol: float = 1e-6) -> np.ndarray:
    """Per action dimension, the share of steps at the edge of the box (``|a| = 1`` in the policy's scale)."""
    actions = np.asarray(actions, dtype=np.float64).reshape(len(actions), -1)
    if len(actions) == 0:
        return np.zeros(actions.shape[1])
    return (np.abs(actions) >= 1.0 - atol).mean(axis=0)


def warn_edge_actions(actions: np.ndarray, source: str, share: float = EDGE_ACTION_SHARE,
                      dims: Optional[Sequence[int]] = None) -> list[int]:
    """Warn about every action dimension at the box's edge in more than ``share`` of the demo steps.

    A tanh-squashed policy never emits exactly +-1, so a discriminator can tell it from the expert by such a
    dimension alone, whatever the rest of the move (a gripper commanded at exactly -1 in every demo step is
    the common case). Returns the dimensions warned about.

    :param actions: every demo action, in the policy's [-1, 1] scale
    :param source: where the demos came from (the file), for the message
    :param dims: the dimensions the discriminator sees (``disc_kwargs["action_dims"]``); the others are not
        warned about. ``None``: all of them.
    """
    shares = edge_action_shares(actions)
    seen = range(len(shares)) if dims is None else {int(d) for d in dims}
    flagged = [int(d) for d in np.flatnonzero(shares > share) if int(d) in seen]
    for d in flagged:
        warnings.warn(
            f"{source}: action dimension {d} is at the edge of the action box (|a| = 1) in {shares[d]:.0%} of the "
            f"{len(actions)} demo steps; a tanh-squashed policy never reaches it, so the discriminator can tell the "
            "policy apart by that dimension alone. Consider recording the expert inside the box, leaving the "
            f"dimension out of what the discriminator sees (disc_kwargs={{'action_dims': "
            f"{[i for i in seen if shares[i] <= share]}}}), or a behaviour-cloning term (bc_term) "
            "that holds the policy to the demos",
            EdgeActionWarning, stacklevel=3)
    return flagged
