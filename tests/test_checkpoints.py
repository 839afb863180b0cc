"""Checkpoints: whole or absent, and a resumed run equal to one that never stopped."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_gasil import GAILSAC, METHODS
from sb3_gasil.common.atomic import atomic_write
from sb3_gasil.data.demos import save_demos
from sb3_gasil.experiments.checkpoints import (
    CheckpointCallback,
    CheckpointError,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    read_manifest,
    save_checkpoint,
)

from .conftest import SMALL_STATE, make_env

ROOT = Path(__file__).resolve().parent.parent
HYPER = dict(learning_starts=40, batch_size=32, disc_batch_size=32, buffer_size=3000, expert_buffer_size=2000,
             slot_capacity=500, disc_train_freq=(2, "episode"), prefill_replay_with_demos=True,
             disc_kwargs=dict(flat_token_groups=[[0, 7], [7, 10], [10, 20]], width=16, flat_hidden=[16],
                              mlp_hidden=[16], n_heads=2),
             progressive_schedule=dict(unit="env_steps", stable_steps=60, growth_steps=100),
             policy_kwargs=dict(net_arch=[32]))


def _model(method: str, demos) -> GAILSAC:
    venv = DummyVecEnv([lambda: make_env(**SMALL_STATE) for _ in range(2)])
    return GAILSAC("MlpPolicy", venv, expert_demos=demos, seed=3, device="cpu", **METHODS[method], **HYPER)


def _fingerprint(model) -> dict[str, np.ndarray]:
    """Every number that decides what the run does next."""
    out = {f"policy.{k}": v.detach().cpu().numpy() for k, v in model.policy.state_dict().items()}
    out.update({f"disc.{k}": v.detach().cpu().numpy() for k, v in model.discriminator.state_dict().items()})
    out["log_ent_coef"] = model.log_ent_coef.detach().cpu().numpy()
    rb = model.replay_buffer
    n = rb.buffer_size if rb.full else rb.pos
    out["replay.obs"], out["replay.actions"] = rb.observations[:n], rb.actions[:n]
    buf = model.expert_buffer
    storages = list(buf.slots.values()) if hasattr(buf, "slots") else [buf.storage]
    for i, s in enumerate(storages):
        obs, actions = s.get(s.order())
        out[f"expert.{i}.obs"], out[f"expert.{i}.actions"] = obs, actions
    out["alpha"] = np.array(model.adversary.alpha)
    out["disc_updates"] = np.array(model.adversary.disc_updates_done)
    return out


RESUME = """
import json, sys
import numpy as np
import sb3_gasil
from sb3_gasil.experiments.checkpoints import load_checkpoint
import torch
ckpt, total, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
# The parent's thread count: CPU reductions split by thread, so another count changes float rounding.
torch.set_num_threads(int(sys.argv[4]))
model = load_checkpoint(ckpt, device="cpu")
model.learn(total - model.num_timesteps, reset_num_timesteps=False)
sys.path.insert(0, {root!r})
from tests.test_checkpoints import _fingerprint
np.savez(out, num_timesteps=model.num_timesteps, pushed=model.self_imitation_callback.pushed_episodes
         if model.self_imitation_callback else -1, **_fingerprint(model))
"""


@pytest.mark.parametrize("method", ["I", "V"])
def test_resumed_run_equals_one_that_never_stopped(tmp_path, state_demos, method):
    total, every = 320, 160
    straight = _model(method, state_demos)
    ckpts = CheckpointCallback(every, tmp_path / "ckpt", keep=None)
    straight.learn(total, callback=ckpts)
    assert [read_manifest(p)["num_timesteps"] for p in ckpts.saved] == [160]
    manifest = read_manifest(ckpts.saved[0])
    assert manifest["envs_saved"] and manifest["algo"] == "GAILSAC"
    # Load in a fresh process (nothing shared with this one but the files) and run to the same total.
    out = tmp_path / "resumed.npz"
    import torch as th

    res = subprocess.run([sys.executable, "-c", RESUME.format(root=str(ROOT)), str(ckpts.saved[0]), str(total), str(out),
                          str(th.get_num_threads())],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    resumed = dict(np.load(out))
    assert int(resumed.pop("num_timesteps")) == straight.num_timesteps
    pushed = int(resumed.pop("pushed"))
    if method == "V":
        assert pushed == straight.self_imitation_callback.pushed_episodes
    expected = _fingerprint(straight)
    assert sorted(resumed) == sorted(expected)
    assert straight.adversary.disc_updates_done > 0 and straight._n_updates > 0
    for key, value in expected.items():
        np.testing.assert_array_equal(resumed[key], value, err_msg=key)


def test_a_checkpoint_holds_every_buffer_and_lists_them(tmp_path, state_demos):
    model = _model("V", state_demos)
    model.learn(100)
    path = save_checkpoint(model, tmp_path)
    manifest = read_manifest(path)
    assert set(manifest["files"]) == {"model.zip", "replay_buffer.pkl", "expert_buffer.pkl", "generated_buffer.pkl",
                                      "state.pkl"}
    assert manifest["num_timesteps"] == model.num_timesteps == int(path.name.split("_")[1])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temp files left"
    loaded = load_checkpoint(tmp_path, env=DummyVecEnv([lambda: make_env(**SMALL_STATE) for _ in range(2)]))
    assert len(loaded.expert_buffer) == len(model.expert_buffer)
    assert len(loaded.adversary.generated_buffer) == len(model.adversary.generated_buffer)
    assert loaded.replay_buffer.size() == model.replay_buffer.size()
    loaded.learn(20, reset_num_timesteps=False)  # given envs are reset and the run goes on


def test_keep_prunes_old_checkpoints_and_partial_ones_are_never_listed(tmp_path, state_demos):
    model = _model("I", state_demos)
    for _ in range(3):
        model.learn(50, reset_num_timesteps=False)
        save_checkpoint(model, tmp_path, keep=2)
    found = list_checkpoints(tmp_path)
    assert len(found) == 2 and found[-1] == latest_checkpoint(tmp_path)
    (tmp_path / ".step_000009999.partial-1").mkdir()
    (tmp_path / "step_000099999").mkdir()  # a directory without a manifest: not a checkpoint
    assert latest_checkpoint(tmp_path) == found[-1]


def test_damaged_checkpoints_are_refused_with_the_file_named(tmp_path, state_demos):
    model = _model("I", state_demos)
    model.learn(50)
    path = save_checkpoint(model, tmp_path)
    with open(path / "replay_buffer.pkl", "ab") as f:
        f.write(b"junk")
    with pytest.raises(CheckpointError, match=r"replay_buffer.pkl has \d+ bytes, the manifest says \d+"):
        load_checkpoint(path)
    (path / "replay_buffer.pkl").unlink()
    with pytest.raises(CheckpointError, match="replay_buffer.pkl is listed in the manifest but missing"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="no checkpoint here"):
        load_checkpoint(tmp_path / "nothing")


KILLED = """
import sys, time
sys.path.insert(0, {root!r})
from sb3_gasil.experiments import checkpoints
from sb3_gasil.data.demos import load_demos
from tests.test_checkpoints import _model
model = _model("I", load_demos(sys.argv[1]))
model.learn(60)
checkpoints.save_checkpoint(model, sys.argv[2])
print("SAVED", flush=True)
model.learn(60, reset_num_timesteps=False)
real_save = model.adversary.expert_buffer.save
def slow_save(path):
    real_save(path)
    print("WRITING", flush=True)
    time.sleep(60)
model.adversary.expert_buffer.save = slow_save
checkpoints.save_checkpoint(model, sys.argv[2])
"""


def test_a_process_killed_mid_checkpoint_leaves_the_previous_one_loadable(tmp_path, state_demos):
    demos = save_demos(state_demos, tmp_path / "demos.h5")
    proc = subprocess.Popen([sys.executable, "-c", KILLED.format(root=str(ROOT)), str(demos), str(tmp_path / "ck")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    lines = []
    try:
        for line in proc.stdout:  # type: ignore[union-attr]
            lines.append(line.strip())
            if line.startswith("WRITING"):
                proc.send_signal(signal.SIGKILL)
                break
    finally:
        proc.wait(timeout=60)
    assert lines[-2:] == ["SAVED", "WRITING"], (lines, proc.stderr.read()[-2000:])  # type: ignore[union-attr]
    partial = [p for p in (tmp_path / "ck").iterdir() if p.name.startswith(".")]
    assert partial, "the killed write left its partial directory (and only that)"
    ckpt = latest_checkpoint(tmp_path / "ck")
    assert ckpt is not None and read_manifest(ckpt)["num_timesteps"] == 60
    model = load_checkpoint(ckpt)
    assert model.num_timesteps == 60


def test_atomic_write_leaves_nothing_when_the_disk_fills(tmp_path):
    target = tmp_path / "buffer.pkl"
    target.write_bytes(b"old")
    with pytest.raises(OSError, match="No space left"):
        with atomic_write(target) as f:
            f.write(b"new, half")
            raise OSError(28, "No space left on device")
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["buffer.pkl"]


def test_model_save_is_atomic(tmp_path, state_demos, monkeypatch):
    model = _model("I", state_demos)
    model.save(tmp_path / "m")
    good = (tmp_path / "m.zip").read_bytes()

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("stable_baselines3.common.save_util.th.save", full_disk)
    with pytest.raises(OSError):
        model.save(tmp_path / "m.zip")
    assert (tmp_path / "m.zip").read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"]


def test_a_checkpoint_written_on_cuda_loads_on_cpu(tmp_path, state_demos):
    """Simulated on a CPU machine: the buffers say cuda and the RNG state carries CUDA generators."""
    import pickle

    import torch as th

    model = _model("IV", state_demos)
    model.learn(60)
    cuda = th.device("cuda")
    model.replay_buffer.device = cuda
    model.expert_buffer.device = cuda
    model.adversary.generated_buffer.device = cuda
    path = save_checkpoint(model, tmp_path)
    state_file = path / "state.pkl"
    state = pickle.loads(state_file.read_bytes())
    state["rng"]["torch_cuda"] = [th.zeros(16, dtype=th.uint8)]
    state_file.write_bytes(pickle.dumps(state))
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["files"]["state.pkl"] = state_file.stat().st_size
    (path / "manifest.json").write_text(json.dumps(manifest))
    loaded = load_checkpoint(path, device="cpu")
    cpu = th.device("cpu")
    assert loaded.device == cpu
    assert loaded.replay_buffer.device == cpu and loaded.expert_buffer.device == cpu
    assert loaded.adversary.generated_buffer.device == cpu
    loaded.learn(20, reset_num_timesteps=False)


CLOUD_RESUME = """
import sys
import numpy as np
import sb3_gasil
from sb3_gasil.experiments.checkpoints import load_checkpoint
import torch
ckpt, total, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
torch.set_num_threads(int(sys.argv[4]))
model = load_checkpoint(ckpt, device="cpu")
model.learn(total - model.num_timesteps, reset_num_timesteps=False)
sys.path.insert(0, {root!r})
from tests.test_checkpoints import _cloud_fingerprint
np.savez(out, **_cloud_fingerprint(model))
"""


def _cloud_fingerprint(model) -> dict[str, np.ndarray]:
    """Parameters (policy, target encoder included, and D), the optimizers' moments and the entropy coefficient."""
    out = {f"policy.{k}": v.detach().cpu().numpy() for k, v in model.policy.state_dict().items()}
    out.update({f"disc.{k}": v.detach().cpu().numpy() for k, v in model.discriminator.state_dict().items()})
    for name, optimizer in (("actor", model.actor.optimizer), ("critic", model.critic.optimizer)):
        for i, state in enumerate(optimizer.state_dict()["state"].values()):
            out[f"{name}_opt.{i}"] = state["exp_avg_sq"].cpu().numpy()
    out["log_ent_coef"] = model.log_ent_coef.detach().cpu().numpy()
    out["n_updates"] = np.array(model._n_updates)
    return out


def test_resumed_run_with_the_shared_critic_encoder_equals_one_that_never_stopped(tmp_path, cloud_demos):
    from .conftest import SMALL_CLOUD, TINY_DISC, TINY_EXTRACTOR

    total, every = 96, 48
    venv = DummyVecEnv([lambda: make_env(**SMALL_CLOUD) for _ in range(2)])
    straight = GAILSAC("PointCloudPolicy", venv, expert_demos=cloud_demos, seed=3, device="cpu", **METHODS["I"],
                       learning_starts=24, batch_size=16, disc_batch_size=16, buffer_size=500, expert_buffer_size=500,
                       gradient_steps=1, disc_train_freq=4, disc_kwargs=TINY_DISC,
                       policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32], encoder_layout="shared"))
    ckpts = CheckpointCallback(every, tmp_path / "ckpt", keep=None)
    straight.learn(total, callback=ckpts)
    out = tmp_path / "resumed.npz"
    import torch as th

    res = subprocess.run([sys.executable, "-c", CLOUD_RESUME.format(root=str(ROOT)), str(ckpts.saved[0]), str(total), str(out),
                          str(th.get_num_threads())], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    resumed, expected = dict(np.load(out)), _cloud_fingerprint(straight)
    assert sorted(resumed) == sorted(expected) and straight._n_updates > 0
    assert any(k.startswith("policy.critic_target.features_extractor") for k in expected)
    for key, value in expected.items():
        np.testing.assert_array_equal(resumed[key], value, err_msg=key)
