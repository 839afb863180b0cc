"""Plots of :mod:`sb3_gasil.adversarial.diagnostics`' ``diag/*`` over env steps, several runs side by side.

    python -m benchmarks.studies.plot_diagnostics benchmarks/results/runs/diag_main/I_logit_s0 \\
        benchmarks/results/runs/bc_mse100/V_logit_s0 --labels "I" "V + BC" --out diag.png

One colour per run; the panels: rollout success; D's reward on the policy's pairs, on the demos and on the demos'
states with the policy's action; the critics' Q on the same; D's reward along successful and failed episodes;
the drawer's opening at the end of failed episodes; the policy's std per action dimension; how much D's reward
on a demo pair drops when one action dimension is the policy's; the entropy coefficient and the BC distance.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sb3_gasil.experiments.plotting import read_progress  # noqa: E402

STYLES = ("-", "--", ":", "-.")


def _series(cols: dict[str, list[float]], key: str) -> tuple[np.ndarray, np.ndarray]:
    steps = np.asarray(cols.get("time/total_timesteps", []), float)
    values = np.asarray(cols.get(key, []), float)[: len(steps)]
    keep = np.isfinite(values)
    return steps[: len(values)][keep], values[keep]


def plot_diagnostics(run_dirs: Sequence[Path], labels: Optional[Sequence[str]], out: Path, title: str = "") -> Path:
    """Draw the panels for ``run_dirs`` (each with a ``progress.csv``) into ``out``."""
    labels = list(labels or [p.name for p in run_dirs])
    if len(labels) != len(run_dirs):
        raise ValueError(f"--labels: expected {len(run_dirs)} labels, got {len(labels)}")
    panels: list[tuple[str, list[tuple[str, str]]]] = [
        ("rollout success (last 100 episodes)", [("rollout/ep_rew_mean", "")]),
        ("D's reward", [("diag/reward_policy", "policy's pairs"), ("diag/reward_demo", "demos"),
                        ("diag/reward_demo_pi", "demo states, policy's action")]),
        ("critics' min Q", [("diag/q_policy", "policy's pairs"), ("diag/q_demo", "demos"),
                            ("diag/q_demo_pi", "demo states, policy's action")]),
        ("D's mean reward along episodes", [("diag/ep_reward_success", "successful"), ("diag/ep_reward_failed", "failed")]),
        ("failed episodes: final open fraction", [("diag/failed_final/open_fraction", "")]),
        ("policy std per action dim (demo states)", [(f"diag/policy_std/{d}", f"dim {d}") for d in range(4)]),
        ("D's reward drop, one action dim the policy's", [(f"diag/reward_swap/{d}", f"dim {d}") for d in range(4)]),
        ("entropy coefficient", [("train/ent_coef", "")]),
        ("MSE(policy's action, demo action)", [("diag/bc_mse", "")]),
    ]
    fig, axes = plt.subplots(3, 3, figsize=(16, 12))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for run_idx, (run, label) in enumerate(zip(run_dirs, labels)):
        cols = read_progress(run / "progress.csv")
        color = colors[run_idx % len(colors)]
        _, demo_reward = _series(cols, "diag/reward_demo")
        for ax, (name, series) in zip(axes.flat, panels):
            for style_idx, (key, part) in enumerate(series):
                steps, values = _series(cols, key)
                if key.startswith("diag/reward_swap/") and len(demo_reward) == len(values):
                    values = demo_reward - values
                if len(values):
                    ax.plot(steps, values, STYLES[style_idx % len(STYLES)], color=color,
                            label=f"{label}{', ' + part if part else ''}", lw=1.2)
            ax.set_title(name, fontsize=10)
            ax.set_xlabel("env steps")
    for ax in axes.flat:
        ax.legend(fontsize=6)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run directories holding a progress.csv")
    parser.add_argument("--labels", nargs="*", default=None)
    parser.add_argument("--title", default="")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/diagnostics.png"))
    args = parser.parse_args(argv)
    print(plot_diagnostics(args.runs, args.labels, args.out, args.title))


if __name__ == "__main__":
    main()
