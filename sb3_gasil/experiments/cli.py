"""``sb3-gasil``: record demonstrations, train, evaluate.

::

    sb3-gasil demos --env GASIL-FastDrawer-v0 --episodes-per-instance 5 --out demos/fastdrawer.h5
    sb3-gasil demos --env GASIL-OpenCabinetDrawer-v0 --episodes-per-instance 5 --out demos/drawer.h5 \
        [--env-kwargs robot=panda_fixed]      # the SAPIEN tasks' default robot is the mobile one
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

from sb3_gasil.common import heap
from sb3_gasil.common.errors import DemoFormatError
from sb3_gasil.experiments.zoo import ConfigError, ExperimentConfig


def _parse_pairs(items: Sequence[str], flag: str = "--env-kwargs") -> dict[str, Any]:
    """``key=value`` pairs, values parsed as YAML (so numbers and booleans keep their type)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"{flag}: expected key=value, got {item!r}")
        key, value = item.split("=", 1)
        out[key] = yaml.safe_load(value)
    return out


def _progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", file=sys.stderr)


def cmd_demos(args: argparse.Namespace) -> int:
    from sb3_gasil.data.demos import load_demos, record_expert_demos, save_demos
    from sb3_gasil.envs import has_instances, is_maniskill_id

    env_kwargs = _parse_pairs(args.env_kwargs)
    if not has_instances(args.env):
        raise SystemExit(f"demos: {args.env} has no scripted expert of this project (it is not one of its categories); "
                         "for ManiSkill's own tasks use its motion planner: python -m "
                         f"mani_skill.examples.motionplanning.panda.run -e {args.env} (docs: ManiSkill's own tasks)")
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


def _with_bad_episode_policy(config: ExperimentConfig, policy: Optional[str]) -> ExperimentConfig:
    """``--on-bad-episode``: the config's ``demos.on_bad_episode``, for a ``--demos`` file."""
    return config if policy is None else config.replace(demos={**config.demos, "on_bad_episode": policy})


def cmd_train(args: argparse.Namespace) -> int:
    import torch as th

    from sb3_gasil.experiments.run import Interrupted, run_experiment

    if args.threads:
        th.set_num_threads(args.threads)
    if args.resume:
        out = Path(args.resume)
        if not (out / "run.json").is_file():
            raise SystemExit(f"--resume {out}: no run.json (not a directory that sb3-gasil train wrote)")
        config, seed = ExperimentConfig.from_yaml(out / "config.yml"), 0  # both are read back from out
    else:
        config = ExperimentConfig.from_yaml(args.config)
        if args.method:
            config = config.with_method(args.method)
        if args.set:
            try:
                config = config.with_overrides(**_parse_pairs(args.set, "--set"))
            except ConfigError as err:
                raise SystemExit(f"--set: {err}") from err
        config = _with_bad_episode_policy(config, args.on_bad_episode)
        seed = args.seed
        out = Path(args.out or f"runs/{config.env_id}_{config.label}_seed{seed}")
    if args.checkpoint_freq and config.algo == "bc":
        raise SystemExit("--checkpoint-freq: BC never steps an env; its runs are short enough to restart")
    try:
        run_experiment(config, seed, out, demos=args.demos, total_timesteps=args.total_timesteps,
                       checkpoint_freq=args.checkpoint_freq, eval_freq=args.eval_freq, resume=bool(args.resume),
                       progress_bar=args.progress_bar, keep_best_model=not args.no_best_model,
                       demo_cache=args.demo_cache)
    except Interrupted as stop:
        print(f"{stop}; go on with: sb3-gasil train --resume {out}", file=sys.stderr)
        return 130
    except FileNotFoundError as err:
        raise SystemExit(f"--resume: {err}") from err
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    import optuna

    from sb3_gasil.data.demos import load_demos
    from sb3_gasil.experiments.tuning import make_objective

    config = ExperimentConfig.from_yaml(args.config)
    if args.method:
        config = config.with_method(args.method)
    config = _with_bad_episode_policy(config, args.on_bad_episode)
    demos = load_demos(args.demos, on_bad_episode=config.demos.get("on_bad_episode", "raise")) if args.demos \
        else config.record_demos(seed=0)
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
        print(json.dumps({"best_value": study.best_value, "best_params": study.best_params,
                          "best_hyperparams": study.best_trial.user_attrs.get("hyperparams")}, indent=1))
    print(f"{len(study.trials)} trials in study '{args.study_name}' ({len(done)} complete)")
    return 0


def cmd_ablate(args: argparse.Namespace) -> int:
    from sb3_gasil.experiments.ablation import run_ablation

    summary = run_ablation(args.configs, args.methods, args.seeds, args.out, workers=args.workers,
                           total_timesteps=args.total_timesteps, threads=args.threads)
    out = Path(args.out)
    print((out / "ablation.md").read_text())
    print(f"tables: {out / 'ablation.md'}, {out / 'ablation.csv'}, {out / 'ablation.json'}"
          + (f"; plot: {summary['plot']}" if summary.get("plot") else ""))
    return 1 if summary["failures"] else 0


def cmd_plot(args: argparse.Namespace) -> int:
    from sb3_gasil.experiments.plotting import plot_run_dirs

    for d in args.run_dirs:
        if not Path(d).is_dir():
            raise SystemExit(f"plot: {d} is not a directory")
    print(f"wrote {plot_run_dirs(args.run_dirs, args.out)}")
    return 0


def _model_class(model_path: Path, algo: Optional[str]) -> Any:
    """The algorithm of a saved model: ``--algo``, else the ``run.json`` beside it, else GAILSAC."""
    from sb3_gasil.algorithms.bc import BC
    from sb3_gasil.algorithms.gail_sac import GAILSAC
    from sb3_gasil.algorithms.sacfd import SACfD

    classes = {"gailsac": GAILSAC, "sacfd": SACfD, "bc": BC}
    if algo is None and (model_path.parent / "run.json").is_file():
        algo = json.loads((model_path.parent / "run.json").read_text()).get("algo")
    return classes[algo or "gailsac"]


def cmd_evaluate(args: argparse.Namespace) -> int:
    from sb3_gasil.envs import make
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy

    env = make(args.env, **{**_parse_pairs(args.env_kwargs), "split": args.split})
    ids = env.get_wrapper_attr("instance_ids")(args.split)
    per_model: dict[str, Any] = {}
    for path in map(Path, args.model):
        if not path.is_file():
            raise SystemExit(f"evaluate: {path}: no such model file")
        model = _model_class(path, args.algo).load(path, device="cpu")
        row: dict[str, Any] = {}
        for policy in ("det", "stoch"):
            rates = evaluate_success(model_policy(model, deterministic=policy == "det"), env, ids, args.episodes)
            row[policy] = float(np.mean(list(rates.values())))
            row[f"{policy}_per_instance"] = rates
        per_model[str(path)] = row
        print(f"{path}: {args.split} success det {row['det']:.2f}, stoch {row['stoch']:.2f}", file=sys.stderr)
    summary = {"split": args.split, "episodes_per_instance": args.episodes, "models": len(per_model)}
    for policy in ("det", "stoch"):
        values = [r[policy] for r in per_model.values()]
        summary[f"{policy}_mean"], summary[f"{policy}_std"] = float(np.mean(values)), float(np.std(values))
    # The ablation's layout: one row, mean +/- std over the models (seeds).
    print(f"| models | {args.split} det | {args.split} stoch |\n| --- | --- | --- |\n"
          f"| {len(per_model)} | {summary['det_mean']:.2f} +/- {summary['det_std']:.2f} | "
          f"{summary['stoch_mean']:.2f} +/- {summary['stoch_std']:.2f} |")
    print(json.dumps({**summary, "per_model": per_model}, indent=1))
    return 0


def cmd_convert_demos(args: argparse.Namespace) -> int:
    from sb3_gasil.data.demos import load_demos
    from sb3_gasil.data.maniskill import convert_demos

    bar = _progress_bar(0, "episodes")

    def progress(n: int, total: int) -> None:
        bar.total = total
        bar.update(n - bar.n)

    t0 = time.time()
    out = convert_demos(args.traj, args.out, env_id=args.env, source=args.source, n_points=args.n_points,
                        default_instance_id=args.default_instance_id, success_cut=args.success_cut, progress=progress,
                        **_parse_pairs(args.env_kwargs))
    bar.close()
    back = load_demos(out)
    mode = back.env_info.get("env_kwargs", {}).get("control_mode")  # type: ignore[attr-defined]
    print(f"wrote {len(back)} episodes ({back.n_transitions} transitions) of {args.traj} to {out} "
          f"in the project's layout in {time.time() - t0:.1f} s\n"
          f"replayed the recorded env states; the actions are as recorded, in control mode {mode!r} "
          f"(for another: python -m mani_skill.trajectory.replay_trajectory --traj-path {args.traj} "
          f"-c <mode> --save-traj, then convert that file)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-gasil", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--heap", choices=heap.MODES, default="kept",
                        help="kept (the default): glibc keeps freed memory for the next training step "
                             "(sb3_gasil.keep_heap: no page faults in a point-cloud update, the same numbers); "
                             "default: glibc's own malloc settings")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demos", help="record scripted-expert demonstrations in ManiSkill's .h5 + .json format")
    p.add_argument("--env", required=True, help="a registered env id of the project")
    p.add_argument("--episodes-per-instance", type=int, default=5)
    p.add_argument("--out", required=True, help="the .h5 path (the .json is written beside it)")
    p.add_argument("--split", default="train", choices=["train", "heldout", "all"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                   help="passed to the env; the SAPIEN tasks take robot=mobile (the default: Fetch for the cabinets, "
                        "the dual-arm mobile Panda for the chair and the bucket) or robot=panda_fixed")
    p.add_argument("--instances", type=int, nargs="*", default=None, help="ManiSkill tasks: only these instance ids")
    p.set_defaults(func=cmd_demos)

    p = sub.add_parser(
        "convert-demos", help="replay a ManiSkill trajectory file's env states into the project's layout",
        description="Restores each recorded env state in the project's env (point clouds, or --env-kwargs "
                    "obs_mode=state for a task without parts) and writes the observations there. The actions are "
                    "copied as recorded, so the demos keep the file's control mode; for another, convert the "
                    "actions first with ManiSkill's tool: python -m mani_skill.trajectory.replay_trajectory "
                    "--traj-path FILE.h5 -c pd_ee_delta_pos --save-traj (with -o state its output loads directly "
                    "with load_demos, no convert-demos needed).")
    p.add_argument("traj", help="a ManiSkill .h5 with env_states (its .json beside it)")
    p.add_argument("--out", required=True, help="the project's .h5 to write")
    p.add_argument("--env", default=None, help="default: the file's env_info.env_id")
    p.add_argument("--source", default="mesh", choices=["mesh", "camera"])
    p.add_argument("--n-points", type=int, default=1200)
    p.add_argument("--default-instance-id", type=int, default=None,
                   help="for episodes that name none (a task with no category of instances: 0 by default)")
    p.add_argument("--success-cut", default="first", choices=["first", "whole"],
                   help="first: end each episode at its first success (ManiSkill flags every step after it)")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                   help="passed to the env (obs_mode=state for a task without parts); the file's control_mode and "
                        "robot are used, and another control_mode is refused")
    p.set_defaults(func=cmd_convert_demos)

    p = sub.add_parser("train", help="train GAILSAC from a zoo config (demos recorded on the spot if none given)")
    p.add_argument("--config", default="zoo_configs/fastdrawer.yml")
    p.add_argument("--method", choices=["I", "II", "III", "IV", "V"], default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-timesteps", type=int, default=None)
    p.add_argument("--demos", default=None, help="a demo .h5; by default demos are recorded first")
    p.add_argument("--on-bad-episode", choices=["raise", "skip"], default=None,
                   help="what an episode of the --demos file that cannot be used does: refuse the file (raise, the "
                        "default) or leave the episode out, named in a warning (skip); the config's demos.on_bad_episode")
    p.add_argument("--demo-cache", default=None, metavar="DIR",
                   help="keep demos recorded on the spot in DIR, and read them there when a run with the same env "
                        "settings, demo count, seed and code recorded them before")
    p.add_argument("--out", default=None)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--progress-bar", action="store_true")
    p.add_argument("--checkpoint-freq", type=int, default=None, metavar="STEPS",
                   help="write a resume-equivalent checkpoint into OUT/checkpoints every STEPS env steps")
    p.add_argument("--eval-freq", type=int, default=None, metavar="STEPS",
                   help="held-out and train success every STEPS (eval/heldout_success; default: a tenth of the budget)")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="go on from RUN_DIR's newest checkpoint, with its config (other options are ignored)")
    p.add_argument("--no-best-model", action="store_true",
                   help="do not keep OUT/best_model.zip (the model of the best held-out evaluation during training)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="override the config's settings (YAML values): hyperparameters, e.g. --set bc_term.coef=0 for the "
                        "paper's method without the behaviour-cloning term; a block's entry, e.g. env_kwargs.n_points=128; "
                        "or a top-level setting, e.g. algo=bc method=I; the run's config.yml keeps them")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("tune", help="Optuna sweep (GAILSAC: the discriminator settings; sacfd / bc: their own), "
                                    "pruned on held-out success")
    p.add_argument("--config", default="zoo_configs/fastdrawer.yml")
    p.add_argument("--method", choices=["I", "II", "III", "IV", "V"], default=None)
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--total-timesteps", type=int, default=None, help="budget per trial")
    p.add_argument("--eval-freq", type=int, default=5000, help="env steps between pruning checks")
    p.add_argument("--storage", default=None, help="an Optuna storage URL, e.g. sqlite:///gasil.db")
    p.add_argument("--study-name", default="sb3-gasil")
    p.add_argument("--demos", default=None)
    p.add_argument("--on-bad-episode", choices=["raise", "skip"], default=None,
                   help="what an episode of the --demos file that cannot be used does: refuse the file (raise, the "
                        "default) or leave the episode out, named in a warning (skip); the config's demos.on_bad_episode")
    p.add_argument("--progress-bar", action="store_true")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("ablate", help="methods x tasks x seeds from zoo configs, resumable, to a Table III layout")
    p.add_argument("--configs", nargs="+", required=True, help="zoo configs, one task each")
    p.add_argument("--methods", nargs="+", default=["I", "II", "III", "IV", "V"], help="I-V, and BC / SACfD")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--workers", type=int, default=1, help="local processes")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads per process")
    p.add_argument("--total-timesteps", type=int, default=None, help="budget per run (default: each config's)")
    p.add_argument("--out", default="runs/ablation")
    p.set_defaults(func=cmd_ablate)

    p = sub.add_parser("plot", help="held-out success and expert reward over env steps, from run directories")
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--out", default="comparison.png")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("evaluate", help="success of saved models per instance, and mean +/- std over them")
    p.add_argument("--model", required=True, nargs="+", help="one model.zip per seed (or any set of models)")
    p.add_argument("--algo", default=None, choices=["gailsac", "sacfd", "bc"],
                   help="default: the run.json beside each model, else gailsac")
    p.add_argument("--env", required=True)
    p.add_argument("--split", default="heldout", choices=["train", "heldout", "all"])
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                   help="as the model was trained: e.g. robot=panda_fixed for a SAPIEN model of the fixed Panda")
    p.set_defaults(func=cmd_evaluate)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    heap.apply(args.heap)
    try:
        return int(args.func(args))
    except (ConfigError, DemoFormatError) as err:
        # The one place a config or demo file error becomes an exit status; the library raises it.
        print(f"sb3-gasil {args.command}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
