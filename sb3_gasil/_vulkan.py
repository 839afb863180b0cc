"""Locates the CPU Vulkan driver that ``make install`` unpacks, before SAPIEN starts.

SAPIEN needs a Vulkan device even for state observations. On a machine without a
GPU driver, ``scripts/install_vulkan.sh`` unpacks Mesa's lavapipe into ``.vulkan/``
beside the project. The Vulkan loader reads ``VK_ICD_FILENAMES`` when SAPIEN
creates its instance, so setting it at import time is early enough. The driver's
own dependencies (a newer ``libdrm``) are not on the default library path, and
``LD_LIBRARY_PATH`` is only read when a process starts; loading them by absolute
path first makes the dynamic linker reuse them when the driver asks by soname.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Optional

_ENV_DIR = "SB3_GASIL_VULKAN_DIR"
_configured: Optional[Path] = None


def _candidate_dirs() -> list[Path]:
    dirs = []
    if os.environ.get(_ENV_DIR):
        dirs.append(Path(os.environ[_ENV_DIR]))
    # Editable install: the project root holds .vulkan/.
    dirs.append(Path(__file__).resolve().parent.parent / ".vulkan")
    # A venv made by `make install` lives beside .vulkan/ too.
    import sys

    dirs.append(Path(sys.prefix).resolve().parent / ".vulkan")
    return dirs


def find_cpu_driver() -> Optional[Path]:
    """Return the folder holding the unpacked CPU driver, or ``None``."""
    for d in _candidate_dirs():
        if (d / "lvp_icd.json").is_file():
            return d
    return None


def configure() -> Optional[Path]:
    """Point the Vulkan loader at the project's CPU driver if no other driver is chosen.

    Does nothing when the user already set ``VK_ICD_FILENAMES``/``VK_DRIVER_FILES``
    or when no CPU driver was installed (a machine with a GPU driver).

    :return: the driver folder used, or ``None``.
    """
    global _configured
    if _configured is not None:
        return _configured
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return None
    driver_dir = find_cpu_driver()
    if driver_dir is None:
        return None
    lib_dir = driver_dir / "usr" / "lib" / "x86_64-linux-gnu"
    for soname in ("libdrm.so.2", "libdrm_amdgpu.so.1"):
        lib = lib_dir / soname
        if lib.exists():
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
    os.environ["VK_ICD_FILENAMES"] = str(driver_dir / "lvp_icd.json")
    os.environ["LD_LIBRARY_PATH"] = os.pathsep.join(
        p for p in (str(lib_dir), os.environ.get("LD_LIBRARY_PATH", "")) if p
    )
    _configured = driver_dir
    return driver_dir
