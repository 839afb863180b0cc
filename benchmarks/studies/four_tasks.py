"""The paper's four tasks on their default (mobile) robots from points: BC, Method I and Method V, a Table III of ours.

    python -m benchmarks.studies.four_tasks run --tasks drawer door chair bucket --methods BC I V --seeds 0 1
    python -m benchmarks.studies.four_tasks evaluate          # 10 episodes per held-out instance, each finished run
    python -m benchmarks.studies.four_tasks report            # benchmarks/results/four_tasks.{md,json,png}

Each task runs its shipped config (:data:`TASKS`: Fetch for the drawer and the door, the dual-arm mobile Panda for
the chair and the bucket; 256 part-balanced mesh points measured from the TCP, no joint velocities) through
:mod:`benchmarks.studies.paper_regime`, one process per run, into ``benchmarks/results/runs/four_tasks_<task>/``. The GAIL
rows carry the behaviour-cloning term through the shared encoder (:data:`TERM`); BC runs the config's ``bc``
block. ``run`` and ``evaluate`` skip what is done, so the study resumes where it stopped.

The report gives per task and method the mean over seeds of held-out success (deterministic / stochastic; from
the 100-episode evaluation where a run has one, else the run's own 20 episodes, marked), train success
(deterministic), env steps, updates and training seconds; the mean over the four tasks for a method that has
all four; the paper's Table III beside it (:data:`PAPER`); and the held-out curves, one panel per task.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.studies import paper_regime
from benchmarks.summary import write_result

ROOT = Path(__file__).resolve().parents[2]
#: task -> its shipped config
TASKS = {
    "drawer": "zoo_configs/opencabinetdrawer_mobile_pointcloud.yml",
    "door": "zoo_configs/opencabinetdoor_mobile_pointcloud.yml",
    "chair": "zoo_configs/pushchair_mobile.yml",
    "bucket": "zoo_configs/movebucket_mobile_pointcloud.yml",
}
METHODS = ("BC", "I", "V")
#: the GAIL rows' behaviour-cloning term: on the actor's head and, through the shared encoder, on its features
TERM = ("bc_term.coef=300", "bc_term.encoder_coef=300")
STEPS = 100_000
EPISODES = 10  # per held-out instance in the larger evaluation (100 episodes on 10 instances)
#: the paper's Table III (train / held-out success, 3 seeds x 100 trials, its budgets of 0.8-2.9M env steps)
PAPER = {
    "I": {"drawer": (0.43, 0.36), "door": (0.25, 0.15), "chair": (0.19, 0.11), "bucket": (0.16, 0.11), "mean": (0.26, 0.18)},
    "V": {"drawer": (0.61, 0.65), "door": (0.41, 0.33), "chair": (0.27, 0.24), "bucket": (0.27, 0.19), "mean": (0.39, 0.36)},
}


def tag(task: str) -> str:
    return f"four_tasks_{task}"


def runs_dir(task: str, out: Path) -> Path:
    return out / "runs" / tag(task)


def run(tasks: Sequence[str], methods: Sequence[str], seeds: Sequence[int], steps: int, workers: int, out: Path,
        demo_cache: Optional[str]) -> None:
    """Every (task, method, seed) run not yet finished, through :func:`benchmarks.studies.paper_regime.main`."""
    for task in tasks:
        common = ["--config", TASKS[task], "--reward-forms", "logit", "--seeds", *map(str, seeds), "--steps",
                  str(steps), "--workers", str(workers), "--tag", tag(task), "--out", str(out)]
        if demo_cache:
            common += ["--demo-cache", demo_cache]
        baselines = [m for m in methods if m in paper_regime.BASELINES]
        gail = [m for m in methods if m not in paper_regime.BASELINES]
        if baselines:
            paper_regime.main([*common, "--methods", *baselines])
        if gail:
            paper_regime.main([*common, "--methods", *gail, "--set", *TERM])


def finished(task: str, out: Path) -> list[Path]:
    return sorted(p.parent for p in runs_dir(task, out).glob("*_logit_s*/result.json"))


def evaluate(tasks: Sequence[str], out: Path, workers: int) -> None:
    """The larger held-out evaluation of every finished run that has its model (:mod:`benchmarks.studies.reevaluate`)."""
    from benchmarks.studies import reevaluate

    for task in tasks:
        dirs = [d for d in finished(task, out) if (d / "model.zip").is_file()]
        if dirs:
            reevaluate.evaluate_runs(dirs, "heldout", EPISODES, workers)


def run_row(run_dir: Path) -> dict[str, Any]:
    """One run's figures: the 100-episode held-out evaluation where there is one, else the run's own."""
    from benchmarks.studies import reevaluate

    result = json.loads((run_dir / "result.json").read_text())
    larger = reevaluate.evaluation_path(run_dir, "heldout", EPISODES)
    row = {"method": result["method"], "seed": result["seed"], "train_det": result["train_det"],
           "train_stoch": result["train_stoch"], "env_steps": result["env_steps"],
           "updates": result["gradient_updates"], "train_seconds": result["train_seconds"],
           "curve": result["heldout_det_curve"], "heldout_det_own": result["heldout_det"]}
    if larger.is_file():
        ev = json.loads(larger.read_text())
        row.update(heldout_det=ev["det"], heldout_stoch=ev["stoch"], heldout_episodes=ev["episodes"])
    else:
        n = len(result["heldout_det_per_instance"]) * int(result["settings"]["eval"].get("episodes_per_instance", 2))
        row.update(heldout_det=result["heldout_det"], heldout_stoch=result["heldout_stoch"], heldout_episodes=n)
    return row


def summarise(out: Path, tasks: Sequence[str] = tuple(TASKS), methods: Sequence[str] = METHODS) -> dict[str, Any]:
    """``{cells: {method: {task: cell}}, mean: {method: ...}}``: each cell the mean over its seeds and the seeds' rows."""
    cells: dict[str, dict[str, Any]] = {m: {} for m in methods}
    for task in tasks:
        rows = [run_row(d) for d in finished(task, out)]
        for method in methods:
            mine = sorted((r for r in rows if r["method"] == method), key=lambda r: r["seed"])
            if not mine:
                continue
            cell = {k: float(np.mean([r[k] for r in mine]))
                    for k in ("heldout_det", "heldout_stoch", "train_det", "env_steps", "updates", "train_seconds")}
            cell.update(seeds=[r["seed"] for r in mine], runs=mine,
                        heldout_episodes=min(r["heldout_episodes"] for r in mine))
            cells[method][task] = cell
    mean = {}
    for method in methods:
        if all(t in cells[method] for t in TASKS):
            mean[method] = {k: float(np.mean([cells[method][t][k] for t in TASKS]))
                            for k in ("heldout_det", "heldout_stoch", "train_det")}
    return {"tasks": list(tasks), "methods": list(methods), "steps": STEPS, "term": list(TERM), "cells": cells,
            "mean": mean, "paper": PAPER}


def _cell(cell: Optional[dict[str, Any]]) -> str:
    if cell is None:
        return "not run"
    mark = "" if cell["heldout_episodes"] >= 100 else f" ({cell['heldout_episodes']} ep.)"
    return (f"{cell['heldout_det']:.2f} / {cell['heldout_stoch']:.2f}{mark}, train {cell['train_det']:.2f}; "
            f"{len(cell['seeds'])} seed(s)")


def markdown(summary: dict[str, Any]) -> str:
    tasks = list(TASKS)
    lines = ["Held-out success, deterministic / stochastic (100 episodes a run, 10 per held-out instance, unless "
             "marked), and train success (deterministic), mean over seeds.", "",
             "| method | " + " | ".join(tasks) + " | four-task mean, held-out det / stoch, train det |",
             "|---" * (len(tasks) + 2) + "|"]
    for method in summary["methods"]:
        cells = summary["cells"][method]
        mean = summary["mean"].get(method)
        avg = (f"{mean['heldout_det']:.2f} / {mean['heldout_stoch']:.2f}, train {mean['train_det']:.2f}" if mean
               else "not every task")
        label = method if method == "BC" else f"{method} + BC term"
        lines.append(f"| {label} | " + " | ".join(_cell(cells.get(t)) for t in tasks) + f" | {avg} |")
    for method, paper in PAPER.items():
        lines.append(f"| paper's {method} (train / held-out) | "
                     + " | ".join(f"{paper[t][0]:.2f} / {paper[t][1]:.2f}" for t in tasks)
                     + f" | held-out {paper['mean'][1]:.2f}, train {paper['mean'][0]:.2f} |")
    lines += ["", "Budgets: env steps (GAIL rows), gradient updates and training seconds, mean over seeds.", "",
              "| method | task | seeds | env steps | updates | training s | held-out det per seed |",
              "|---|---|---|---|---|---|---|"]
    for method in summary["methods"]:
        for task, cell in summary["cells"][method].items():
            per_seed = ", ".join(f"{r['heldout_det']:.2f}" for r in cell["runs"])
            lines.append(f"| {method} | {task} | {cell['seeds']} | {cell['env_steps']:.0f} | {cell['updates']:.0f} | "
                         f"{cell['train_seconds']:.0f} | {per_seed} |")
    return "\n".join(lines)


def plot(summary: dict[str, Any], path: Path) -> None:
    """Held-out success (10 episodes a point) over training, one panel per task, the mean over seeds per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(TASKS), figsize=(4 * len(TASKS), 3.2), sharey=True)
    for ax, task in zip(np.atleast_1d(axes), TASKS):
        for method in summary["methods"]:
            cell = summary["cells"][method].get(task)
            if cell is None:
                continue
            curves = [np.asarray(r["curve"], dtype=float) for r in cell["runs"] if r["curve"]]
            if not curves:
                continue
            n = min(len(c) for c in curves)
            ys = np.mean([c[:n, 1] for c in curves], axis=0)
            if method == "BC":  # its curve is over gradient updates, not env steps: its final figure as a line
                ax.axhline(cell["heldout_det"], ls="--", color="gray", label="BC (final, held-out)")
            else:
                ax.plot(curves[0][:n, 0], ys, marker="o", ms=3, label=f"{method} + term")
        ax.set_title(task)
        ax.set_xlabel("env steps")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    np.atleast_1d(axes)[0].set_ylabel("held-out success (det)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(out: Path, name: str = "four_tasks") -> dict[str, Any]:
    summary = summarise(out)
    write_result(out, name, summary, markdown(summary))
    plot(summary, out / f"{name}.png")
    return summary


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("run", "evaluate", "report"))
    parser.add_argument("--tasks", nargs="+", choices=tuple(TASKS), default=list(TASKS))
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--steps", type=int, default=STEPS, help="env steps per GAIL run (BC: its config's updates)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--demo-cache", default=None, metavar="DIR")
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.command == "run":
        run(args.tasks, args.methods, args.seeds, args.steps, args.workers, out, args.demo_cache)
    elif args.command == "evaluate":
        evaluate(args.tasks, out, args.workers)
    else:
        print(markdown(report(out)))


if __name__ == "__main__":
    main()
