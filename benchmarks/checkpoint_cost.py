"""What a checkpoint costs: seconds to write and to load, and bytes on disk, for a full point-cloud replay.

A GAILSAC point-cloud model on GASIL-FastDrawer-v0 (256 points, the CPU profiles' size) whose
compact replay buffer holds ``transitions`` transitions (200k by default: the CPU point-cloud
profile's buffer). The buffer is filled by copying real rollout transitions round-robin, so its
contents compress and pickle like a real run's.

    python -m benchmarks.checkpoint_cost [--transitions 200000]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_gasil  # noqa: F401
from sb3_gasil import GAILSAC
from sb3_gasil.data.demos import record_expert_demos
from sb3_gasil.envs import make
from sb3_gasil.experiments.checkpoints import load_checkpoint, save_checkpoint

ENV_KWARGS = dict(obs_mode="pointcloud", n_points=256, n_train=4, n_heldout=2)
N_ENVS = 8


def run(quick: bool = False, transitions: int = 200_000) -> dict[str, Any]:
    transitions = 4000 if quick else transitions
    demos = record_expert_demos(make("GASIL-FastDrawer-v0", **ENV_KWARGS), 2, seed=0)
    venv = DummyVecEnv([lambda: make("GASIL-FastDrawer-v0", **ENV_KWARGS) for _ in range(N_ENVS)])
    model = GAILSAC("PointCloudPolicy", venv, expert_demos=demos, buffer_size=transitions, learning_starts=10**9,
                    seed=0, policy_kwargs=dict(net_arch=[128, 128], features_extractor_kwargs=dict(width=32)),
                    disc_kwargs=dict(width=32), slot_capacity="auto", expert_buffer_size="auto")
    model.learn(256)  # real transitions, no updates
    rb = model.replay_buffer
    filled = rb.pos
    rows = rb.buffer_size
    for name in ("actions", "rewards", "dones", "timeouts"):
        arr = getattr(rb, name)
        arr[filled:] = np.resize(arr[:filled], arr[filled:].shape)
    for arr in rb.observations.values():
        arr[filled:] = np.resize(arr[:filled], arr[filled:].shape)
    rb.pos, rb.full = 0, True
    tmp = Path(tempfile.mkdtemp(prefix="ckpt_bench_"))
    try:
        t0 = time.perf_counter()
        path = save_checkpoint(model, tmp)
        save_s = time.perf_counter() - t0
        sizes = {p.name: p.stat().st_size for p in path.iterdir()}
        t0 = time.perf_counter()
        load_checkpoint(path, device="cpu")
        load_s = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "transitions": int(rows * N_ENVS), "n_points": ENV_KWARGS["n_points"], "save_seconds": round(save_s, 2),
        "load_seconds": round(load_s, 2), "total_mib": round(sum(sizes.values()) / 2**20, 1),
        "replay_mib": round(sizes["replay_buffer.pkl"] / 2**20, 1),
        "replay_bytes_per_transition": round(sizes["replay_buffer.pkl"] / (rows * N_ENVS), 1),
        "files_mib": {k: round(v / 2**20, 2) for k, v in sizes.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--transitions", type=int, default=200_000)
    args = parser.parse_args()
    print(json.dumps(run(transitions=args.transitions), indent=1))


if __name__ == "__main__":
    main()
