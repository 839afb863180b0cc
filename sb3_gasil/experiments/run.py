"""One run of an experiment, start to finish: demos, model, training with evaluation and checkpoints, results.

:func:`run_experiment` is what ``sb3-gasil train`` does and what ``sb3-gasil ablate`` does for each
method, task and seed. A run directory holds

- ``config.yml`` and ``run.json`` (the config as run; method, seed, budget, git commit);
- ``demos.h5`` / ``.json`` when the demos were recorded on the spot;
- ``progress.csv`` and TensorBoard event files (SB3's logger: ``disc/*``, ``clib/*``, ``eval/*``, ...);
- ``checkpoints/step_<n>/`` with ``checkpoint_freq`` (the newest two are kept);
- ``best_model.zip`` and ``best_model.json``: the model of the best held-out evaluation during training;
- ``model.zip``, ``results.json`` (train and held-out success, per instance; deterministic and
  stochastic policy; the held-out curve) and ``training.png``.

``results.json`` is written last, so a directory that has it is a finished run.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import numpy as np

from sb3_gasil.experiments.zoo import ExperimentConfig

RESULTS = "results.json"
BEST_MODEL = "best_model.zip"
PROGRESS = "progress.csv"
#: the run's files that each checkpoint keeps as they were, and a resume puts back (then goes on writing)
RUN_FILES = (PROGRESS, BEST_MODEL, "best_model.json")
#: the fewest episodes of an evaluation during training, unless a config's ``eval.min_episodes`` says otherwise
DEFAULT_MIN_EVAL_EPISODES = 10


class Interrupted(RuntimeError):
    """Training was stopped by SIGINT / SIGTERM; a checkpoint was written (``checkpoint``)."""

    def __init__(self, checkpoint: Path, num_timesteps: int) -> None:
        super().__init__(f"interrupted at {num_timesteps} steps: checkpoint {checkpoint}")
        self.checkpoint = checkpoint
        self.num_timesteps = num_timesteps


def is_finished(out: Union[str, Path]) -> bool:
    return (Path(out) / RESULTS).is_file()


def run_experiment(
    config: ExperimentConfig,
    seed: int,
    out: Union[str, Path],
    demos: Any = None,
    total_timesteps: Optional[int] = None,
    checkpoint_freq: Optional[int] = None,
    eval_freq: Optional[int] = None,
    resume: bool = False,
    progress_bar: bool = False,
    outputs: tuple[str, ...] = ("stdout", "csv", "tensorboard"),
    verbose: int = 1,
    keep_best_model: bool = True,
    demo_cache: Optional[Union[str, Path]] = None,
    callbacks: Sequence[Any] = (),
) -> dict[str, Any]:
    """Train and evaluate one model of ``config`` into ``out``; returns (and writes) its results.

    :param demos: a :class:`~sb3_gasil.data.demos.DemoDataset` or ``.h5`` path; default: recorded on the spot
    :param total_timesteps: the budget (default: the config's)
    :param checkpoint_freq: env steps between checkpoints in ``out/checkpoints`` (default: none)
    :param eval_freq: steps between held-out (and train) evaluations during training, logged as
        ``eval/heldout_success`` and ``eval/train_success`` (default: the config's ``eval.freq``,
        else a tenth of the budget)
    :param resume: go on from the newest checkpoint in ``out`` (its ``config.yml`` and ``run.json`` win)
    :param outputs: SB3 logger formats
    :param keep_best_model: keep ``best_model.zip`` (and ``best_model.json``: its step and success), the model
        of the best held-out evaluation during training, so that a run that falls back after its peak still
        leaves its best model (its held-out success was selected on the held-out instances: optimistic)
    :param demo_cache: a :class:`~sb3_gasil.data.cache.DemoCache` directory for demos recorded on the spot
        (read there when a run recorded the same ones before; see :meth:`ExperimentConfig.record_demos`)
    :param callbacks: more SB3 callbacks for ``learn`` (after the evaluations'), e.g. an
        :class:`~sb3_gasil.adversarial.diagnostics.AdversarialDiagnosticsCallback`
    :raises Interrupted: on SIGINT / SIGTERM, after writing a checkpoint
    """
    from stable_baselines3.common.logger import configure

    from sb3_gasil.data.demos import load_demos, save_demos
    from sb3_gasil.experiments import checkpoints
    from sb3_gasil.experiments.callbacks import SuccessEvalCallback
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy
    from sb3_gasil.experiments.plotting import plot_training
    from sb3_gasil.experiments.resumed_logs import continue_logs, kept_rows

    out = Path(out)
    say = print if verbose else (lambda *a, **k: None)
    ckpt = None
    run_state: dict[str, Any] = {}
    if resume:
        if not (out / "run.json").is_file():
            raise FileNotFoundError(f"{out}: no run.json (not a directory that sb3-gasil train wrote)")
        run = json.loads((out / "run.json").read_text())
        config = ExperimentConfig.from_yaml(out / "config.yml")
        seed, total = int(run["seed"]), int(run["timesteps"])
        # The run's own settings win over what this call was given (a resume names the directory only).
        checkpoint_freq = run.get("checkpoint_freq", checkpoint_freq)
        eval_freq = run.get("eval_freq", eval_freq)
        keep_best_model = run.get("keep_best_model", keep_best_model)
        ckpt = checkpoints.latest_checkpoint(out / "checkpoints")
    if ckpt is not None:
        envs = None if checkpoints.read_manifest(ckpt)["envs_saved"] else config.make_train_venv(seed)
        model = checkpoints.load_checkpoint(ckpt, env=envs)
        # The run's files as they were at the checkpoint: what a killed run wrote after it is done again.
        checkpoints.restore_run_files(ckpt, out, RUN_FILES)
        run_state = checkpoints.read_run_state(ckpt) or {}
        say(f"resuming from {ckpt} at {model.num_timesteps} of {total} steps")
    else:
        if resume:  # killed before its first checkpoint: it starts again, from its own settings
            say(f"{out}: no whole checkpoint yet; starting the run again from step 0")
            demos = demos if demos is not None else run.get("demos")
            if demos is None and (out / "demos.h5").is_file():
                demos = out / "demos.h5"
        total = int(total_timesteps or config.budget) if not resume else total
        config.write_run_files(out, seed=seed, timesteps=total, checkpoint_freq=checkpoint_freq, eval_freq=eval_freq,
                               keep_best_model=keep_best_model,
                               demos=str(demos) if isinstance(demos, (str, Path)) else None)
        for name in RUN_FILES:  # a run started again keeps nothing of its first try
            (out / name).unlink(missing_ok=True)
        for events in out.glob("events.out.tfevents.*"):
            events.unlink()
        if isinstance(demos, (str, Path)):  # checked against the training envs' time limit, where the config sets one
            demos = load_demos(demos, max_episode_steps=config.env_kwargs.get("max_episode_steps"),
                               on_bad_episode=config.demos.get("on_bad_episode", "raise"))
        if demos is None:
            say(f"recording demonstrations on the spot ({config.demos_per_instance} per instance)...")
            demos = config.record_demos(seed=seed * 100_000, cache=demo_cache)
            save_demos(demos, out / "demos.h5", {"env_id": config.env_id, "env_kwargs": config.env_kwargs})
        model = config.build_model(seed, demos, verbose=verbose)
    formats = [f for f in outputs if verbose or f != "stdout"]
    rows = kept_rows(out / PROGRESS, model.num_timesteps) if ckpt is not None else None  # before configure empties it
    logger = configure(str(out), formats)
    if ckpt is not None:
        continue_logs(logger, rows, model.num_timesteps)
    model.set_logger(logger)

    freq = int(eval_freq or config.eval.get("freq", 0) or max(1, total // 10))
    best_path = out / BEST_MODEL if keep_best_model else None
    # At least eval.min_episodes episodes an evaluation (10 by default): one per instance on the category tasks,
    # ten on a one-task env, whose best model would otherwise be picked on single episodes.
    min_episodes = int(config.eval.get("min_episodes", DEFAULT_MIN_EVAL_EPISODES))
    evals = [SuccessEvalCallback(env, env.get_wrapper_attr("instance_ids")(split), freq, name=split,
                                 best_model_save_path=best_path if split == "heldout" else None,
                                 min_episodes=min_episodes)
             for split, env in (("heldout", config.make_env("heldout")), ("train", config.make_env("train")))]
    for callback in evals:
        if callback.name in run_state.get("evals", {}):
            callback.load_checkpoint_state(run_state["evals"][callback.name])
    seconds_before = float(run_state.get("train_seconds", 0.0))
    t0 = time.time()

    def state_now() -> dict[str, Any]:
        """What a checkpoint keeps besides the model: the curves and the training seconds so far."""
        return {"evals": {e.name: e.checkpoint_state() for e in evals},
                "train_seconds": seconds_before + time.time() - t0 - sum(sum(e.seconds) for e in evals)}

    run_files = [out / name for name in RUN_FILES]
    callbacks = [*evals, *callbacks]  # type: ignore[list-item]
    if checkpoint_freq:
        if config.algo == "bc":
            raise ValueError("checkpoint_freq: BC never steps an env; its runs are short enough to restart")
        callbacks.append(checkpoints.CheckpointCallback(checkpoint_freq, out / "checkpoints", keep=2,
                                                        run_files=run_files, run_state=state_now))
    stop = checkpoints.StopOnSignal()
    callbacks.append(stop)
    with stop.installed():
        model.learn(max(0, total - model.num_timesteps), callback=callbacks, progress_bar=progress_bar,
                    log_interval=500 if config.algo == "bc" else config.log_interval, reset_num_timesteps=ckpt is None)
    train_s = seconds_before + time.time() - t0 - sum(sum(e.seconds) for e in evals)
    if stop.received is not None:
        # Stopped inside a rollout: the envs are one step ahead of the model, so they are not kept.
        path = checkpoints.save_checkpoint(model, out / "checkpoints", save_envs=False, run_files=run_files,
                                           run_state=state_now())
        raise Interrupted(path, model.num_timesteps)
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    if isinstance(model, OffPolicyAlgorithm):
        model.dump_logs()  # the last values (clib/* too), whatever log_interval left pending
    model.save(out / "model.zip")

    episodes = int(config.eval.get("episodes_per_instance", 3))
    results: dict[str, Any] = {
        "env_id": config.env_id, "algo": config.algo, "method": config.method, "seed": seed, "timesteps": total,
        "train_seconds": train_s, "gradient_updates": int(getattr(model, "_n_updates", 0)),
        "heldout_curve": evals[0].curve, "train_curve": evals[1].curve,
        "heldout_curve_seconds": evals[0].curve_seconds,
        "best_model": None if evals[0].best is None else {
            "path": BEST_MODEL, "num_timesteps": evals[0].best[0], "heldout_success_during_training": evals[0].best[1]},
    }
    t0 = time.time()
    for split in ("train", "heldout"):
        env = config.make_env(split)
        ids = env.get_wrapper_attr("instance_ids")(split)
        for policy in ("det", "stoch"):
            rates = evaluate_success(model_policy(model, deterministic=policy == "det"), env, ids, episodes)
            key = f"success_{split}" if policy == "det" else f"success_{split}_stoch"
            results[key] = float(np.mean(list(rates.values())))
            results[f"{key}_per_instance"] = {str(k): v for k, v in rates.items()}
    results["eval_seconds"] = time.time() - t0
    adversary = getattr(model, "adversary", None)
    if adversary is not None:
        results["disc_updates"] = adversary.disc_updates_done
    plot = plot_training(out / "progress.csv", out / "training.png", title=f"{config.env_id} {config.label} seed {seed}")
    results["plot"] = str(plot) if plot else None
    tmp = out / (RESULTS + ".partial")
    tmp.write_text(json.dumps(results, indent=1))
    tmp.replace(out / RESULTS)
    summary = {k: v for k, v in results.items() if not k.endswith(("per_instance", "curve", "curve_seconds"))}
    say(json.dumps(summary, indent=1))
    say(f"model.zip, {RESULTS}, progress.csv, TensorBoard events{' and training.png' if plot else ''} in {out}",
        file=sys.stdout)
    return results
