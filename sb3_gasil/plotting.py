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
    ]
    panels = [p for p in panels if p[0] in cols and any(v == v for v in cols[p[0]])]
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2), squeeze=False)
    for ax, (key, label) in zip(axes[0], panels):
        ax.plot(steps, cols[key])
        ax.set_xlabel("env steps")
        ax.set_title(label)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return Path(out)


def plot_curves(curves: Mapping[str, Sequence[tuple[float, float]]], out: PathLike, ylabel: str, title: str = "") -> Path:
    """One line per label of (x, y) points; for comparing methods (e.g. the paper's Fig. 3)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, points in curves.items():
        if points:
            xs, ys = zip(*points)
            ax.plot(xs, ys, label=label)
    ax.set_xlabel("env steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return Path(out)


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
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return Path(out)
