"""ManiSkill's own tasks as a benchmark: BC, GAILSAC and RLPD on PushCube, PickCube and StackCube from the
motion planner's demos, with the env's sparse success signal.

    python -m benchmarks.studies.maniskill_own demos --tasks PushCube-v1 PickCube-v1 StackCube-v1 --episodes 50
    python -m benchmarks.studies.maniskill_own run --tasks PushCube-v1 --rows BC I I+term RLPD --seeds 0 1 2
    python -m benchmarks.studies.maniskill_own report     # benchmarks/results/maniskill_own.{md,json,png}

``demos`` runs ManiSkill's motion planner (``mani_skill.examples.motionplanning.panda.run``, its episodes seeded
from 0) and replays its file with ManiSkill's ``replay_trajectory`` into state observations and the control mode of
the task's shipped config (:data:`TASKS`), one process each, as a user would. ``run`` trains each (task, row,
seed) through the zoo's :func:`~sb3_gasil.experiments.run.run_experiment` on the task's config with the row's
overrides (:data:`ROWS`) into ``benchmarks/results/runs/maniskill_own_<task>/<row>_s<seed>/``, then evaluates the
final model and the best model of the training's checks on :data:`EPISODES` episodes whose seeds (10,000 on)
none of the demos or the training used. ``run`` skips what is finished, so the study resumes where it stopped.

The rows:

- ``BC``: behaviour cloning of the config's actor (its ``bc`` block: updates, not env steps);
- ``I``: GAILSAC Method I as the config ships it (no behaviour-cloning term);
- ``I+term``: the same with the behaviour-cloning term on the actor (``bc_term.coef=300``);
- ``RLPD``: :class:`~sb3_gasil.algorithms.sacfd.SACfD` set as ManiSkill's sample-efficient RLPD configuration
  sets its learner (:data:`RLPD`): symmetric 50 / 50 batches of demos and online data, ten LayerNorm critics whose
  TD target is the minimum of two drawn at random, three hidden layers of 256, discount 0.9, the temperature from
  1.0, 5,000 random steps first, one env, the sparse reward; its update-to-data ratio is :data:`RLPD_UTD`
  gradient steps per env step (ManiSkill's is 16; the report says which ratio its runs had).

The report gives per task and row the final deterministic / stochastic success and the best model's, mean and
spread over seeds, with env steps, gradient updates and training seconds; and per task success against env steps
and against training seconds (the training's checks, 10 episodes each).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.summary import shown_path, write_result

ROOT = Path(__file__).resolve().parents[2]
#: task -> its shipped config (state observations, ``pd_ee_delta_pos``)
TASKS = {
    "PushCube-v1": "zoo_configs/pushcube.yml",
    "PickCube-v1": "zoo_configs/pickcube.yml",
    "StackCube-v1": "zoo_configs/stackcube.yml",
}
#: RLPD's learner (ManiSkill's ``examples/baselines/rlpd/configs/base_rlpd_ms3_sample_efficient.yml``) as SACfD settings
RLPD = (
    "algo=sacfd", "demo_ratio=0.5", "gamma=0.9", "tau=0.005", "batch_size=256", "learning_rate=0.0003",
    "learning_starts=5000", "ent_coef=auto_1.0", "train_freq=1", "n_envs=1",
    "policy_kwargs={'net_arch': [256, 256, 256], 'n_critics': 10, 'target_q_subset': 2, 'critic_layer_norm': True}",
)
#: SACfD's gradient steps per env step in the RLPD row (one env, as ManiSkill's sample-efficient setting, whose
#: ratio is 16: too many updates of ten critics for a CPU's budget)
RLPD_UTD = 1
#: row -> its ``--set`` overrides over the task's config
ROWS: dict[str, tuple[str, ...]] = {
    "BC": ("algo=bc",),
    "I": (),
    "I+term": ("bc_term.coef=300",),
    "RLPD": RLPD,
}
#: episodes of the final evaluations (seeds 10,000 on)
EPISODES = 50
#: episodes of each check during training
CHECK_EPISODES = 10


def tag(task: str, suffix: str = "") -> str:
    return "maniskill_own_" + task.split("-")[0].lower() + suffix


def run_dir(task: str, row: str, seed: int, out: Path, suffix: str = "") -> Path:
    return out / "runs" / tag(task, suffix) / f"{row.replace('+', '_')}_s{seed}"


# --- demos ---------------------------------------------------------------------------------------------------
def _tool(args: Sequence[str], cwd: Path, timeout: float) -> str:
    """One of ManiSkill's programs in a process of its own; its output, or an error with the end of its stderr."""
    res = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=cwd, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"python -m {' '.join(args)} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    return res.stdout


def control_mode(task: str) -> str:
    from sb3_gasil.experiments.zoo import ExperimentConfig

    return str(ExperimentConfig.from_yaml(ROOT / TASKS[task]).env_kwargs["control_mode"])


def demo_path(task: str, demo_dir: Path, mode: Optional[str] = None) -> Path:
    """Where ``demos`` leaves the replayed file (ManiSkill's own naming)."""
    name = task.split("-")[0].lower()
    return demo_dir / task / "motionplanning" / f"{name}.state.{mode or control_mode(task)}.physx_cpu.h5"


def make_demos(task: str, episodes: int, demo_dir: Path, mode: Optional[str] = None, timeout: float = 3600) -> Path:
    """The planner's ``episodes`` successful episodes of ``task``, replayed into state observations and
    ``mode`` (default: the config's control mode); kept (and a ``<file>.log.json`` of what the tools printed and
    how long they took) so that a second call returns at once."""
    mode = mode or control_mode(task)
    target = demo_path(task, demo_dir, mode)
    if target.is_file():
        return target
    demo_dir.mkdir(parents=True, exist_ok=True)
    name = task.split("-")[0].lower()
    t0 = time.perf_counter()
    planned_out = _tool(["mani_skill.examples.motionplanning.panda.run", "-e", task, "-n", str(episodes),
                         "--only-count-success", "--traj-name", name, "--record-dir", str(demo_dir.resolve())],
                        demo_dir, timeout)
    t1 = time.perf_counter()
    planned = demo_dir / task / "motionplanning" / f"{name}.h5"
    replayed_out = _tool(["mani_skill.trajectory.replay_trajectory", "--traj-path", str(planned.resolve()), "-o",
                          "state", "-c", mode, "--save-traj", "-b", "physx_cpu"], demo_dir, timeout)
    t2 = time.perf_counter()
    if not target.is_file():
        raise RuntimeError(f"{task}: replay_trajectory wrote no {target}; it printed:\n{replayed_out[-2000:]}")
    log = {"task": task, "episodes": episodes, "control_mode": mode, "planner_seconds": t1 - t0,
           "replay_seconds": t2 - t1, "planner_tail": planned_out[-1500:], "replay_tail": replayed_out[-1500:]}
    target.with_suffix(".log.json").write_text(json.dumps(log, indent=1))
    return target


# --- runs ----------------------------------------------------------------------------------------------------
def row_config(task: str, row: str, steps: Optional[int] = None, extra: Sequence[str] = (),
               episodes: int = EPISODES, check_episodes: int = CHECK_EPISODES) -> Any:
    """The task's config with the row's overrides, the study's evaluations (``episodes`` at the end,
    ``check_episodes`` at each check), then ``extra`` (``key=value`` each)."""
    from sb3_gasil.experiments.cli import _parse_pairs
    from sb3_gasil.experiments.zoo import ExperimentConfig

    sets = list(ROWS[row])
    if row == "RLPD":
        sets.append(f"gradient_steps={RLPD_UTD}")
    sets += [f"eval.episodes_per_instance={episodes}", f"eval.min_episodes={check_episodes}"]
    if steps is not None and row != "BC":
        sets.append(f"n_timesteps={steps}")
    sets += list(extra)
    # named relative to the repository in run.json, as every committed record names it
    config = ExperimentConfig.from_yaml(ROOT / TASKS[task]).replace(source=TASKS[task])
    return config.with_overrides(**_parse_pairs(sets, "--set"))


def _load(path: Path, algo: str) -> Any:
    from sb3_gasil.algorithms.bc import BC
    from sb3_gasil.algorithms.gail_sac import GAILSAC
    from sb3_gasil.algorithms.sacfd import SACfD

    return {"gailsac": GAILSAC, "sacfd": SACfD, "bc": BC}[algo].load(path, device="cpu")


def evaluate(config: Any, model: Any, episodes: int = EPISODES) -> dict[str, float]:
    """Deterministic and stochastic success on ``episodes`` held-out episodes (seeds 10,000 on)."""
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy

    env = config.make_env("heldout")
    ids = env.get_wrapper_attr("instance_ids")("heldout")
    per = max(1, episodes // len(ids))
    return {name: float(np.mean(list(evaluate_success(model_policy(model, deterministic=name == "det"), env, ids,
                                                      per).values())))
            for name in ("det", "stoch")}


def run_one(task: str, row: str, seed: int, out: Path, demos: Path, steps: Optional[int] = None,
            extra: Sequence[str] = (), episodes: int = EPISODES, check_episodes: int = CHECK_EPISODES,
            diagnostics: bool = False, tag_suffix: str = "", verbose: int = 0) -> dict[str, Any]:
    """One run, its final and best models evaluated on ``episodes`` episodes; its ``study.json`` (what the report
    reads) returned. ``diagnostics``: a GAILSAC run also logs :mod:`sb3_gasil.adversarial.diagnostics`' ``diag/*``
    (the policy's entropy per action dimension among them) every 2,000 env steps."""
    from sb3_gasil.experiments.run import BEST_MODEL, RESULTS, is_finished, run_experiment

    where = run_dir(task, row, seed, out, tag_suffix)
    done = where / "study.json"
    if done.is_file():
        return json.loads(done.read_text())
    config = row_config(task, row, steps, extra, episodes, check_episodes)
    callbacks = []
    if diagnostics and config.algo == "gailsac":
        from sb3_gasil.adversarial.diagnostics import AdversarialDiagnosticsCallback

        callbacks.append(AdversarialDiagnosticsCallback(freq=2000, seed=seed))
    if not is_finished(where):
        run_experiment(config, seed, where, demos=demos, verbose=verbose, outputs=("csv",), callbacks=callbacks)
    results = json.loads((where / RESULTS).read_text())
    study: dict[str, Any] = {
        "task": task, "row": row, "seed": seed, "algo": config.algo, "overrides": [*ROWS[row], *extra],
        "diagnostics": bool(callbacks), "variant": tag_suffix,
        "demos": shown_path(demos, "demo-dir", keep=3),
        "env_steps": 0 if config.algo == "bc" else int(results["timesteps"]),
        "updates": int(results["gradient_updates"]), "train_seconds": float(results["train_seconds"]),
        "final_det": results["success_heldout"], "final_stoch": results["success_heldout_stoch"],
        "final_episodes": episodes, "curve": results["heldout_curve"],
        "curve_seconds": results.get("heldout_curve_seconds", []),
    }
    best = where / BEST_MODEL
    if best.is_file():
        scores = evaluate(config, _load(best, config.algo), episodes)
        study.update(best_det=scores["det"], best_stoch=scores["stoch"],
                     best_step=(results.get("best_model") or {}).get("num_timesteps"))
    if config.algo != "bc":
        from benchmarks.studies.paper_regime import rollout_windows

        study["rollout"] = rollout_windows(where / "progress.csv")  # holds its peak: last 20% >= 0.8 x best 10k
        study.update({name: fifths(where / "progress.csv", key) for name, key in
                      (("ent_coef", "train/ent_coef"), ("critic_loss", "train/critic_loss"))})
        if callbacks:
            n = int(config.make_env("train").action_space.shape[0])
            study["entropy"] = fifths(where / "progress.csv", "diag/entropy")
            study["entropy_squash"] = {str(d): fifths(where / "progress.csv", f"diag/entropy_squash/{d}")
                                       for d in range(n)}
    done.write_text(json.dumps(study, indent=1))
    return study


def fifths(progress_csv: Path, key: str) -> Optional[list[float]]:
    """``key``'s mean over each fifth of the run's logged rows (``None`` where it was never logged)."""
    from sb3_gasil.experiments.plotting import read_progress

    values = np.asarray(read_progress(progress_csv).get(key, []), float)
    values = values[np.isfinite(values)]
    if len(values) < 5:
        return None
    return [float(part.mean()) for part in np.array_split(values, 5)]


def run(tasks: Sequence[str], rows: Sequence[str], seeds: Sequence[int], out: Path, demo_dir: Path,
        episodes: int, steps: Optional[int], extra: Sequence[str] = (), diagnostics: bool = False,
        tag_suffix: str = "") -> None:
    for task in tasks:
        demos = make_demos(task, episodes, demo_dir)
        for row in rows:
            for seed in seeds:
                t0 = time.perf_counter()
                study = run_one(task, row, seed, out, demos, steps, extra, diagnostics=diagnostics,
                                tag_suffix=tag_suffix)
                print(f"{task} {row} seed {seed}: final {study['final_det']:.2f} / {study['final_stoch']:.2f}, "
                      f"best {study.get('best_det', float('nan')):.2f} ({time.perf_counter() - t0:.0f} s)", flush=True)


# --- report --------------------------------------------------------------------------------------------------
def finished(out: Path, variants: bool = False) -> list[dict[str, Any]]:
    """The finished runs of the study's own rows, or with ``variants`` those of the ``--tag`` variants."""
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("maniskill_own_*/*/study.json"))]
    return [r for r in runs if bool(r.get("variant")) == variants]


def summarise(out: Path) -> dict[str, Any]:
    """``{task: {row: cell}}``: each cell's means and spreads over its seeds, and the seeds' figures."""
    cells: dict[str, dict[str, Any]] = {}
    for study in finished(out):
        cells.setdefault(study["task"], {}).setdefault(study["row"], {"runs": []})["runs"].append(study)
    for rows in cells.values():
        for cell in rows.values():
            runs = sorted(cell["runs"], key=lambda s: s["seed"])
            cell["seeds"] = [s["seed"] for s in runs]
            for key in ("final_det", "final_stoch", "best_det", "best_stoch", "env_steps", "updates", "train_seconds"):
                values = [s[key] for s in runs if s.get(key) is not None]
                if values:
                    cell[key] = float(np.mean(values))
                    cell[key + "_sd"] = float(np.std(values, ddof=1)) if len(values) > 1 else None
    return cells


def _fig(cell: dict[str, Any], key: str) -> str:
    if key not in cell:
        return "-"
    sd = cell.get(key + "_sd")
    return f"{cell[key]:.2f}" + (f" +- {sd:.2f}" if sd is not None else "")


def table(cells: dict[str, Any]) -> str:
    lines = ["| task | row | seeds | final det | final stoch | best model det | env steps | updates | training s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for task in TASKS:
        for row in ROWS:
            cell = cells.get(task, {}).get(row)
            if cell is None:
                continue
            lines.append(f"| {task} | {row} | {cell['seeds']} | {_fig(cell, 'final_det')} | {_fig(cell, 'final_stoch')} "
                         f"| {_fig(cell, 'best_det')} | {cell['env_steps']:.0f} | {cell['updates']:.0f} "
                         f"| {cell['train_seconds']:.0f} |")
    return "\n".join(lines)


def _fifths(values: Optional[Sequence[float]]) -> str:
    return "-" if not values else ", ".join(f"{v:.3g}" for v in values)


def _held(roll: Optional[dict[str, Any]]) -> str:
    """Whether a run's rollouts held their peak, as the tables show it."""
    if not roll:
        return "-"
    return f"{roll['best_10k']:.2f} / {roll['last_20']:.2f} ({'yes' if roll['holds'] else 'no'})"


def learner_table(out: Path) -> str:
    """Per run of an RL row: the entropy coefficient and the critic's loss over each fifth of the run, whether its
    rollouts held their peak (last 20% >= 0.8 of the best 10k-step window), and with diagnostics the policy's
    entropy (SAC's estimate) and the squashing's share of it in each action dimension, over each fifth."""
    lines = ["| task | row | seed | ent coef (fifths) | critic loss (fifths) | rollout success best 10k / last 20% (holds) "
             "| entropy (fifths) | squashing's share per dimension, last fifth |", "|---|---|---|---|---|---|---|---|"]
    for s in finished(out):
        if s["algo"] == "bc":
            continue
        held = _held(s.get("rollout"))
        squash = s.get("entropy_squash") or {}
        last = ", ".join(f"{d}: {v[-1]:.3g}" for d, v in squash.items() if v) or "-"
        lines.append(f"| {s['task']} | {s['row']} | {s['seed']} | {_fifths(s.get('ent_coef'))} | "
                     f"{_fifths(s.get('critic_loss'))} | {held} | {_fifths(s.get('entropy'))} | {last} |")
    return "\n".join(lines)


def variants_table(out: Path) -> str:
    """Per run of a ``--tag`` variant: its overrides, final and best-model success, and its learner's figures (as
    :func:`learner_table`'s), so that a variant reads beside the row it changes."""
    lines = ["| task | row | variant | overrides | seed | final det / stoch | best model det (env steps) "
             "| ent coef (fifths) | critic loss (fifths) | rollout success best 10k / last 20% (holds) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for s in sorted(finished(out, variants=True), key=lambda s: (s["task"], s["row"], s["variant"], s["seed"])):
        held = _held(s.get("rollout"))
        best = f"{s['best_det']:.2f} ({s['best_step']})" if s.get("best_det") is not None else "-"
        lines.append(f"| {s['task']} | {s['row']} | {s['variant']} | {' '.join(s.get('overrides') or []) or '-'} "
                     f"| {s['seed']} | {s['final_det']:.2f} / {s['final_stoch']:.2f} | {best} "
                     f"| {_fifths(s.get('ent_coef'))} | {_fifths(s.get('critic_loss'))} | {held} |")
    return "\n".join(lines)


def plot(cells: dict[str, Any], path: Path) -> Optional[Path]:
    """Per task: success of the training's checks against env steps, and against training seconds."""
    tasks = [t for t in TASKS if t in cells]
    if not tasks:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(tasks), 2, figsize=(10, 3.2 * len(tasks)), squeeze=False)
    for i, task in enumerate(tasks):
        for row, cell in cells[task].items():
            for j, runs in enumerate(cell["runs"]):
                if not runs["curve"]:
                    continue
                steps, success = zip(*runs["curve"])
                kwargs = dict(color=f"C{list(ROWS).index(row)}", alpha=0.8, label=row if j == 0 else None)
                x = steps if runs["env_steps"] else [s for s in steps]
                axes[i][0].plot(x, success, **kwargs)
                if runs["curve_seconds"]:
                    axes[i][1].plot(runs["curve_seconds"], success, **kwargs)
        axes[i][0].set(title=f"{task}: success against env steps (BC: updates)", xlabel="env steps", ylabel="success")
        axes[i][1].set(title=f"{task}: against training seconds", xlabel="training s")
        axes[i][0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def report(out: Path) -> dict[str, Any]:
    cells = summarise(out)
    text = (f"Final model and best model of the training's checks, {EPISODES} held-out episodes each (seeds 10,000 "
            f"on), mean +- sd over seeds; checks during training {CHECK_EPISODES} episodes each. RLPD row: "
            f"{RLPD_UTD} gradient steps per env step.\n\n" + table(cells) + "\n\nThe learners, run by run:\n\n"
            + learner_table(out) + "\n\nThe variants (`run --tag`), run by run:\n\n" + variants_table(out) + "\n")
    png = plot(cells, out / "maniskill_own.png")
    compact = {task: {row: {k: v for k, v in cell.items() if k != "runs"} for row, cell in rows.items()}
               for task, rows in cells.items()}
    write_result(out, "maniskill_own", {"cells": compact, "plot": png.name if png else None}, text)
    print(text)
    return cells


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=("demos", "run", "report"))
    parser.add_argument("--tasks", nargs="+", choices=tuple(TASKS), default=list(TASKS))
    parser.add_argument("--rows", nargs="+", choices=tuple(ROWS), default=list(ROWS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=50, help="the planner's successful demos per task")
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (default: the config's)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="more overrides for every run")
    parser.add_argument("--demo-dir", default="demos/maniskill_own", help="where the demos are made and kept")
    parser.add_argument("--diagnostics", action="store_true", help="GAILSAC runs also log diag/* (entropy per dimension, ...)")
    parser.add_argument("--tag", default="", help="a suffix of the runs' folder (maniskill_own_<task><tag>): a variant's runs")
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    out, demo_dir = Path(args.out), Path(args.demo_dir)
    if args.command == "demos":
        for task in args.tasks:
            print(make_demos(task, args.episodes, demo_dir))
    elif args.command == "run":
        run(args.tasks, args.rows, args.seeds, out, demo_dir, args.episodes, args.steps, args.set, args.diagnostics,
            args.tag)
    else:
        report(out)


if __name__ == "__main__":
    main()
