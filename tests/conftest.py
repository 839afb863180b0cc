"""Shared fixtures: small FastDrawer categories and demos recorded on the spot; the suite's process layout."""

from __future__ import annotations

import os
from pathlib import Path

# Under pytest-xdist (make test) each worker's torch, and the processes it starts (the CLI, notebook kernels, study
# workers), gets its share of the cores: torch's default of every core in every worker would put several threads
# on each core, which slows torch's parallel loops many times over.
if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):
    _threads = str(max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"])))
    for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_name, _threads)

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

import sb3_gasil  # noqa: E402,F401  (registers envs and policy aliases)
from sb3_gasil.data.demos import DemoDataset, record_expert_demos, save_demos  # noqa: E402
from sb3_gasil.envs import FAST_DRAWER_ID  # noqa: E402

if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):
    torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))

SMALL_STATE = dict(obs_mode="state", n_train=4, n_heldout=2)
SMALL_CLOUD = dict(obs_mode="pointcloud", n_points=96, n_train=4, n_heldout=2)
TINY_EXTRACTOR = dict(width=16, pointnet_hidden=(16,), state_hidden=(16,), n_heads=2)
TINY_DISC = dict(width=16, pointnet_hidden=(16,), mlp_hidden=(32,), n_heads=2)


def make_env(**kwargs) -> gym.Env:
    return gym.make(FAST_DRAWER_ID, **kwargs)


@pytest.fixture(scope="session")
def state_demos() -> DemoDataset:
    return record_expert_demos(make_env(**SMALL_STATE), episodes_per_instance=2, seed=0)


@pytest.fixture(scope="session")
def cloud_demos() -> DemoDataset:
    return record_expert_demos(make_env(**SMALL_CLOUD), episodes_per_instance=2, seed=0)


@pytest.fixture()
def cloud_demo_file(cloud_demos: DemoDataset, tmp_path: Path) -> Path:
    return save_demos(cloud_demos, tmp_path / "drawer.h5", env_info={"env_id": FAST_DRAWER_ID, "env_kwargs": SMALL_CLOUD})


@pytest.fixture()
def state_demo_file(state_demos: DemoDataset, tmp_path: Path) -> Path:
    return save_demos(state_demos, tmp_path / "drawer_state.h5", env_info={"env_id": FAST_DRAWER_ID, "env_kwargs": SMALL_STATE})


_RENDERERS: list = []


@pytest.fixture(autouse=True)
def _sapien_renderer_kept(request: pytest.FixtureRequest) -> None:
    """SAPIEN drops its renderer with the last env that holds one, and the next camera env builds it again, slowly
    on the CPU Vulkan driver. The SAPIEN tests of a process share one: a render system held from the first of them
    to the end of the session. Only where ManiSkill renders on the CPU: with a GPU it renders there, and
    SAPIEN refuses a second render device."""
    if not _RENDERERS and request.node.get_closest_marker("maniskill") is not None and not torch.cuda.is_available():
        import sapien

        _RENDERERS.append(sapien.render.RenderSystem(sapien.Device("cpu")))


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


# The files that take longest (pytest --durations), run first: make test hands whole files to its workers in
# collection order, and a long file dealt out last would leave one worker running it alone.
LONGEST_FIRST = ("test_cli.py", "test_bench_harness.py", "test_notebooks.py", "test_maniskill_pointcloud.py",
                 "test_tuning_postgres.py", "test_paper_regime.py", "test_maniskill_tasks.py", "test_kill_resume.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order
