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
from functools import partial
from pathlib import Path
from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np
import yaml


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


def load_config(path: Path) -> tuple[str, dict[str, Any]]:
    """Read a zoo-style config: one top-level key, the env id, mapping to the run's settings."""
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise SystemExit(f"{path}: expected YAML, got a parse error: {err}") from err
    if not isinstance(raw, dict) or len(raw) != 1:
        raise SystemExit(f"{path}: expected exactly one top-level key (the env id), got {list(raw or {})}")
    env_id, cfg = next(iter(raw.items()))
    known = {"env_kwargs", "eval_env_kwargs", "n_envs", "vec_env", "n_timesteps", "method", "policy", "demos", "hyperparams",
             "eval", "log_interval", "algo", "sacfd", "bc"}
    unknown = set(cfg) - known
    if unknown:
        raise SystemExit(f"{path}: unknown keys {sorted(unknown)} under {env_id}; known: {sorted(known)}")
    if cfg.get("algo", "gailsac") not in ALGOS:
        raise SystemExit(f"{path}: algo: expected one of {ALGOS}, got {cfg['algo']!r}")
    return env_id, cfg


#: What a zoo config's ``algo`` may name: GAILSAC (Methods I-V), SAC from demonstrations, behaviour cloning.
ALGOS = ("gailsac", "sacfd", "bc")


def total_budget(cfg: dict[str, Any]) -> int:
    """What ``learn`` is given: env steps, or for ``algo: bc`` gradient updates (``bc.n_updates``)."""
    if cfg.get("algo", "gailsac") == "bc":
        return int(cfg.get("bc", {}).get("n_updates", 20_000))
    return int(cfg.get("n_timesteps", 50_000))


def make_train_venv(env_id: str, cfg: dict[str, Any], seed: int) -> Any:
    """The vectorised training envs a zoo config describes (``n_envs``, ``vec_env``, ``env_kwargs``)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from sb3_gasil.envs import make

    vec_choices: dict[str, Any] = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}
    if cfg.get("vec_env", "dummy") not in vec_choices:
        raise SystemExit(f"vec_env: expected one of {sorted(vec_choices)}, got {cfg['vec_env']!r}")
    return make_vec_env(partial(make, env_id), n_envs=int(cfg.get("n_envs", 4)), seed=seed,
                        env_kwargs=dict(cfg.get("env_kwargs", {})), vec_env_cls=vec_choices[cfg.get("vec_env", "dummy")])


def build_model(env_id: str, cfg: dict[str, Any], method: str, seed: int, demos: Any, verbose: int = 1) -> Any:
    """The model a zoo config describes, on its vectorised env."""
    from sb3_gasil import GAILSAC, METHODS

    venv = make_train_venv(env_id, cfg, seed)
    hyper = dict(cfg.get("hyperparams", {}))
    policy = cfg.get("policy", "PointCloudPolicy")
    algo = cfg.get("algo", "gailsac")
    if algo == "gailsac":
        return GAILSAC(policy, venv, expert_demos=demos, seed=seed, verbose=verbose, **METHODS[method], **hyper)
    # The baselines share the config's env, demos and SAC settings; the discriminator's have no meaning there.
    from sb3_gasil.bc import BC
    from sb3_gasil.gail_tqc import _GAIL_ARGS
    from sb3_gasil.sacfd import SACfD

    shared = {k: v for k, v in hyper.items() if k not in _GAIL_ARGS}
    if algo == "sacfd":
        return SACfD(policy, venv, expert_demos=demos, seed=seed, verbose=verbose, **{**shared, **cfg.get("sacfd", {})})
    bc_cfg = {k: v for k, v in cfg.get("bc", {}).items() if k != "n_updates"}
    bc_shared = {k: shared[k] for k in ("learning_rate", "batch_size", "policy_kwargs") if k in shared}
    return BC(policy, venv, expert_demos=demos, seed=seed, verbose=verbose, **{**bc_shared, **bc_cfg})


def _git_commit() -> Optional[str]:
    """The project's git commit, when it runs from a checkout."""
    import subprocess

    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def cmd_train(args: argparse.Namespace) -> int:
    import torch as th
    from stable_baselines3.common.logger import configure

    from sb3_gasil import METHODS, checkpoints
    from sb3_gasil.demos import load_demos, record_expert_demos, save_demos
    from sb3_gasil.envs import make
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
        env_id, cfg = load_config(out / "config.yml")
        method, seed, total = run["method"], int(run["seed"]), int(run["timesteps"])
        ckpt = checkpoints.latest_checkpoint(out / "checkpoints")
        if ckpt is None:
            raise SystemExit(f"--resume {out}: no whole checkpoint in {out / 'checkpoints'}")
        envs = None if checkpoints.read_manifest(ckpt)["envs_saved"] else make_train_venv(env_id, cfg, seed)
        model = checkpoints.load_checkpoint(ckpt, env=envs)
        print(f"resuming from {ckpt} at {model.num_timesteps} of {total} steps")
    else:
        env_id, cfg = load_config(Path(args.config))
        method = args.method or cfg.get("method", "V")
        if method not in METHODS:
            raise SystemExit(f"--method: expected one of {sorted(METHODS)}, got {method!r}")
        seed = args.seed
        label = method if cfg.get("algo", "gailsac") == "gailsac" else cfg["algo"]
        out = Path(args.out or f"runs/{env_id}_{label}_seed{seed}")
        out.mkdir(parents=True, exist_ok=True)
        total = int(args.total_timesteps or total_budget(cfg))
        (out / "config.yml").write_text(yaml.safe_dump({env_id: cfg}, sort_keys=False))
        run = {"config": str(args.config), "method": method, "seed": seed, "timesteps": total,
               "algo": cfg.get("algo", "gailsac"), "git_commit": _git_commit()}
        (out / "run.json").write_text(json.dumps(run, indent=1))
        env_kwargs = dict(cfg.get("env_kwargs", {}))
        if args.demos:
            demos = load_demos(args.demos)
        else:
            demo_cfg = cfg.get("demos", {})
            demo_env = make(env_id, **env_kwargs)
            print(f"recording demonstrations on the spot ({demo_cfg.get('episodes_per_instance', 5)} per instance)...")
            demos = record_expert_demos(demo_env, int(demo_cfg.get("episodes_per_instance", 5)), seed=seed * 100_000)
            save_demos(demos, out / "demos.h5", {"env_id": env_id, "env_kwargs": env_kwargs})
        model = build_model(env_id, cfg, method, seed, demos)
    env_kwargs = dict(cfg.get("env_kwargs", {}))
    model.set_logger(configure(str(out), ["stdout", "csv"]))
    callbacks: list[Any] = []
    if args.checkpoint_freq:
        if cfg.get("algo", "gailsac") == "bc":
            raise SystemExit("--checkpoint-freq: BC never steps an env; its runs are short enough to restart")
        callbacks.append(checkpoints.CheckpointCallback(args.checkpoint_freq, out / "checkpoints", keep=2))
    stop = checkpoints.StopOnSignal()
    callbacks.append(stop)
    t0 = time.time()
    with stop.installed():
        model.learn(max(0, total - model.num_timesteps), callback=callbacks, progress_bar=args.progress_bar,
                    log_interval=int(cfg.get("log_interval", 20)), reset_num_timesteps=not args.resume)
    train_s = time.time() - t0
    if stop.received is not None:
        # Stopped inside a rollout: the envs are one step ahead of the model, so they are not kept.
        path = checkpoints.save_checkpoint(model, out / "checkpoints", save_envs=False)
        print(f"interrupted at {model.num_timesteps} steps: checkpoint {path}; "
              f"go on with: sb3-gasil train --resume {out}", file=sys.stderr)
        return 130
    model.save(out / "model.zip")

    eval_cfg = cfg.get("eval", {})
    episodes = int(eval_cfg.get("episodes_per_instance", 3))
    results: dict[str, Any] = {"env_id": env_id, "algo": cfg.get("algo", "gailsac"), "method": method, "seed": seed,
                               "timesteps": total, "train_seconds": train_s}
    for split in ("train", "heldout"):
        ev = make(env_id, **{**env_kwargs, **cfg.get("eval_env_kwargs", {}), "split": split})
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

    from sb3_gasil.demos import load_demos, record_expert_demos
    from sb3_gasil.envs import make
    from sb3_gasil.tuning import make_objective

    env_id, cfg = load_config(Path(args.config))
    if args.method:
        cfg["method"] = args.method
    if args.demos:
        demos = load_demos(args.demos)
    else:
        n = int(cfg.get("demos", {}).get("episodes_per_instance", 5))
        demos = record_expert_demos(make(env_id, **cfg.get("env_kwargs", {})), n)
    study = optuna.create_study(
        direction="maximize",
        study_name=args.study_name,
        storage=args.storage,
        load_if_exists=True,
        pruner=optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=1),
    )
    objective = make_objective(env_id, cfg, demos, args.total_timesteps, args.eval_freq)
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
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
