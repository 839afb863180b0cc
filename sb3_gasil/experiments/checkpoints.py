"""Checkpoints that hold everything a run needs to go on, written so that a crash never leaves half of one.

A checkpoint is a directory ``step_<num_timesteps>/`` holding

- ``model.zip``: SB3's zip (policy, critics, optimizers, entropy coefficient, the discriminator and
  its optimizer, schedule position and alpha, the D-phase counters, self-imitation counters, the
  CLIB slots' ids);
- ``replay_buffer.pkl``: the replay buffer;
- ``expert_buffer.pkl`` and ``generated_buffer.pkl``: B_E (every slot, demos and pushed episodes)
  and B_G (the transitions since the last D phase), with their sampling generators;
- ``bc_demo_store.pkl``: the demonstrations of the actor's behaviour-cloning term, when it has them;
- ``state.pkl``: the global RNG states (python, numpy - SB3's replay sampling uses it - and torch),
  the action space's generator, the self-imitation callback's running episodes, and the envs
  themselves where they can be pickled (a ``DummyVecEnv`` of pure-Python envs such as FastDrawer);
- ``run.<name>``: copies of the run's own files as they stood at this step, where the caller names them
  (``run_files``: ``progress.csv``, ``best_model.zip``...), so that a resume after a kill at any later moment
  puts them back as they were here (:func:`restore_run_files`) and rows past this step are not kept twice;
- ``manifest.json``, written last, naming every file and its size.

Everything is written into a hidden ``.step_<n>.partial-<pid>/`` directory that is renamed into
place after the manifest, so :func:`latest_checkpoint` only ever sees whole checkpoints.

Resuming from a checkpoint whose envs were saved continues the run exactly: the same parameters
and buffers as a run that never stopped (``tests/test_checkpoints.py`` checks it bit for bit for
Methods I and V). Envs that cannot be pickled (SAPIEN scenes, ``SubprocVecEnv``) are made afresh and
reset, so the episodes in flight at the checkpoint are lost and the run goes on from there.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import random
import re
import shutil
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_gasil.common.atomic import atomic_write, atomic_write_text, fsync_dir

MANIFEST = "manifest.json"
#: the behaviour-cloning term's demonstrations (``bc_term.source="demos"``), when the model has them
BC_DEMO_STORE = "bc_demo_store.pkl"
FORMAT = 1
_STEP_DIR = re.compile(r"^step_(\d+)$")


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, incomplete or of another format."""


def _algorithms() -> dict[str, type[BaseAlgorithm]]:
    from sb3_gasil.algorithms.bc import BC
    from sb3_gasil.algorithms.gail_sac import GAILSAC
    from sb3_gasil.algorithms.gail_tqc import GAILTQC
    from sb3_gasil.algorithms.sacfd import SACfD

    return {cls.__name__: cls for cls in (GAILSAC, GAILTQC, SACfD, BC)}


def _pickled_envs(env: Optional[VecEnv]) -> Optional[bytes]:
    """The envs of a ``DummyVecEnv``, pickled, or ``None`` when they cannot be (they are then reset on resume)."""
    if not isinstance(env, DummyVecEnv):
        return None
    import cloudpickle

    try:
        return cloudpickle.dumps(env.envs)
    except Exception:  # noqa: BLE001  (any env that refuses pickling - a SAPIEN scene - is simply made afresh)
        return None


def _rng_state(model: BaseAlgorithm) -> dict[str, Any]:
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": th.get_rng_state(),
        "action_space": model.action_space.np_random.bit_generator.state,
    }
    if th.cuda.is_available():
        state["torch_cuda"] = th.cuda.get_rng_state_all()
    return state


def _set_rng_state(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    th.set_rng_state(state["torch"])
    model.action_space.np_random.bit_generator.state = state["action_space"]
    if "torch_cuda" in state and th.cuda.is_available():
        th.cuda.set_rng_state_all(state["torch_cuda"])


RUN_FILE_PREFIX = "run."
RUN_STATE = "run_state.json"


def read_run_state(checkpoint: Union[str, Path]) -> Optional[dict[str, Any]]:
    """The ``run_state`` a checkpoint was saved with, or ``None``."""
    path = Path(checkpoint) / RUN_STATE
    return json.loads(path.read_text()) if path.is_file() else None


def save_checkpoint(model: BaseAlgorithm, directory: Union[str, Path], keep: Optional[int] = None,
                    save_envs: bool = True, run_files: Sequence[Union[str, Path]] = (),
                    run_state: Optional[dict[str, Any]] = None) -> Path:
    """Write a whole checkpoint of ``model`` into ``directory/step_<num_timesteps>/``.

    Call it between two iterations (:class:`CheckpointCallback` does, at the start of a rollout):
    then the replay buffer, B_G and the counters agree with each other.

    :param keep: keep only the newest ``keep`` checkpoints in ``directory`` (``None``: all)
    :param save_envs: pickle the envs where possible; ``False`` when the model stopped inside a
        rollout (its envs are then a step ahead of it, and a resume must reset them)
    :param run_files: files of the run to keep as they are now (those that exist; their names must differ),
        put back by :func:`restore_run_files`. The model's logger is flushed first, so that its CSV holds
        every row written so far.
    :param run_state: what the caller needs to go on besides the model (JSON: its evaluation curves, the
        training seconds so far...), read back by :func:`read_run_state`
    :return: the checkpoint's directory
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    name = f"step_{model.num_timesteps:09d}"
    tmp = directory / f".{name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        model.save(tmp / "model.zip")
        if getattr(model, "replay_buffer", None) is not None:
            with atomic_write(tmp / "replay_buffer.pkl") as f:
                pickle.dump(model.replay_buffer, f, protocol=pickle.HIGHEST_PROTOCOL)  # type: ignore[attr-defined]
        adversary = getattr(model, "adversary", None)
        if adversary is not None:
            adversary.expert_buffer.save(tmp / "expert_buffer.pkl")
            adversary.generated_buffer.save(tmp / "generated_buffer.pkl")
        bc_store = getattr(model, "bc_demo_store", None)
        if bc_store is not None:
            bc_store.save(tmp / BC_DEMO_STORE)
        envs = _pickled_envs(model.get_env()) if save_envs else None
        callback = getattr(model, "self_imitation_callback", None)
        state = {
            "rng": _rng_state(model),
            "envs": envs,
            "self_imitation": callback.checkpoint_state() if callback is not None else None,
        }
        with atomic_write(tmp / "state.pkl") as f:
            pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
        kept_run_files = _copy_run_files(model, run_files, tmp)
        if run_state is not None:
            atomic_write_text(tmp / RUN_STATE, json.dumps(run_state))
        import stable_baselines3

        from sb3_gasil.version import __version__

        manifest = {
            "format": FORMAT,
            "algo": type(model).__name__,
            "num_timesteps": int(model.num_timesteps),
            "envs_saved": envs is not None,
            "run_files": kept_run_files,
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "versions": {"sb3_gasil": __version__, "stable_baselines3": stable_baselines3.__version__,
                         "torch": th.__version__},
            "files": {p.name: p.stat().st_size for p in sorted(tmp.iterdir())},
        }
        atomic_write_text(tmp / MANIFEST, json.dumps(manifest, indent=1))
        fsync_dir(tmp)
        final = directory / name
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        fsync_dir(directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if keep is not None:
        for old in list_checkpoints(directory)[:-keep]:
            shutil.rmtree(old, ignore_errors=True)
    return final


def _copy_run_files(model: BaseAlgorithm, run_files: Sequence[Union[str, Path]], into: Path) -> list[str]:
    """Copy the run's files that exist into ``into`` as ``run.<name>``; the names of those copied."""
    logger = getattr(model, "_logger", None)
    for fmt in getattr(logger, "output_formats", ()):
        flush = getattr(getattr(fmt, "file", None), "flush", None)
        if flush is not None:
            flush()
    names = [Path(p).name for p in run_files]
    if len(set(names)) != len(names):
        raise ValueError(f"run_files: expected distinct file names, got {names}")
    kept = []
    for path in map(Path, run_files):
        if path.is_file():
            shutil.copyfile(path, into / f"{RUN_FILE_PREFIX}{path.name}")
            kept.append(path.name)
    return kept


def restore_run_files(checkpoint: Union[str, Path], run_dir: Union[str, Path], names: Sequence[str]) -> list[str]:
    """Put the run's files back as they were at the checkpoint: each of ``names`` the checkpoint kept is
    copied into ``run_dir`` (atomically), and each it did not keep is removed there (it was written after the
    checkpoint, by a run that then died). A checkpoint written before run files were kept changes nothing.

    :returns: the names put back
    """
    checkpoint, run_dir = Path(checkpoint), Path(run_dir)
    manifest = read_manifest(checkpoint)
    if "run_files" not in manifest:
        return []
    kept = set(manifest["run_files"])
    restored = []
    for name in names:
        target = run_dir / name
        if name in kept:
            with atomic_write(target) as f:
                f.write((checkpoint / f"{RUN_FILE_PREFIX}{name}").read_bytes())
            restored.append(name)
        elif target.exists():
            target.unlink()
    return restored


def read_manifest(checkpoint: Union[str, Path]) -> dict[str, Any]:
    """The manifest of a whole checkpoint; raises :class:`CheckpointError` naming what is wrong."""
    checkpoint = Path(checkpoint)
    path = checkpoint / MANIFEST
    if not path.is_file():
        raise CheckpointError(f"{checkpoint}: no {MANIFEST} (not a checkpoint, or one whose writing was cut off)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: not valid JSON ({err})") from err
    if manifest.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format {manifest.get('format')!r}, this version reads {FORMAT}")
    for name, size in manifest["files"].items():
        f = checkpoint / name
        if not f.is_file():
            raise CheckpointError(f"{checkpoint}: {name} is listed in the manifest but missing")
        if f.stat().st_size != size:
            raise CheckpointError(f"{checkpoint}: {name} has {f.stat().st_size} bytes, the manifest says {size}")
    return manifest


def list_checkpoints(directory: Union[str, Path]) -> list[Path]:
    """The whole checkpoints in ``directory``, oldest first (partial ones are never listed)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = []
    for p in directory.iterdir():
        m = _STEP_DIR.match(p.name)
        if m and (p / MANIFEST).is_file():
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def latest_checkpoint(directory: Union[str, Path]) -> Optional[Path]:
    """The newest whole checkpoint in ``directory`` (or in its ``checkpoints/``), or ``None``."""
    directory = Path(directory)
    for where in (directory, directory / "checkpoints"):
        found = list_checkpoints(where)
        if found:
            return found[-1]
    return None


def load_checkpoint(path: Union[str, Path], env: Optional[VecEnv] = None, device: Union[str, th.device] = "auto",
                    **kwargs: Any) -> BaseAlgorithm:
    """Rebuild the model of a checkpoint, ready to ``learn(..., reset_num_timesteps=False)``.

    :param path: a checkpoint directory, or a directory holding checkpoints (the newest is taken)
    :param env: the envs to go on with; default: the saved envs when they were saved. Given envs
        (or envs that could not be saved) are reset, so the episodes in flight are lost.
    :param kwargs: passed to the algorithm's ``load`` (e.g. ``expert_demos``)
    """
    path = Path(path)
    checkpoint = path if (path / MANIFEST).is_file() else latest_checkpoint(path)
    if checkpoint is None:
        raise CheckpointError(f"{path}: no checkpoint here (expected step_<n>/ directories with a {MANIFEST})")
    manifest = read_manifest(checkpoint)
    algos = _algorithms()
    if manifest["algo"] not in algos:
        raise CheckpointError(f"{checkpoint}: algorithm {manifest['algo']!r} is not one of {sorted(algos)}")
    with open(checkpoint / "state.pkl", "rb") as f:
        state = pickle.load(f)
    restored_envs = env is None and state["envs"] is not None
    if restored_envs:
        import cloudpickle

        envs = cloudpickle.loads(state["envs"])
        env = DummyVecEnv([lambda e=e: e for e in envs])  # type: ignore[misc]
    model = algos[manifest["algo"]].load(checkpoint / "model.zip", env=env, device=device,
                                         force_reset=not restored_envs, **kwargs)
    if (checkpoint / "replay_buffer.pkl").is_file():
        model.load_replay_buffer(checkpoint / "replay_buffer.pkl", truncate_last_traj=False)  # type: ignore[attr-defined]
    adversary = getattr(model, "adversary", None)
    if adversary is not None:
        model.load_expert_buffer(checkpoint / "expert_buffer.pkl")  # type: ignore[attr-defined]
        adversary.generated_buffer = type(adversary.generated_buffer).load(checkpoint / "generated_buffer.pkl",
                                                                           device=model.device)
        if (checkpoint / BC_DEMO_STORE).is_file():
            model.load_bc_demo_store(checkpoint / BC_DEMO_STORE)  # type: ignore[attr-defined]
    callback = getattr(model, "self_imitation_callback", None)
    if callback is not None and state["self_imitation"] is not None:
        callback.load_checkpoint_state(state["self_imitation"] if restored_envs else
                                       {**state["self_imitation"], "running": None})
    # Last: building the networks above drew from the global generators.
    _set_rng_state(model, state["rng"])
    return model


class CheckpointCallback(BaseCallback):
    """Write a checkpoint every ``save_freq`` env steps, at the start of a rollout (between iterations).

    :param save_freq: env steps between checkpoints
    :param directory: where the ``step_<n>/`` directories go
    :param keep: how many of the newest to keep
    :param run_files: the run's files each checkpoint keeps a copy of (:func:`save_checkpoint`)
    :param run_state: called at each checkpoint for the caller's own state to keep in it (:func:`save_checkpoint`)
    """

    def __init__(self, save_freq: int, directory: Union[str, Path], keep: Optional[int] = 2, verbose: int = 0,
                 run_files: Sequence[Union[str, Path]] = (),
                 run_state: Optional[Callable[[], dict[str, Any]]] = None) -> None:
        super().__init__(verbose)
        self.run_files = list(run_files)
        self.run_state = run_state
        if save_freq < 1:
            raise ValueError(f"save_freq: expected >= 1 env steps, got {save_freq}")
        self.save_freq = int(save_freq)
        self.directory = Path(directory)
        self.keep = keep
        self.last_saved = 0
        self.saved: list[Path] = []

    def _on_training_start(self) -> None:
        self.last_saved = self.model.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps - self.last_saved >= self.save_freq:
            self.save()

    def save(self) -> Path:
        path = save_checkpoint(self.model, self.directory, keep=self.keep, run_files=self.run_files,
                               run_state=self.run_state() if self.run_state is not None else None)
        self.last_saved = self.model.num_timesteps
        self.saved.append(path)
        if self.verbose:
            print(f"checkpoint: {path}")
        return path

    def _on_step(self) -> bool:
        return True


class StopOnSignal(BaseCallback):
    """Ends ``learn`` at the next env step after SIGINT or SIGTERM, so that the caller can write a checkpoint.

    A second signal stops at once (``KeyboardInterrupt``). Use it with :meth:`installed`::

        stop = StopOnSignal()
        with stop.installed():
            model.learn(n, callback=stop)
        if stop.received is not None:
            save_checkpoint(model, "checkpoints", save_envs=False)
    """

    def __init__(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM), verbose: int = 0) -> None:
        super().__init__(verbose)
        self.signals = signals
        self.received: Optional[int] = None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is not None:
            raise KeyboardInterrupt
        self.received = signum
        print(f"\n{signal.Signals(signum).name}: stopping after this env step (again to stop at once)", flush=True)

    @contextlib.contextmanager
    def installed(self) -> Iterator[StopOnSignal]:
        previous = {s: signal.signal(s, self._handle) for s in self.signals}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)

    def _on_step(self) -> bool:
        return self.received is None
