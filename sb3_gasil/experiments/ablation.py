"""``sb3-gasil ablate``: methods x tasks x seeds from zoo configs, resumable, to a Table III layout.

Each run is :func:`sb3_gasil.experiments.run.run_experiment` in its own process, into
``<out>/<env id>/<method>_s<seed>/``; a run whose ``results.json`` exists is skipped, so an
ablation that was stopped (or killed) goes on where it was. The tables:

- ``ablation.md``: one row per method, per task the train and held-out success (deterministic
  policy; the stochastic one beside it), mean +/- std over seeds, and the seeds' count;
- ``ablation.csv``: one row per run and instance (task, method, seed, split, policy, instance, success);
- ``ablation.json``: the same summary as the markdown, with per-seed values;
- ``ablation_heldout.png``: held-out success over env steps per method and task (mean over seeds).

The baselines are rows too: ``--methods BC SACfD`` run the config with ``algo: bc`` / ``sacfd``.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import numpy as np

from sb3_gasil.experiments.run import RESULTS, is_finished
from sb3_gasil.experiments.zoo import ExperimentConfig

BASELINES = {"BC": "bc", "SACfD": "sacfd"}
ROW_ORDER = ("BC", "SACfD", "I", "II", "III", "IV", "V")


def variant(config: ExperimentConfig, method: str) -> ExperimentConfig:
    """The config for one table row: a GAILSAC method, or a baseline on the same settings."""
    if method in BASELINES:
        return config.with_method("I").replace(algo=BASELINES[method])
    return config.with_method(method).replace(algo="gailsac")


def run_dir(out: Path, config: ExperimentConfig, method: str, seed: int) -> Path:
    return out / config.env_id / f"{method}_s{seed}"


def _job(args: tuple[str, str, int, str, Optional[int], int]) -> dict[str, Any]:
    import torch as th

    from sb3_gasil.experiments.run import run_experiment

    config_path, method, seed, out, total, threads = args
    th.set_num_threads(threads)
    config = variant(ExperimentConfig.from_yaml(config_path), method)
    try:
        res = run_experiment(config, seed, out, total_timesteps=total, outputs=("csv", "tensorboard"), verbose=0)
    except BaseException as err:  # noqa: BLE001  (reported per run; a SystemExit in a pool worker would hang the pool)
        return {"error": f"{type(err).__name__}: {err}", "method": method, "seed": seed, "out": out}
    return {"method": method, "seed": seed, "out": out, "success_heldout": res["success_heldout"]}


def run_ablation(configs: Sequence[Union[str, Path]], methods: Sequence[str], seeds: Sequence[int], out: Union[str, Path],
                 workers: int = 1, total_timesteps: Optional[int] = None, threads: int = 1) -> dict[str, Any]:
    """Run every missing run, then write the tables; returns the summary."""
    out = Path(out)
    parsed = [(str(p), ExperimentConfig.from_yaml(p)) for p in configs]  # every config checked before any run
    for method in methods:
        if method not in ROW_ORDER:
            raise ValueError(f"methods: expected names from {ROW_ORDER}, got {method!r}")
    jobs = []
    for path, config in parsed:
        for method in methods:
            variant(config, method)  # a method the config cannot run fails here, not in a worker
            for seed in seeds:
                d = run_dir(out, config, method, seed)
                if not is_finished(d):
                    jobs.append((path, method, seed, str(d), total_timesteps, threads))
    done_before = len(parsed) * len(methods) * len(seeds) - len(jobs)
    print(f"{len(jobs)} runs to do, {done_before} already finished, in {out} ({workers} workers)", flush=True)
    failures = []
    if jobs:
        t0 = time.time()
        with mp.get_context("spawn").Pool(workers) as pool:
            for n, res in enumerate(pool.imap_unordered(_job, jobs), 1):
                head = f"[{n}/{len(jobs)} {time.time() - t0:.0f} s] {res['method']} s{res['seed']}"
                if "error" in res:
                    failures.append(res)
                    print(f"{head} FAILED: {res['error']}", flush=True)
                else:
                    print(f"{head}: held-out success {res['success_heldout']:.2f} ({res['out']})", flush=True)
    summary = write_tables(out)
    summary["failures"] = failures
    return summary


def load_results(out: Union[str, Path]) -> list[dict[str, Any]]:
    """Every finished run under ``out`` (``<env id>/<row>_s<seed>/results.json``)."""
    runs = []
    for path in sorted(Path(out).glob(f"*/*/{RESULTS}")):
        res = json.loads(path.read_text())
        res["row"] = path.parent.name.rsplit("_s", 1)[0]
        res["dir"] = str(path.parent)
        runs.append(res)
    return runs


def _mean_std(values: list[float]) -> str:
    return f"{np.mean(values):.2f} +/- {np.std(values):.2f}" if values else ""


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    cells: dict[str, dict[str, dict[str, list[float]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in runs:
        for key in ("success_train", "success_heldout", "success_train_stoch", "success_heldout_stoch"):
            if key in r:
                cells[r["env_id"]][r["row"]][key].append(float(r[key]))
    tasks = sorted(cells)
    rows = [m for m in ROW_ORDER if any(m in cells[t] for t in tasks)]
    return {"tasks": tasks, "rows": rows,
            "cells": {t: {m: dict(cells[t][m]) for m in rows if m in cells[t]} for t in tasks}}


def write_tables(out: Union[str, Path]) -> dict[str, Any]:
    """``ablation.md``, ``.csv``, ``.json`` and ``ablation_heldout.png`` from the finished runs under ``out``."""
    out = Path(out)
    runs = load_results(out)
    summary = summarise(runs)
    lines = ["# Ablation (success rate, mean +/- std over seeds; det = deterministic policy, stoch = stochastic)", ""]
    header = ["method"]
    for t in summary["tasks"]:
        header += [f"{t} train det", f"{t} held-out det", f"{t} held-out stoch", f"{t} seeds"]
    lines += ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for m in summary["rows"]:
        row = [m]
        for t in summary["tasks"]:
            c = summary["cells"][t].get(m, {})
            row += [_mean_std(c.get("success_train", [])), _mean_std(c.get("success_heldout", [])),
                    _mean_std(c.get("success_heldout_stoch", [])), str(len(c.get("success_heldout", [])))]
        lines.append("| " + " | ".join(row) + " |")
    (out / "ablation.md").write_text("\n".join(lines) + "\n")
    (out / "ablation.json").write_text(json.dumps(summary, indent=1))
    with open(out / "ablation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "method", "seed", "split", "policy", "instance", "success"])
        for r in runs:
            for split in ("train", "heldout"):
                for policy, suffix in (("det", ""), ("stoch", "_stoch")):
                    for iid, rate in r.get(f"success_{split}{suffix}_per_instance", {}).items():
                        w.writerow([r["env_id"], r["row"], r["seed"], split, policy, iid, rate])
    plot = plot_heldout_curves(runs, out / "ablation_heldout.png")
    summary["plot"] = str(plot) if plot else None
    return summary


def plot_heldout_curves(runs: list[dict[str, Any]], path: Path) -> Optional[Path]:
    """Held-out success over env steps, mean over seeds, one line per method, one panel per task."""
    from sb3_gasil.experiments.plotting import plot_curves_by_task

    curves: dict[str, dict[str, list[tuple[float, float]]]] = defaultdict(dict)
    grouped: dict[tuple[str, str], list[list[tuple[float, float]]]] = defaultdict(list)
    for r in runs:
        if r.get("heldout_curve"):
            grouped[(r["env_id"], r["row"])].append([tuple(p) for p in r["heldout_curve"]])
    for (task, row), seeds in grouped.items():
        n = min(len(c) for c in seeds)
        curves[task][row] = [(seeds[0][i][0], float(np.mean([c[i][1] for c in seeds]))) for i in range(n)]
    if not curves:
        return None
    return plot_curves_by_task(curves, path, ylabel="held-out success (det)")
