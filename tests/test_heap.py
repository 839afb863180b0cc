"""``sb3_gasil.keep_heap``: freed blocks stay with the process, and a run is the same number for number."""

from __future__ import annotations

import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sb3_gasil.common import heap

ROOT = Path(__file__).resolve().parent.parent
GLIBC = platform.libc_ver()[0] == "glibc"
needs_glibc = pytest.mark.skipif(not GLIBC, reason="keep_heap sets glibc's malloc; elsewhere it does nothing")

# Minor page faults of 10 rounds of four 8 MiB blocks allocated, written and freed: glibc's settings, then kept.
FAULTS = """
import resource, sys
import numpy as np
sys.path.insert(0, {root!r})
from sb3_gasil.common.heap import keep_heap

def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(10):
        blocks = [np.ones(1 << 21, dtype=np.float32) for _ in range(4)]
        del blocks
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

faults()
default = faults()
assert keep_heap()
faults()
print(default, faults())
"""

# A short point-cloud GAILSAC run (shared encoder, activations far above glibc's first mmap threshold) under
# the heap setting argv[1]; its parameters, optimizer moments and entropy coefficient saved to argv[3].
RUN = """
import sys
import numpy as np
sys.path.insert(0, {root!r})
from sb3_gasil.common import heap
kept = heap.apply(sys.argv[1])
assert kept == (sys.argv[1] == "kept")
import torch
torch.set_num_threads(1)
from stable_baselines3.common.vec_env import DummyVecEnv
from sb3_gasil import GAILSAC, METHODS, load_demos
from tests.conftest import SMALL_CLOUD, TINY_DISC, make_env
from tests.test_checkpoints import _cloud_fingerprint
venv = DummyVecEnv([lambda: make_env(**SMALL_CLOUD) for _ in range(2)])
model = GAILSAC("PointCloudPolicy", venv, expert_demos=load_demos(sys.argv[2]), seed=5, device="cpu", **METHODS["V"],
                learning_starts=32, batch_size=64, disc_batch_size=64, buffer_size=500, expert_buffer_size=500,
                gradient_steps=2, disc_train_freq=8, disc_kwargs=TINY_DISC,
                progressive_schedule=dict(unit="env_steps", stable_steps=40, growth_steps=40),
                policy_kwargs=dict(net_arch=[32], encoder_layout="shared",
                                   features_extractor_kwargs=dict(width=32, pointnet_hidden=(32,), state_hidden=(16,), n_heads=2)))
model.learn(112)
np.savez(sys.argv[3], **_cloud_fingerprint(model))
"""


@needs_glibc
def test_kept_heap_hands_freed_blocks_to_the_next_allocation_without_page_faults():
    res = subprocess.run([sys.executable, "-c", FAULTS.format(root=str(ROOT))], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    default, kept = map(int, res.stdout.split())
    # glibc's own settings give each round's 32 MiB back to the kernel: ~2,000 faults a round.
    assert default > 5_000
    assert kept < default / 20


@needs_glibc
def test_a_point_cloud_run_is_the_same_number_for_number_with_the_heap_kept(tmp_path, cloud_demo_file):
    prints = {}
    for mode in heap.MODES:
        out = tmp_path / f"{mode}.npz"
        res = subprocess.run([sys.executable, "-c", RUN.format(root=str(ROOT)), mode, str(cloud_demo_file), str(out)],
                             capture_output=True, text=True, cwd=ROOT, timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
        prints[mode] = dict(np.load(out))
    kept, default = prints["kept"], prints["default"]
    assert sorted(kept) == sorted(default)
    assert int(kept["n_updates"]) == (112 - 32) // 2 * 2  # a call per 2 env steps (2 envs), 2 updates each
    for key in default:
        np.testing.assert_array_equal(kept[key], default[key], err_msg=key)


def test_keep_heap_refuses_thresholds_glibc_cannot_take():
    with pytest.raises(ValueError, match="mmap_threshold: expected 1 to 33554432"):
        heap.keep_heap(mmap_threshold=64 * 1024 * 1024)
    with pytest.raises(ValueError, match="mmap_threshold"):
        heap.keep_heap(mmap_threshold=0)
    with pytest.raises(ValueError, match="trim_threshold: expected a positive"):
        heap.keep_heap(trim_threshold=-1)
    with pytest.raises(ValueError, match="heap: expected one of"):
        heap.apply("big")
    assert heap.apply("default") is False
    assert heap.keep_heap() is GLIBC


def test_the_cli_sets_the_heap_before_any_command(monkeypatch, tmp_path):
    from sb3_gasil.experiments import cli

    assert cli.build_parser().parse_args(["plot", "x"]).heap == "kept"
    calls = []
    monkeypatch.setattr(heap, "apply", lambda mode: calls.append(mode) or False)
    with pytest.raises(SystemExit, match="no run.json"):
        cli.main(["--heap", "default", "train", "--resume", str(tmp_path)])
    assert calls == ["default"]
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["--heap", "huge", "plot", "x"])
