"""Locates the CPU Vulkan driver that ``make install`` unpacks, before SAPIEN starts.

SAPIEN needs a Vulkan device even for state observations. On a machine without a
GPU driver, ``scripts/install_vulkan.sh`` unpacks Mesa's lavapipe into ``.vulkan/``
beside the project. The Vulkan loader reads ``VK_ICD_FILENAMES`` when SAPIEN
creates its instance, so setting it at import time is early enough. The driver's
own dependencies (a newer ``libdrm``) are not on the default library path, and
``LD_LIBRARY_PATH`` is only read when a process starts; loading them by absolute
path first makes the dynamic linker reuse them when the driver asks by soname.

Programs that never import sb3_gasil (ManiSkill's ``replay_trajectory`` and motion planners)
are reached through a start-up hook: ``make install`` writes ``sb3_gasil_vulkan.pth`` into the
venv's site-packages (:func:`install_startup_hook`), and the interpreter runs this module's
:func:`configure` at start, without importing the package itself.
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
    dirs.append(Path(__file__).resolve().parents[2] / ".vulkan")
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


HOOK_NAME = "sb3_gasil_vulkan.pth"


def startup_hook_line(module_path: Optional[Path] = None) -> str:
    """The one line of the ``.pth`` file: run this file's :func:`configure` at interpreter start.

    It loads this file by path (importing the package would pull in torch at every start), and
    does nothing when the file is gone (the project moved or was removed).
    """
    path = str(Path(module_path or __file__).resolve())
    return (
        "import os, importlib.util as _u; "
        f"_p = {path!r}; "
        "_s = os.path.isfile(_p) and _u.spec_from_file_location('_sb3_gasil_vulkan_boot', _p); "
        "_m = _s and _u.module_from_spec(_s); "
        "_s and _s.loader.exec_module(_m); "
        "_s and _m.configure()\n"
    )


def install_startup_hook(site_dir: Optional[Path] = None) -> Path:
    """Write the ``.pth`` start-up hook into ``site_dir`` (default: this interpreter's site-packages).

    Written through a temp file and ``os.replace``, so an interrupted install never leaves half a line.
    """
    if site_dir is None:
        import sysconfig

        site_dir = Path(sysconfig.get_paths()["purelib"])
    site_dir = Path(site_dir)
    target = site_dir / HOOK_NAME
    tmp = site_dir / (HOOK_NAME + ".tmp")
    tmp.write_text(startup_hook_line())
    os.replace(tmp, target)
    return target

