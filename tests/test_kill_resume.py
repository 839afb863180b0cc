"""A run killed (SIGKILL) at any moment and resumed ends with the files of a run that never stopped."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sb3_gasil.experiments.cli import main

TINY = (
    "GASIL-FastDrawer-v0:\n"
    "  env_kwargs: {obs_mode: state, n_train: 3, n_heldout: 2}\n"
    "  n_envs: 2\n  n_timesteps: 600\n  method: IV\n  policy: MlpPolicy\n  log_interval: 2\n"
    "  demos: {episodes_per_instance: 1}\n"
    "  hyperparams: {learning_starts: 100, batch_size: 16, disc_batch_size: 16, buffer_size: 4000, gradient_steps: 1,\n"
    "                policy_kwargs: {net_arch: [16, 16]}}\n"
    "  eval: {episodes_per_instance: 1, min_episodes: 2}\n"
)
TRAIN = ["--checkpoint-freq", "150", "--eval-freq", "300"]
#: columns that differ between two runs of the same seed (wall time)
CLOCK = ("time/fps", "time/time_elapsed")


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def _columns(path: Path) -> dict[str, list[str]]:
    header, body = _rows(path)
    assert all(len(r) == len(header) for r in body), f"{path}: rows of {sorted({len(r) for r in body})} fields under " \
                                                     f"a header of {len(header)}"
    return {k: [r[i] for r in body] for i, k in enumerate(header) if k not in CLOCK}


def _scalars(run: Path, tag: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run))  # every events file of the directory, in order, as TensorBoard reads them
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars(tag)]


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 120.0, poll: float = 0.005) -> None:
    end = time.time() + timeout
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (exit {proc.returncode}) before the moment to kill it came")
        if time.time() > end:
            raise AssertionError("timed out waiting for the moment to kill the run")
        time.sleep(poll)


def _start(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "sb3_gasil.experiments.cli", "train", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _kill(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)


def test_sigkill_at_random_moments_then_resume_gives_the_files_of_a_run_that_never_stopped(tmp_path):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(TINY)
    full, killed = tmp_path / "full", tmp_path / "killed"
    assert main(["train", "--config", str(cfg), "--out", str(full), *TRAIN]) == 0
    checkpoints = killed / "checkpoints"

    def saved() -> list[str]:
        return sorted(p.name for p in checkpoints.glob("step_*")) if checkpoints.is_dir() else []

    rng = np.random.default_rng(0)
    moments = []
    # 1. before the first checkpoint (the resume starts the run again from step 0)
    proc = _start(["--config", str(cfg), "--out", str(killed), *TRAIN])
    _wait_for(lambda: (killed / "run.json").is_file(), proc)
    _kill(proc)
    moments.append("before any checkpoint")
    assert json.loads((killed / "run.json").read_text())["checkpoint_freq"] == 150  # what the resume goes on with
    # 2. while a checkpoint is being written (its hidden .partial directory exists)
    proc = _start(["--resume", str(killed)])
    _wait_for(lambda: any(p.name.startswith(".step_") for p in checkpoints.glob(".*")) if checkpoints.is_dir()
              else False, proc, poll=0.001)
    _kill(proc)
    moments.append(f"during a save (whole ones: {saved()})")
    # 3-4. at random moments after a new whole checkpoint: in an env step, an update or an evaluation
    for _ in range(2):
        before = saved()
        proc = _start(["--resume", str(killed)])
        _wait_for(lambda before=before: bool(saved()) and saved()[-1] not in before, proc)
        time.sleep(float(rng.uniform(0.0, 1.5)))
        if proc.poll() is not None:
            break  # it finished first: nothing left to kill
        _kill(proc)
        moments.append(f"at random after {saved()[-1]}")
    assert main(["train", "--resume", str(killed)]) == 0, moments

    assert (killed / "results.json").is_file()
    a, b = _columns(full / "progress.csv"), _columns(killed / "progress.csv")
    assert sorted(a) == sorted(b)
    steps = [int(float(s)) for s in b["time/total_timesteps"]]
    assert steps == sorted(steps), f"a step logged twice, or out of order: {steps} ({moments})"
    for key in a:  # resumed from checkpoints whose envs were saved: the same numbers, row by row
        assert a[key] == b[key], (key, moments)
    for tag in ("eval/heldout_success", "disc/loss", "train/actor_loss"):
        assert _scalars(killed, tag) == _scalars(full, tag), (tag, moments)
    ra, rb = (json.loads((d / "results.json").read_text()) for d in (full, killed))
    assert rb["heldout_curve"] == ra["heldout_curve"] and rb["train_curve"] == ra["train_curve"]
    assert rb["best_model"] == ra["best_model"] and (killed / "best_model.zip").is_file()
    assert rb["success_heldout"] == ra["success_heldout"] and rb["gradient_updates"] == ra["gradient_updates"]
    assert 0 < rb["train_seconds"] < 5 * ra["train_seconds"] + 60


@pytest.mark.parametrize("kept", [True, False])
def test_kept_rows_drop_what_a_kill_cut_off_and_what_came_after_the_step(tmp_path, kept):
    from sb3_gasil.experiments.resumed_logs import kept_rows

    path = tmp_path / "progress.csv"
    path.write_text("a,time/total_timesteps\n1,100\n2,200\n3,300\n4,3" + ("" if kept else "00,9\n"))
    header, rows = kept_rows(path, 200)
    assert header == ["a", "time/total_timesteps"] and rows == [["1", "100"], ["2", "200"]]
    assert kept_rows(tmp_path / "none.csv", 10) is None
