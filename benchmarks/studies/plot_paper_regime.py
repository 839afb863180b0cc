"""Plots of the paper-regime study (``benchmarks.studies.paper_regime``), after the paper's figures.

- ``<stem>_success.png``: held-out and train success per method, deterministic and stochastic, seeds as dots;
- ``<stem>_heldout_curves.png``: held-out success over env steps per method, the baselines drawn in;
- ``<stem>_expert_reward.png``: ``disc/expert_reward`` over env steps per method (Fig. 3);
- ``<stem>_buffer.png``: B_E's demo share, D's accuracy on demos / pushed successes / policy samples,
  and the action spread of demos and pushed successes, over env steps (the self-imitation evidence);
- ``<stem>_instance_share.png``: per-instance share of the expert batches, without and with CLIB (Fig. 5);
- ``<stem>_per_instance.png``: per-instance train success without and with CLIB (Fig. 6);
- ``<stem>_tsne.png``: t-SNE of D's global feature, initial demos against pushed successes (Fig. 4);
- ``<stem>_bc_loss.png``: BC's training loss and action MSE over its updates, per seed.
- ``<stem>_validation.png``: the action error on fresh expert episodes of the training and held-out
  instances over training, beside BC's training error (runs made with ``--validation-demos``).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sb3_gasil.experiments.plotting import read_progress  # noqa: E402

METHOD_ORDER = ("BC", "SACfD", "I", "II", "III", "IV", "V")
COLORS = {"BC": "tab:brown", "SACfD": "tab:pink", "I": "tab:gray", "II": "tab:blue", "III": "tab:orange",
          "IV": "tab:green", "V": "tab:red"}


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _progress(runs_dir: Path, run: dict[str, Any]) -> Optional[dict[str, list[float]]]:
    path = runs_dir / f"{run['method']}_{run['reward_form']}_s{run['seed']}" / "progress.csv"
    return read_progress(path) if path.is_file() else None


def _curve(cols: dict[str, list[float]], key: str, grid: np.ndarray) -> Optional[np.ndarray]:
    if key not in cols or "time/total_timesteps" not in cols:
        return None
    x = np.asarray(cols["time/total_timesteps"], float)
    y = np.asarray(cols[key], float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    return np.interp(grid, x[ok], y[ok], left=np.nan, right=np.nan)


def _mean_curves(runs: list[dict[str, Any]], runs_dir: Path, key: str, grid: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    """Mean over seeds of ``key`` for each (reward form, method)."""
    out: dict[tuple[str, str], list[np.ndarray]] = {}
    for r in runs:
        cols = _progress(runs_dir, r)
        c = None if cols is None else _curve(cols, key, grid)
        if c is not None:
            out.setdefault((r["reward_form"], r["method"]), []).append(c)
    with warnings.catch_warnings():  # grid points before a run's first log are NaN in every seed
        warnings.simplefilter("ignore", RuntimeWarning)
        return {k: np.nanmean(np.stack(v), axis=0) for k, v in out.items()}


def plot_success(runs: list[dict[str, Any]], path: Path) -> None:
    forms = sorted({r["reward_form"] for r in runs})
    fig, axes = plt.subplots(len(forms), 2, figsize=(11, 3.4 * len(forms)), squeeze=False)
    for row, form in enumerate(forms):
        for col, split in enumerate(("heldout", "train")):
            ax = axes[row][col]
            methods = [m for m in METHOD_ORDER if any(r["method"] == m and r["reward_form"] == form for r in runs)]
            for i, m in enumerate(methods):
                for j, policy in enumerate(("det", "stoch")):
                    vals = [r[f"{split}_{policy}"] for r in runs if r["method"] == m and r["reward_form"] == form]
                    x = i + (j - 0.5) * 0.36
                    ax.bar(x, np.mean(vals), width=0.34, color=COLORS[m], alpha=0.9 if policy == "det" else 0.45,
                           edgecolor="black", linewidth=0.5)
                    ax.scatter(np.full(len(vals), x), vals, s=10, color="black", zorder=3)
            ax.set_xticks(range(len(methods)), methods)
            ax.set_ylim(0, 1)
            ax.set_ylabel("success")
            ax.set_title(f"{split}, reward {form} (dark: deterministic, light: stochastic)", fontsize=9)
    _save(fig, path)


def plot_heldout_curves(runs: list[dict[str, Any]], path: Path,
                        title: str = "held-out success during training, reward {form}") -> bool:
    """Held-out success (deterministic, one episode per instance) over env steps, mean over seeds;
    BC, which takes no env steps, as a dashed line at its final value. ``title`` may name ``{form}``."""
    forms = sorted({r["reward_form"] for r in runs if r.get("heldout_det_curve")})
    if not forms:
        return False
    fig, axes = plt.subplots(1, len(forms), figsize=(5.8 * len(forms), 3.8), squeeze=False)
    for ax, form in zip(axes[0], forms):
        for m in METHOD_ORDER:
            rs = [r for r in runs if r["method"] == m and r["reward_form"] == form and r.get("heldout_det_curve")]
            if not rs:
                continue
            if m == "BC":
                ax.axhline(np.mean([r["heldout_det"] for r in rs]), color=COLORS[m], linestyle="--",
                           label=f"BC ({len(rs)} seeds, after {rs[0]['gradient_updates']} updates)")
                continue
            n = min(len(r["heldout_det_curve"]) for r in rs)
            steps = np.asarray([p[0] for p in rs[0]["heldout_det_curve"][:n]])
            vals = np.asarray([[p[1] for p in r["heldout_det_curve"][:n]] for r in rs])
            ax.plot(steps, vals.mean(axis=0), color=COLORS[m], label=f"{m} ({len(rs)} seeds)", marker=".")
        ax.set_ylim(0, 1)
        ax.set_xlabel("env steps")
        ax.set_ylabel("held-out success (deterministic)")
        ax.set_title(title.format(form=form), fontsize=9)
        ax.legend(fontsize=7)
    _save(fig, path)
    return True


def plot_expert_reward(runs: list[dict[str, Any]], runs_dir: Path, path: Path, grid: np.ndarray) -> None:
    forms = sorted({r["reward_form"] for r in runs})
    fig, axes = plt.subplots(1, len(forms), figsize=(5.5 * len(forms), 3.6), squeeze=False)
    curves = _mean_curves(runs, runs_dir, "disc/expert_reward", grid)
    for ax, form in zip(axes[0], forms):
        for m in METHOD_ORDER:
            if (form, m) in curves:
                ax.plot(grid, curves[(form, m)], label=m, color=COLORS[m])
        ax.set_xlabel("env steps")
        ax.set_ylabel("-log D on policy samples")
        ax.set_title(f"expert reward, reward {form} (mean over seeds)", fontsize=9)
        ax.legend(fontsize=8)
    _save(fig, path)


def plot_buffer(runs: list[dict[str, Any]], runs_dir: Path, path: Path, grid: np.ndarray) -> None:
    panels = [
        ("clib/demo_share", "demo share of B_E"),
        ("disc/acc_expert_demo", "D accuracy on demos"),
        ("disc/acc_expert_self", "D accuracy on pushed successes"),
        ("disc/acc_generated", "D accuracy on policy samples"),
        ("clib/action_std_self", "action std, pushed successes"),
        ("rollout/ep_rew_mean", "training-rollout success"),
    ]
    forms = sorted({r["reward_form"] for r in runs})
    fig, axes = plt.subplots(len(forms), len(panels), figsize=(3.2 * len(panels), 2.9 * len(forms)), squeeze=False)
    for row, form in enumerate(forms):
        for col, (key, title) in enumerate(panels):
            ax = axes[row][col]
            curves = _mean_curves(runs, runs_dir, key, grid)
            for m in METHOD_ORDER:
                if (form, m) in curves:
                    ax.plot(grid, curves[(form, m)], label=m, color=COLORS[m])
            if key == "clib/action_std_self":
                demo = _mean_curves(runs, runs_dir, "clib/action_std_demo", grid)
                for (f, m), c in demo.items():
                    if f == form:
                        ax.plot(grid, c, color=COLORS[m], linestyle=":", linewidth=1)
                title += " (dotted: demos)"
            ax.set_title(f"{title}\n(reward {form})", fontsize=8)
            ax.set_xlabel("env steps", fontsize=8)
            ax.tick_params(labelsize=7)
            if col == 0 and ax.get_legend_handles_labels()[0]:  # no curve of this key: no legend
                ax.legend(fontsize=7)
    _save(fig, path)


def plot_instance_share(runs: list[dict[str, Any]], runs_dir: Path, path: Path) -> bool:
    picks = {}
    for m in ("III", "IV"):
        for r in runs:
            if r["method"] == m:
                cols = _progress(runs_dir, r)
                if cols is not None and any(k.startswith("clib/sample_share/") for k in cols):
                    picks[m] = (r, cols)
                    break
    if not picks:
        return False
    fig, axes = plt.subplots(1, len(picks), figsize=(5.5 * len(picks), 3.6), squeeze=False)
    for ax, (m, (r, cols)) in zip(axes[0], picks.items()):
        x = np.asarray(cols["time/total_timesteps"], float)
        for key in sorted(k for k in cols if k.startswith("clib/sample_share/")):
            y = np.asarray(cols[key], float)
            ok = np.isfinite(y)
            ax.plot(x[ok], y[ok], linewidth=0.8)
        ax.set_title(f"Method {m} ({'CLIB' if m == 'IV' else 'one FIFO'}), seed {r['seed']}, reward {r['reward_form']}:\n"
                     "each instance's share of an expert batch", fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel("share")
    _save(fig, path)
    return True


def plot_per_instance(runs: list[dict[str, Any]], path: Path) -> bool:
    sel = {m: [r for r in runs if r["method"] == m] for m in ("III", "IV")}
    if not all(sel.values()):
        return False
    ids = sorted(sel["III"][0]["train_det_per_instance"], key=int)
    fig, ax = plt.subplots(figsize=(12, 3.4))
    width = 0.4
    for j, m in enumerate(("III", "IV")):
        means = [np.mean([r["train_stoch_per_instance"][i] for r in sel[m]]) for i in ids]
        ax.bar(np.arange(len(ids)) + (j - 0.5) * width, means, width=width, color=COLORS[m],
               label=f"{m} ({'CLIB' if m == 'IV' else 'no CLIB'})")
    ax.set_xticks(range(len(ids)), ids, fontsize=7)
    ax.set_xlabel("training instance")
    ax.set_ylabel("stochastic success")
    ax.set_title("per-instance train success without and with CLIB (mean over seeds and reward forms)", fontsize=9)
    ax.legend(fontsize=8)
    _save(fig, path)
    return True


def _tsne_input(runs_dir: Path, run: dict[str, Any]) -> Optional[dict[str, np.ndarray]]:
    path = runs_dir / f"{run['method']}_{run['reward_form']}_s{run['seed']}" / "tsne.npz"
    if path.is_file():
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    if run.get("tsne"):
        return {f"{name}_{part}": np.asarray(run["tsne"][name][part]) for name in ("demo", "self")
                for part in ("features", "instance")}
    return None


def plot_tsne(runs: list[dict[str, Any]], runs_dir: Path, path: Path) -> bool:
    found = next(((r, d) for m in ("V", "IV", "III") for r in runs if r["method"] == m
                  for d in [_tsne_input(runs_dir, r)] if d is not None), None)
    if found is None:
        return False
    from sklearn.manifold import TSNE

    run, data = found
    feats = np.concatenate([data["demo_features"], data["self_features"]]).astype(float)
    emb = TSNE(n_components=2, perplexity=30, init="pca", random_state=0).fit_transform(feats)
    n = len(data["demo_features"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    axes[0].scatter(emb[:n, 0], emb[:n, 1], s=6, label="initial demos", color="tab:blue")
    axes[0].scatter(emb[n:, 0], emb[n:, 1], s=6, label="pushed successes", color="tab:red")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"D's global feature, method {run['method']} seed {run['seed']} (t-SNE)", fontsize=9)
    inst = np.concatenate([data["demo_instance"], data["self_instance"]])
    axes[1].scatter(emb[:, 0], emb[:, 1], s=6, c=inst % 20, cmap="tab20")
    axes[1].set_title("the same, coloured by instance", fontsize=9)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    _save(fig, path)
    return True


def plot_seed_dynamics(runs: list[dict[str, Any]], runs_dir: Path, path: Path, method: str = "I") -> bool:
    """Per seed of one method (logit form): rollout success, critic and actor loss, D's accuracies.

    The evidence for a method that rises and falls within a run: success in the rollouts against
    the critic's loss (the relabelled targets it chases) and the actor's loss (alpha log pi - Q, so
    a rising line is a falling Q).
    """
    chosen = [r for r in runs if r["method"] == method and r["reward_form"] == "logit"]
    series = [(r, _progress(runs_dir, r)) for r in sorted(chosen, key=lambda r: r["seed"])]
    series = [(r, c) for r, c in series if c is not None and "rollout/ep_rew_mean" in c]
    if not series:
        return False
    panels = (("rollout/ep_rew_mean", "rollout success (stochastic)"), ("train/critic_loss", "critic loss"),
              ("train/actor_loss", "actor loss (alpha log pi - Q)"), ("disc/acc_generated", "D accuracy on policy data"))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4))
    for ax, (key, title) in zip(axes, panels):
        for r, cols in series:
            x, y = np.asarray(cols["time/total_timesteps"], float), np.asarray(cols.get(key, []), float)
            ok = np.isfinite(x[: len(y)]) & np.isfinite(y)
            ax.plot(x[: len(y)][ok], y[ok], label=f"s{r['seed']} (held-out {r['heldout_det']:.2f} / {r['heldout_stoch']:.2f})")
        ax.set_title(title)
        ax.set_xlabel("env steps")
        if key == "train/critic_loss":
            ax.set_yscale("log")
    axes[0].legend(fontsize=7, title="final det / stoch", title_fontsize=7)
    fig.suptitle(f"Method {method}, logit reward, per seed", fontsize=10)
    _save(fig, path)
    return True


def plot_bc_loss(runs: list[dict[str, Any]], runs_dir: Path, path: Path) -> bool:
    """BC's ``bc/loss`` and ``bc/action_mse`` over its gradient updates, a line per run; False without BC logs."""
    logs = [(r, cols) for r in runs if r["method"] == "BC" for cols in [_progress(runs_dir, r)]
            if cols is not None and "bc/loss" in cols]
    if not logs:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for r, cols in logs:
        x = np.asarray(cols["time/total_timesteps"], float)
        for ax, key in zip(axes, ("bc/loss", "bc/action_mse")):
            y = np.asarray(cols.get(key, [np.nan] * len(x)), float)
            ok = np.isfinite(x) & np.isfinite(y)
            ax.plot(x[ok], y[ok], label=f"{r['reward_form']} s{r['seed']}")
    for ax, key in zip(axes, ("bc/loss", "bc/action_mse")):
        ax.set_xlabel("BC updates")
        ax.set_title(key, fontsize=9)
        ax.legend(fontsize=7)
    axes[1].set_yscale("log")
    _save(fig, path)
    return True


def plot_validation(runs: list[dict[str, Any]], runs_dir: Path, path: Path) -> bool:
    """The policy's action error on its training batches (BC) and on fresh expert episodes of the training and
    the held-out instances (``--validation-demos``), over training, a panel per run; False without them."""
    logs = [(r, cols) for r in runs for cols in [_progress(runs_dir, r)]
            if cols is not None and "eval/heldout_demos_action_mse" in cols]
    if not logs:
        return False
    fig, axes = plt.subplots(1, len(logs), figsize=(4.2 * len(logs), 3.2), squeeze=False)
    for ax, (r, cols) in zip(axes[0], logs):
        x = np.asarray(cols["time/total_timesteps"], float)
        for key, label in (("bc/action_mse", "training batches"), ("eval/train_demos_action_mse", "fresh, train instances"),
                           ("eval/heldout_demos_action_mse", "fresh, held-out instances")):
            y = np.asarray(cols.get(key, [np.nan] * len(x)), float)
            ok = np.isfinite(x) & np.isfinite(y)
            if ok.any():
                ax.plot(x[ok], y[ok], marker="." if key.startswith("eval") else None, label=label)
        ax.set_yscale("log")
        ax.set_xlabel("BC updates" if r["method"] == "BC" else "env steps")
        ax.set_title(f"{r['method']} {r['reward_form']} s{r['seed']}: held-out det {r['heldout_det']:.2f}", fontsize=9)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("action MSE (deterministic, [-1, 1] scale)")
    _save(fig, path)
    return True


def plot_all(runs: list[dict[str, Any]], runs_dir: Path, out: Path, stem: str) -> list[Path]:
    """Every figure the runs allow; returns the files written."""
    steps = max(r.get("env_steps", r["steps"]) for r in runs)
    grid = np.linspace(0, steps, 101)
    written = [out / f"{stem}_success.png", out / f"{stem}_expert_reward.png", out / f"{stem}_buffer.png"]
    plot_success(runs, written[0])
    plot_expert_reward(runs, runs_dir, written[1], grid)
    plot_buffer(runs, runs_dir, written[2], grid)
    for name, fn in (("heldout_curves", lambda p: plot_heldout_curves(runs, p)),
                     ("instance_share", lambda p: plot_instance_share(runs, runs_dir, p)),
                     ("per_instance", lambda p: plot_per_instance(runs, p)),
                     ("tsne", lambda p: plot_tsne(runs, runs_dir, p)),
                     ("method_I_dynamics", lambda p: plot_seed_dynamics(runs, runs_dir, p)),
                     ("bc_loss", lambda p: plot_bc_loss(runs, runs_dir, p)),
                     ("validation", lambda p: plot_validation(runs, runs_dir, p))):
        p = out / f"{stem}_{name}.png"
        if fn(p):
            written.append(p)
    return written
