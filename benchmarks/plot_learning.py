"""Figures from a learning benchmark's JSON (bench_results/learning_<profile>.json).

- expert reward (-log D on policy data) over training, mean over seeds, per method (the paper's Fig. 3);
- each instance's share of the expert buffer at the end, single FIFO (III) vs CLIB (IV) (Fig. 5);
- per-instance training success, III vs IV (Fig. 6);
- held-out and train success per method.

    python -m benchmarks.plot_learning bench_results/learning_state_tokens.json
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _mean_curve(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    grid = np.linspace(0, max(r["steps"] for r in runs), 41)
    ys = []
    for r in runs:
        if len(r["expert_reward_curve"]) < 2:
            continue
        xs, vs = (np.asarray(a, float) for a in zip(*r["expert_reward_curve"]))
        smooth = np.convolve(vs, np.ones(5) / 5, mode="same")  # each point is one discriminator phase
        ys.append(np.interp(grid, xs, smooth, left=np.nan))
    if not ys:
        return grid, np.full_like(grid, np.nan)
    stacked = np.array(ys)
    counts = np.sum(~np.isnan(stacked), axis=0)
    return grid, np.where(counts > 0, np.nansum(stacked, axis=0) / np.maximum(counts, 1), np.nan)


def plot(path: Path) -> list[Path]:
    data = json.loads(path.read_text())
    runs_by_method: dict[str, list[dict]] = defaultdict(list)
    for r in data["runs"]:
        runs_by_method[r["method"]].append(r)
    stem = path.with_suffix("")
    written = []

    fig, ax = plt.subplots(figsize=(6, 4))
    for method, runs in sorted(runs_by_method.items()):
        x, y = _mean_curve(runs)
        ax.plot(x, y, label=f"Method {method}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("disc/expert_reward (mean over seeds)")
    ax.set_title("Expert reward on policy data")
    ax.legend()
    fig.tight_layout()
    fig.savefig(f"{stem}_expert_reward_by_method.png", dpi=100)
    written.append(Path(f"{stem}_expert_reward_by_method.png"))
    plt.close(fig)

    if "III" in runs_by_method and "IV" in runs_by_method:
        fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
        for ax, method in zip(axes, ("III", "IV")):
            run = runs_by_method[method][0]
            held = run.get("instance_shares", {})
            ids = sorted(held, key=int)
            # What the discriminator sees: a single FIFO samples as it stores; CLIB samples each filled slot equally.
            sampled = run.get("sampling_shares") or (
                {i: 1.0 / len(ids) for i in ids} if method == "IV" else held
            )
            x = np.arange(len(ids))
            ax.bar(x - 0.2, [held[i] for i in ids], 0.4, label="share held")
            ax.bar(x + 0.2, [sampled[i] for i in ids], 0.4, label="share of each batch")
            ax.set_xticks(x, ids, fontsize=6)
            ax.set_title(f"Method {method}: expert buffer per instance (seed {run['seed']})")
            ax.set_xlabel("instance")
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(f"{stem}_buffer_shares.png", dpi=100)
        written.append(Path(f"{stem}_buffer_shares.png"))
        plt.close(fig)

        fig, ax = plt.subplots(figsize=(12, 3.5))
        width = 0.4
        for k, method in enumerate(("III", "IV")):
            per = defaultdict(list)
            for r in runs_by_method[method]:
                for iid, v in r["per_instance_train"].items():
                    per[int(iid)].append(v)
            ids = sorted(per)
            ax.bar(np.arange(len(ids)) + k * width, [np.mean(per[i]) for i in ids], width, label=f"Method {method}")
        ax.set_xticks(np.arange(len(ids)) + width / 2, ids, fontsize=6)
        ax.set_xlabel("training instance")
        ax.set_ylabel("success (mean over seeds)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(f"{stem}_per_instance_success.png", dpi=100)
        written.append(Path(f"{stem}_per_instance_success.png"))
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    methods = sorted(runs_by_method)
    for k, split in enumerate(("train", "heldout")):
        means = [np.mean([r[f"success_{split}"] for r in runs_by_method[m]]) for m in methods]
        errs = [np.std([r[f"success_{split}"] for r in runs_by_method[m]]) for m in methods]
        ax.bar(np.arange(len(methods)) + 0.4 * k, means, 0.4, yerr=errs, capsize=3, label=split)
    ax.set_xticks(np.arange(len(methods)) + 0.2, [f"Method {m}" for m in methods])
    ax.set_ylabel("success rate")
    ax.legend()
    fig.tight_layout()
    fig.savefig(f"{stem}_success_by_method.png", dpi=100)
    written.append(Path(f"{stem}_success_by_method.png"))
    plt.close(fig)
    return written


if __name__ == "__main__":
    for p in plot(Path(sys.argv[1])):
        print(p)
