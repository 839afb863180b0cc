"""The install's promise: a plain script that imports sb3_gasil can make a ManiSkill env."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_gasil.common import vulkan as _vulkan

SCRIPT = """
import sb3_gasil
import gymnasium as gym
import mani_skill.envs  # noqa: F401
env = gym.make("PickCube-v1", obs_mode="state", num_envs=1)
obs, _ = env.reset(seed=0)
obs, *_ = env.step(env.action_space.sample())
print("OK", tuple(obs.shape))
env.close()
"""


def test_maniskill_env_builds_with_no_variable_exported():
    env = {k: v for k, v in os.environ.items() if not k.startswith("VK_") and k != "LD_LIBRARY_PATH"}
    res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "OK (1, 42)" in res.stdout


def test_driver_is_found_or_not_needed():
    has_gpu_driver = any(
        os.path.exists(p) for p in ("/usr/share/vulkan/icd.d/nvidia_icd.json", "/etc/vulkan/icd.d/nvidia_icd.json")
    )
    assert has_gpu_driver or _vulkan.find_cpu_driver() is not None


# --- scripts/install_vulkan.sh: which path it takes on which Debian ----------------------------
INSTALL = Path(__file__).resolve().parent.parent / "scripts" / "install_vulkan.sh"
DEBIAN_SOURCES = """Types: deb
URIs: http://deb.debian.org/debian-security
Suites: {suite}-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: http://deb.debian.org/debian
Suites: {suite} {suite}-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
"""


def _plan(tmp_path: Path, codename: str, sources: dict[str, str]) -> subprocess.CompletedProcess:
    (tmp_path / "os-release").write_text(f'PRETTY_NAME="Debian"\nVERSION_CODENAME={codename}\nID=debian\n')
    src = tmp_path / "sources"
    src.mkdir(exist_ok=True)
    for name, text in sources.items():
        (src / name).write_text(text)
    env = {**os.environ, "OS_RELEASE": str(tmp_path / "os-release"), "APT_SOURCES_DIR": str(src),
           "VULKAN_DEST": str(tmp_path / "vulkan")}
    return subprocess.run(["bash", str(INSTALL), "--plan"], capture_output=True, text=True, env=env, timeout=30)


def _no_gpu_driver() -> bool:
    return not any(os.path.exists(p) for p in ("/usr/share/vulkan/icd.d/nvidia_icd.json",
                                               "/etc/vulkan/icd.d/nvidia_icd.json")) and shutil.which("nvidia-smi") is None


@pytest.mark.skipif(not _no_gpu_driver() or shutil.which("apt-get") is None, reason="the plan is 'nvidia' or 'no-apt' here")
def test_install_plan_follows_the_debian_release(tmp_path):
    bookworm = _plan(tmp_path, "bookworm", {"debian.sources": DEBIAN_SOURCES.format(suite="bookworm"),
                                            "other.sources": "Types: deb\nURIs: http://example.org/x\nSuites: stable\n"})
    assert bookworm.returncode == 0, bookworm.stderr
    assert bookworm.stdout.split() == ["backports", str(tmp_path / "sources" / "debian.sources")]
    # Debian 13 has no bookworm source: the system's own Mesa is used, whatever the sources hold.
    trixie = _plan(tmp_path, "trixie", {"debian.sources": DEBIAN_SOURCES.format(suite="trixie")})
    assert trixie.returncode == 0, trixie.stderr
    assert trixie.stdout.split() == ["system", "trixie"]


@pytest.mark.skipif(not _no_gpu_driver() or shutil.which("apt-get") is None, reason="the plan is 'nvidia' or 'no-apt' here")
def test_install_plan_refuses_bookworm_without_its_source_and_unknown_release(tmp_path):
    res = _plan(tmp_path, "bookworm", {"debian.sources": DEBIAN_SOURCES.format(suite="trixie")})
    assert res.returncode == 1
    assert "no deb822 source with 'Suites: bookworm'" in res.stderr
    res = _plan(tmp_path, "", {})
    assert res.returncode == 1 and "VERSION_CODENAME" in res.stderr


def test_install_plan_reports_an_installed_driver(tmp_path):
    (tmp_path / "vulkan").mkdir()
    (tmp_path / "vulkan" / "lvp_icd.json").write_text("{}")
    res = _plan(tmp_path, "trixie", {})
    assert res.returncode == 0 and res.stdout.split()[0] in ("present", "nvidia")


RECORD = """
import gymnasium as gym, mani_skill.envs  # noqa: F401
from mani_skill.utils.wrappers.record import RecordEpisode
env = RecordEpisode(gym.make("PickCube-v1", obs_mode="none", num_envs=1), {out!r}, save_video=False,
                    trajectory_name="traj", max_steps_per_video=None)
env.reset(seed=0)
for _ in range(5):
    env.step(env.action_space.sample())
env.close()
print("RECORDED")
"""


def _clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("VK_") and k != "LD_LIBRARY_PATH"}


def _venv_hook() -> Path:
    import sysconfig

    return Path(sysconfig.get_paths()["purelib"]) / _vulkan.HOOK_NAME


def test_startup_hook_configures_vulkan_without_importing_the_package(tmp_path):
    hook = _vulkan.install_startup_hook(tmp_path)
    line = hook.read_text()
    assert hook.name == _vulkan.HOOK_NAME and line.count("\n") == 1 and line.startswith("import ")
    # -S: no site-packages, so neither the venv's hook nor the package can act; only this line does.
    code = line + "import os, sys; print(os.environ.get('VK_ICD_FILENAMES'), 'sb3_gasil' in sys.modules)"
    res = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True, env=_clean_env(), timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    icd, imported = res.stdout.split()
    assert imported == "False"
    if _no_gpu_driver():
        assert icd == str(_vulkan.find_cpu_driver() / "lvp_icd.json")
    # A hook whose module is gone does nothing, and says nothing.
    gone = _vulkan.startup_hook_line(tmp_path / "moved" / "_vulkan.py")
    res = subprocess.run([sys.executable, "-S", "-c", gone + "print('OK')"], capture_output=True, text=True,
                         env=_clean_env(), timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "OK" and not res.stderr


def test_maniskill_tools_run_from_the_venv_with_nothing_exported(tmp_path):
    """ManiSkill's own programs never import sb3_gasil: the start-up hook that make install writes reaches them."""
    if not (Path(sys.prefix).resolve().parent / ".vulkan").is_dir():
        pytest.skip("not a venv made by make install")
    assert _venv_hook().is_file(), f"make install did not write {_venv_hook()}"
    assert _venv_hook().read_text() == _vulkan.startup_hook_line()
    res = subprocess.run([sys.executable, "-c", RECORD.format(out=str(tmp_path))], capture_output=True,
                         text=True, env=_clean_env(), timeout=300)
    assert res.returncode == 0 and "RECORDED" in res.stdout, res.stderr[-3000:]
    res = subprocess.run([sys.executable, "-m", "mani_skill.trajectory.replay_trajectory", "--traj-path",
                          str(tmp_path / "traj.h5"), "-o", "state", "--save-traj", "--allow-failure"],
                         capture_output=True, text=True, env=_clean_env(), timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert list(tmp_path.glob("traj.state.*.h5")), sorted(p.name for p in tmp_path.iterdir())
