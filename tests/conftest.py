"""Shared fixtures: small FastDrawer categories and demos recorded on the spot."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sb3_gasil  # noqa: F401  (registers envs and policy aliases)
from sb3_gasil.demos import DemoDataset, record_expert_demos, save_demos
from sb3_gasil.envs import FAST_DRAWER_ID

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


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
