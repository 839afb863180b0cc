"""Keep the freed memory of one training step for the next: glibc ``malloc`` settings for CPU training.

A point-cloud SAC update on the CPU allocates and frees the same activations every step: at batch 256
and 256 points a ``(B, N, 32)`` float tensor is 8 MiB, and one update makes dozens of them. With glibc's
default settings such a block is either mapped afresh from the kernel (``mmap``, above the mmap
threshold) or, once the threshold has grown past it, carved from the heap whose free top is handed back
to the kernel (``trim``) as soon as it exceeds twice that block. Either way the next step touches memory
the kernel must fault in and zero again, page by page (what that costs is measured in ``docs/heap.md`` and
``benchmarks/results/heap_cost.md``).

:func:`keep_heap` raises both limits (``mallopt``): blocks up to ``mmap_threshold`` come from the heap,
and a free top of up to ``trim_threshold`` stays mapped, so a step reuses the pages of the one before.
It changes where memory comes from, never a value computed in it: a run is the same number for number
with or without it (``tests/test_heap.py``). The cost is memory: up to ``trim_threshold`` bytes of freed
heap kept by the process.

``sb3-gasil`` applies it to every command (``--heap default`` leaves glibc's settings), as do the
benchmarks' training processes; a script or notebook calls it once, before training::

    import sb3_gasil
    sb3_gasil.keep_heap()

On a C library other than glibc (macOS, musl) it does nothing and says so (it returns ``False``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform
from typing import Optional

#: ``mallopt`` parameters (glibc's ``malloc.h``)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: the largest mmap threshold glibc accepts on a 64-bit machine (half its heap size limit)
MAX_MMAP_THRESHOLD = 32 * 1024 * 1024
DEFAULT_MMAP_THRESHOLD = MAX_MMAP_THRESHOLD
DEFAULT_TRIM_THRESHOLD = 1024 * 1024 * 1024
#: the choices of ``sb3-gasil --heap``
MODES = ("kept", "default")

_libc: Optional[ctypes.CDLL] = None
_kept = False


def _glibc() -> Optional[ctypes.CDLL]:
    global _libc
    if _libc is None and platform.libc_ver()[0] == "glibc":
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    return _libc


def keep_heap(mmap_threshold: int = DEFAULT_MMAP_THRESHOLD, trim_threshold: int = DEFAULT_TRIM_THRESHOLD) -> bool:
    """Serve blocks up to ``mmap_threshold`` bytes from the heap and keep up to ``trim_threshold`` bytes of
    its freed top mapped, for the rest of the process (see the module's docstring).

    :return: ``True`` if glibc took both settings; ``False`` on another C library (nothing changed)
    :raises ValueError: a threshold out of glibc's range
    """
    if not 0 < int(mmap_threshold) <= MAX_MMAP_THRESHOLD:
        raise ValueError(f"mmap_threshold: expected 1 to {MAX_MMAP_THRESHOLD} bytes (glibc's limit), got {mmap_threshold}")
    if int(trim_threshold) <= 0:
        raise ValueError(f"trim_threshold: expected a positive number of bytes, got {trim_threshold}")
    libc = _glibc()
    if libc is None:
        return False
    if not libc.mallopt(M_MMAP_THRESHOLD, ctypes.c_int(int(mmap_threshold))):
        raise RuntimeError(f"glibc refused mallopt(M_MMAP_THRESHOLD, {mmap_threshold})")
    if not libc.mallopt(M_TRIM_THRESHOLD, ctypes.c_int(min(int(trim_threshold), 2**31 - 1))):
        raise RuntimeError(f"glibc refused mallopt(M_TRIM_THRESHOLD, {trim_threshold})")
    global _kept
    _kept = True
    return True


def mode() -> str:
    """``"kept"`` once :func:`keep_heap` took effect in this process, else ``"default"`` (for run records)."""
    return "kept" if _kept else "default"


def apply(mode: str) -> bool:
    """``"kept"``: :func:`keep_heap`; ``"default"``: glibc's settings, untouched. Whether the heap is kept."""
    if mode not in MODES:
        raise ValueError(f"heap: expected one of {MODES}, got {mode!r}")
    return keep_heap() if mode == "kept" else False
