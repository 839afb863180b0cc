"""Plots of training runs: the discriminator's health and the expert buffer's make-up."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PathLike = Union[str, Path]


def read_progress(path: PathLike) -> dict[str, list[float]]:
    """Columns of an SB3 ``progress.csv`` as float lists (blank cells become NaN)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cols: dict[str, list[float]] = {}
    for row in rows:
        for key, value in row.items():
            try:
                cols.setdefault(key, []).append(float(value) if value not in ("", None) else float("nan"))
            except ValueError:
                cols.setdefault(key, []).append(float("nan"))
    return cols


def plot_training(progress_csv: PathLike, out: PathLike, title: str = "") -> Optional[Path]:
    """Expert reward, discriminator accuracies, alpha and episode success over env steps."""
    path = Path(progress_csv)
    if not path.is_file():
        return None
    cols = read_progress(path)
    steps = cols.get("time/total_timesteps")
    if not steps:
        return None
    panels = [
        ("disc/expert_reward", "-log D on policy data"),
        ("disc/acc_expert", "D accuracy (expert)"),
        ("disc/acc_generated", "D accuracy (generated)"),
        ("disc/alpha", "alpha"),
        ("rollout/success_rate", "training success rate"),
        ("eval/heldout_success", "held-out success (deterministic)"),
    ]
    panels = [p for p in panels if p[0] in cols and any(v == v for v in cols[p[0]])]
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2), squeeze=False)
    for ax, (key, label) in zip(axes[0], panels):
        # Evaluations land on a few rows only: draw the rows that have a value, with markers.
        points = [(x, y) for x, y in zip(steps, cols[key]) if y == y]
        ax.plot(*zip(*points), marker="o" if len(points) < 30 else None)
        ax.set_xlabel("env steps")
        ax.set_title(label)
    fig.suptitle(title)
    return _save(fig, out)


def _lines(ax, curves: Mapping[str, Sequence[tuple[float, float]]], ylabel: str, title: str, marker: Optional[str],
           xlabel: str = "env steps") -> None:
    """One line per label of (x, y) points on ``ax``, labelled and titled."""
    for label, points in curves.items():
        if points:
            xs, ys = zip(*points)
            ax.plot(xs, ys, marker=marker, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()


def _save(fig, out: PathLike) -> Path:
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return Path(out)


def plot_curves(curves: Mapping[str, Sequence[tuple[float, float]]], out: PathLike, ylabel: str, title: str = "",
                xlabel: str = "env steps") -> Path:
    """One line per label of (x, y) points; for comparing methods (e.g. the paper's Fig. 3)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    _lines(ax, curves, ylabel, title, marker=None, xlabel=xlabel)
    return _save(fig, out)


def plot_bars(values: Mapping[str, Sequence[float]], out: PathLike, ylabel: str, title: str = "") -> Path:
    """Mean and spread per label (e.g. held-out success per method over seeds)."""
    import numpy as np

    labels = list(values)
    means = [float(np.mean(values[k])) for k in labels]
    errs = [float(np.std(values[k])) for k in labels]
    fig, ax = plt.subplots(figsize=(1.2 * len(labels) + 2, 3.5))
    ax.bar(labels, means, yerr=errs, capsize=4)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return _save(fig, out)


def plot_curves_by_task(curves: Mapping[str, Mapping[str, Sequence[tuple[float, float]]]], out: PathLike,
                        ylabel: str) -> Path:
    """One panel per task, one line per method (e.g. held-out success over env steps, the paper's Fig. 3 layout)."""
    tasks = list(curves)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        _lines(ax, curves[task], ylabel, task, marker="o")
    return _save(fig, out)


def plot_run_dirs(run_dirs: Sequence[PathLike], out: PathLike) -> Path:
    """Held-out success and expert reward over env steps, one line per run directory (``sb3-gasil plot``)."""
    import json

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for d in map(Path, run_dirs):
        label = d.name
        results = d / "results.json"
        if results.is_file():
            curve = json.loads(results.read_text()).get("heldout_curve") or []
            if curve:
                xs, ys = zip(*curve)
                axes[0].plot(xs, ys, marker="o", label=label)
        if (d / "progress.csv").is_file():
            cols = read_progress(d / "progress.csv")
            points = [(x, y) for x, y in zip(cols.get("time/total_timesteps", []), cols.get("disc/expert_reward", []))
                      if y == y and x == x]
            if points:
                axes[1].plot(*zip(*points), label=label)
    axes[0].set_title("held-out success (deterministic)")
    axes[1].set_title("expert reward (-log D on policy data)")
    for ax in axes:
        ax.set_xlabel("env steps")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    return _save(fig, out)
