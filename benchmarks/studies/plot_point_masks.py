"""A few frames' points as a policy sees them, coloured by task mask, with each mask's count.

    python -m benchmarks.studies.plot_point_masks --config benchmarks/studies/configs/opencabinetdrawer_balanced.yml \\
        --out benchmarks/results/point_masks_drawer_balanced.png

The frames are the config's env (its robot, source, N and sampling) on the training split: resets with seeds
0, 1, ... and the scripted expert's steps after each, every ``--every``-th frame drawn (top view and side view).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple")


def frames(config_path: str, resets: int, every: int) -> list[dict[str, np.ndarray]]:
    """Observations of ``resets`` expert episodes, every ``every``-th frame, each with its step and instance."""
    import sb3_gasil  # noqa: F401
    from sb3_gasil.experiments.zoo import ExperimentConfig

    config = ExperimentConfig.from_yaml(config_path)
    env = config.make_env("train")
    out = []
    try:
        for seed in range(resets):
            obs, info = env.reset(seed=seed)
            expert = env.unwrapped.make_expert()
            for t in range(env.spec.max_episode_steps or 100):
                if t % every == 0:
                    out.append({**obs, "step": np.array(t), "instance": np.array(env.unwrapped.current_instance_id)})
                obs, _, terminated, truncated, info = env.step(expert.act())
                if terminated or truncated:
                    break
    finally:
        env.close()
    return out


def plot(observations: list[dict[str, np.ndarray]], out: Path) -> dict[str, list[list[int]]]:
    """Top and side views of each frame, mask points coloured; returns each frame's points per mask."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(observations)
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 6.2), squeeze=False)
    counts = []
    for j, obs in enumerate(observations):
        xyz, mask = obs["xyz"], obs["mask"].astype(bool)
        on_any = mask.any(axis=1)
        counts.append([int(c) for c in mask.sum(axis=0)])
        for row, (a, b, label) in enumerate(((0, 1, "top (x, y)"), (0, 2, "side (x, z)"))):
            ax = axes[row, j]
            ax.scatter(xyz[~on_any, a], xyz[~on_any, b], s=3, c="0.7", label="other")
            for k in range(mask.shape[1]):
                ax.scatter(xyz[mask[:, k], a], xyz[mask[:, k], b], s=6, c=COLOURS[k % len(COLOURS)],
                           label=f"mask {k} ({mask[:, k].sum()})")
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
            if row == 0:
                ax.set_title(f"instance {int(obs['instance'])}, step {int(obs['step'])}", fontsize=8)
            if j == 0:
                ax.set_ylabel(label, fontsize=8)
            ax.legend(fontsize=5, loc="lower right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return {"per_mask": counts}


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="benchmarks/studies/configs/opencabinetdrawer_balanced.yml")
    parser.add_argument("--resets", type=int, default=2)
    parser.add_argument("--every", type=int, default=20)
    parser.add_argument("--frames", type=int, default=6, help="at most this many frames are drawn")
    parser.add_argument("--out", default="benchmarks/results/point_masks_drawer_balanced.png")
    args = parser.parse_args(argv)
    observations = frames(args.config, args.resets, args.every)[: args.frames]
    counts = plot(observations, Path(args.out))
    print(json.dumps(counts))


if __name__ == "__main__":
    main()
