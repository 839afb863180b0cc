"""``sb3-gasil``: record demonstrations, train, evaluate.

::

    sb3-gasil demos --env GASIL-FastDrawer-v0 --episodes-per-instance 5 --out demos/fastdrawer.h5
    sb3-gasil demos --env GASIL-OpenCabinetDrawer-v0 --episodes-per-instance 5 --out demos/drawer.h5
    sb3-gasil train --config zoo_configs/fastdrawer.yml [--method V] [--seed 0] [--out runs/x]
    sb3-gasil evaluate --model runs/x/model.zip --env GASIL-FastDrawer-v0 --split heldout
    sb3-gasil tune --config zoo_configs/fastdrawer.yml --trials 20 --storage sqlite:///gasil.db
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np
import yaml

from sb3_gasil.zoo import ConfigError, ExperimentConfig


def _parse_env_kwargs(items: Sequence[str]) -> dict[str, Any]:
    """``key=value`` pairs, values parsed as YAML (so numbers and booleans keep their type)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"--env-kwargs: expected key=value, got {item!r}")
        key, value = item.split("=", 1)
        out[key] = yaml.safe_load(value)
    return out


def _progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", file=sys.stderr)


def cmd_demos(args: argparse.Namespace) -> int:
    from sb3_gasil.demos import load_demos, record_expert_demos, save_demos
    from sb3_gasil.envs import is_maniskill_id

    env_kwargs = _parse_env_kwargs(args.env_kwargs)
    if is_maniskill_id(args.env):
        from sb3_gasil.envs.maniskill.recording import record_demos

        bar = _progress_bar(0, "demos")
        done = [0]

        def progress_ms(n: int, total: int) -> None:
            bar.total = total
            bar.update(n - done[0])
            done[0] = n

        t0 = time.time()
        stats = record_demos(args.env, args.out, args.episodes_per_instance, args.split, args.seed,
                             instance_ids=args.instances or None, progress=progress_ms, **env_kwargs)
        bar.close()
        back = load_demos(args.out)
        print(
            f"wrote {stats['episodes']} successful episodes of {stats['attempts']} tried ({back.n_transitions} transitions, "
            f"{len(back.instance_ids)} instances) to {args.out} and {Path(args.out).with_suffix('.json')} "
            f"with RecordEpisode in {time.time() - t0:.1f} s"
        )
        return 0
    env = gym.make(args.env, **env_kwargs)
    n_ids = len(env.unwrapped.instance_ids(args.split))  # type: ignore[attr-defined]
    bar = _progress_bar(n_ids * args.episodes_per_instance, "demos")
    done = [0]

    def progress(n: int, total: int) -> None:
        bar.update(n - done[0])
        done[0] = n

    t0 = time.time()
    if args.instances:
        raise SystemExit("--instances: only for ManiSkill tasks; pass --env-kwargs instance_ids=[...] to a numpy env")
    dataset = record_expert_demos(env, args.episodes_per_instance, args.split, args.seed, progress=progress)
    bar.close()
    env_info = {"env_id": args.env, "env_kwargs": env_kwargs, "max_episode_steps": env.spec.max_episode_steps if env.spec else None}
    path = save_demos(dataset, args.out, env_info)
    wanted = n_ids * args.episodes_per_instance
    print(
        f"wrote {len(dataset)} successful episodes ({dataset.n_transitions} transitions, {wanted - len(dataset)} "
        f"short of {wanted}) over {len(dataset.instance_ids)} instances to {path} and {path.with_suffix('.json')} "
        f"in {time.time() - t0:.1f} s"
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    import torch as th
    from stable_baselines3.common.logger import configure

    from sb3_gasil import checkpoints
    from sb3_gasil.demos import load_demos, save_demos
    from sb3_gasil.evaluation import evaluate_success, model_policy
    from sb3_gasil.plotting import plot_training

    if args.threads:
        th.set_num_threads(args.threads)
    if args.resume:
        # Everything comes from the run directory: its resolved config, its run.json and its newest checkpoint.
        out = Path(args.resume)
        if not (out / "run.json").is_file():
            raise SystemExit(f"--resume {out}: no run.json (not a directory that sb3-gasil train wrote)")
        run = json.loads((out / "run.json").read_text())
        config = ExperimentConfig.from_yaml(out / "config.yml")
        seed, total = int(run["seed"]), int(run["timesteps"])
        ckpt = checkpoints.latest_checkpoint(out / "checkpoints")
        if ckpt is None:
            raise SystemExit(f"--resume {out}: no whole checkpoint in {out / 'checkpoints'}")
        envs = None if checkpoints.read_manifest(ckpt)["envs_saved"] else config.make_train_venv(seed)
        model = checkpoints.load_checkpoint(ckpt, env=envs)
        print(f"resuming from {ckpt} at {model.num_timesteps} of {total} steps")
    else:
        config = ExperimentConfig.from_yaml(args.config)
        if args.method:
            config = config.with_method(args.method)
        seed = args.seed
        out = Path(args.out or f"runs/{config.env_id}_{config.label}_seed{seed}")
        total = int(args.total_timesteps or config.budget)
        config.write_run_files(out, seed=seed, timesteps=total)
        if args.demos:
            demos = load_demos(args.demos)
        else:
            print(f"recording demonstrations on the spot ({config.demos_per_instance} per instance)...")
            demos = config.record_demos(seed=seed * 100_000)
            save_demos(demos, out / "demos.h5", {"env_id": config.env_id, "env_kwargs": config.env_kwargs})
        model = config.build_model(seed, demos)
    env_id, method = config.env_id, config.method
    model.set_logger(configure(str(out), ["stdout", "csv"]))
    callbacks: list[Any] = []
    if args.checkpoint_freq:
        if config.algo == "bc":
            raise SystemExit("--checkpoint-freq: BC never steps an env; its runs are short enough to restart")
        callbacks.append(checkpoints.CheckpointCallback(args.checkpoint_freq, out / "checkpoints", keep=2))
    stop = checkpoints.StopOnSignal()
    callbacks.append(stop)
    t0 = time.time()
    with stop.installed():
        model.learn(max(0, total - model.num_timesteps), callback=callbacks, progress_bar=args.progress_bar,
                    log_interval=config.log_interval, reset_num_timesteps=not args.resume)
    train_s = time.time() - t0
    if stop.received is not None:
        # Stopped inside a rollout: the envs are one step ahead of the model, so they are not kept.
        path = checkpoints.save_checkpoint(model, out / "checkpoints", save_envs=False)
        print(f"interrupted at {model.num_timesteps} steps: checkpoint {path}; "
              f"go on with: sb3-gasil train --resume {out}", file=sys.stderr)
        return 130
    model.save(out / "model.zip")

    episodes = int(config.eval.get("episodes_per_instance", 3))
    results: dict[str, Any] = {"env_id": env_id, "algo": config.algo, "method": method, "seed": seed,
                               "timesteps": total, "train_seconds": train_s}
    for split in ("train", "heldout"):
        ev = config.make_env(split)
        rates = evaluate_success(model_policy(model), ev, ev.unwrapped.instance_ids(split), episodes)  # type: ignore[attr-defined]
        results[f"success_{split}"] = float(np.mean(list(rates.values())))
        results[f"success_{split}_per_instance"] = rates
    (out / "results.json").write_text(json.dumps(results, indent=1))
    plot = plot_training(out / "progress.csv", out / "training.png", title=f"{env_id} method {method} seed {seed}")
    print(json.dumps({k: v for k, v in results.items() if not k.endswith("per_instance")}, indent=1))
    print(f"model.zip, results.json, progress.csv{' and training.png' if plot else ''} in {out}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    import optuna

    from sb3_gasil.demos import load_demos
    from sb3_gasil.tuning import make_objective

    config = ExperimentConfig.from_yaml(args.config)
    if args.method:
        config = config.with_method(args.method)
    demos = load_demos(args.demos) if args.demos else config.record_demos(seed=0)
    study = optuna.create_study(
        direction="maximize",
        study_name=args.study_name,
        storage=args.storage,
        load_if_exists=True,
        pruner=optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=1),
    )
    objective = make_objective(config, demos, args.total_timesteps, args.eval_freq)
    study.optimize(objective, n_trials=args.trials, show_progress_bar=args.progress_bar)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if done:
        print(json.dumps({"best_value": study.best_value, "best_params": study.best_params}, indent=1))
    print(f"{len(study.trials)} trials in study '{args.study_name}' ({len(done)} complete)")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from sb3_gasil import GAILSAC
    from sb3_gasil.envs import make
    from sb3_gasil.evaluation import evaluate_success, model_policy

    model = GAILSAC.load(args.model)
    env = make(args.env, **{**_parse_env_kwargs(args.env_kwargs), "split": args.split})
    rates = evaluate_success(model_policy(model), env, env.unwrapped.instance_ids(args.split), args.episodes)  # type: ignore[attr-defined]
    print(json.dumps({"split": args.split, "success": float(np.mean(list(rates.values()))), "per_instance": rates}, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-gasil", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demos", help="record scripted-expert demonstrations in ManiSkill's .h5 + .json format")
    p.add_argument("--env", required=True, help="a registered env id of the project")
    p.add_argument("--episodes-per-instance", type=int, default=5)
    p.add_argument("--out", required=True, help="the .h5 path (the .json is written beside it)")
    p.add_argument("--split", default="train", choices=["train", "heldout", "all"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--instances", type=int, nargs="*", default=None, help="ManiSkill tasks: only these instance ids")
    p.set_defaults(func=cmd_demos)

    p = sub.add_parser("train", help="train GAILSAC from a zoo config (demos recorded on the spot if none given)")
    p.add_argument("--config", default="zoo_configs/fastdrawer.yml")
    p.add_argument("--method", choices=["I", "II", "III", "IV", "V"], default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-timesteps", type=int, default=None)
    p.add_argument("--demos", default=None, help="a demo .h5; by default demos are recorded first")
    p.add_argument("--out", default=None)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--progress-bar", action="store_true")
    p.add_argument("--checkpoint-freq", type=int, default=None, metavar="STEPS",
                   help="write a resume-equivalent checkpoint into OUT/checkpoints every STEPS env steps")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="go on from RUN_DIR's newest checkpoint, with its config (other options are ignored)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("tune", help="Optuna sweep of the discriminator settings, pruned on held-out success")
    p.add_argument("--config", default="zoo_configs/fastdrawer.yml")
    p.add_argument("--method", choices=["I", "II", "III", "IV", "V"], default=None)
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--total-timesteps", type=int, default=None, help="budget per trial")
    p.add_argument("--eval-freq", type=int, default=5000, help="env steps between pruning checks")
    p.add_argument("--storage", default=None, help="an Optuna storage URL, e.g. sqlite:///gasil.db")
    p.add_argument("--study-name", default="sb3-gasil")
    p.add_argument("--demos", default=None)
    p.add_argument("--progress-bar", action="store_true")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("evaluate", help="success rate of a saved model per instance")
    p.add_argument("--model", required=True)
    p.add_argument("--env", required=True)
    p.add_argument("--split", default="heldout", choices=["train", "heldout", "all"])
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=cmd_evaluate)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    import sb3_gasil  # noqa: F401  (registers the envs)

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as err:
        # The one place a config error becomes an exit status; the library raises it.
        print(f"sb3-gasil {args.command}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
