"""The behaviour-cloning term's study: its variants and Methods I-V with it, beside the paper regime's rows without it.

Every row is the paper regime (``zoo_configs/fastdrawer_paper_regime.yml``, logit reward, 100k env steps, the
authors' cadence), run by ``benchmarks.studies.paper_regime`` under a tag (``runs/<tag>/``); the rows without the term
and BC's are the committed study's (``paper_regime_noise05.json``, same seeds and evaluation).

    python -m benchmarks.studies.bc_term_study          # benchmarks/results/bc_term_study.{md,json} and _heldout_curves.png

The no-collapse criterion is :func:`benchmarks.studies.paper_regime.rollout_windows`' (rollout success over the last 20%
of training >= 0.8 x its best 10k-step window); the committed study kept no progress files, so its rows have none.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.studies.paper_regime import bootstrap_difference, load_runs, rollout_windows, run_name

RESULTS = Path(__file__).resolve().parents[1] / "results"
#: the processor of the committed study's runs (their result files predate the ``machine`` record)
COMMITTED_CPU = "Intel Xeon"
#: the processor of the tags' first runs, made before result files recorded it (the BC term's first session)
TAG_CPU = "AMD EPYC"
#: BC rerun on another processor (runs/<tag>/): the bar for the rows that ran there, since runs part where float
#: rounding differs between processor families
BC_RERUNS = ("amd_baselines",)
#: (label, tag, method, what the tag's overrides are, reward form)
VARIANTS = (
    ("BC term, MSE, coef 100", "bc_mse100", "I", "bc_term.coef=100", "logit"),
    ("BC term, MSE, coef 300", "bc_mse300", "I", "bc_term.coef=300", "logit"),
    ("BC term, MSE, coef 300 -> 30", "bc_anneal300_30", "I", "bc_term.coef=300 bc_term.coef_final=30", "logit"),
    ("BC term, MSE, coef 10 x mean|Q|", "bc_q10", "I", "bc_term.coef=10 bc_term.weighting=q_scaled", "logit"),
    ("BC term, log-likelihood, coef 5", "bc_ll5", "I", "bc_term.coef=5 bc_term.loss=log_likelihood", "logit"),
    ("BC term, MSE, coef 100 -> 10", "bc_mse100to10", "I", "bc_term.coef=100 bc_term.coef_final=10", "logit"),
    *((f"{m} + BC term (coef 100)", "bc_mse100", m, "bc_term.coef=100", "logit") for m in ("II", "III", "IV", "V")),
    *((f"{m} + BC term (coef 300)", "bc_mse300", m, "bc_term.coef=300", "logit") for m in ("II", "III", "IV", "V")),
    *((f"{m} + BC term (coef 300), -log D reward", "bc_mse300", m, "bc_term.coef=300", "neg_log_d")
      for m in ("I", "II", "III", "IV", "V")),
)
#: the chosen learner's rows (Methods I-V with the term at coef 300) and the form they are compared within
CHOSEN = {"logit": ("BC term, MSE, coef 300", *(f"{m} + BC term (coef 300)" for m in ("II", "III", "IV", "V"))),
          "neg_log_d": tuple(f"{m} + BC term (coef 300), -log D reward" for m in ("I", "II", "III", "IV", "V"))}
KEYS = ("heldout_det", "heldout_stoch", "train_det", "train_stoch")


def _row(label: str, runs: list[dict[str, Any]], runs_dir: Optional[Path], overrides: str,
         cpu: str = TAG_CPU) -> dict[str, Any]:
    """One table row; ``cpu``: the processor of runs whose result file does not record it."""
    runs = sorted(runs, key=lambda r: r["seed"])
    cpus = sorted({r.get("machine", {}).get("cpu") or cpu for r in runs})
    row: dict[str, Any] = {"label": label, "method": runs[0]["method"], "reward_form": runs[0]["reward_form"],
                           "overrides": overrides, "seeds": [r["seed"] for r in runs], "cpu": " + ".join(cpus),
                           "train_seconds": float(np.mean([r["train_seconds"] for r in runs])),
                           "env_steps": int(np.mean([r.get("env_steps", r["steps"]) for r in runs])),
                           "gradient_updates": int(np.mean([r.get("gradient_updates", 0) for r in runs]))}
    for key in KEYS:
        vals = [float(r[key]) for r in runs]
        row[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "per_seed": vals}
    windows = []
    if runs_dir is not None:
        for r in runs:
            w = rollout_windows(runs_dir / run_name(r["method"], r["reward_form"], r["seed"]) / "progress.csv")
            if w is not None:
                windows.append(w)
    row["windows"] = windows
    row["curves"] = [r.get("heldout_det_curve", []) for r in runs]
    return row


def build(results: Path = RESULTS, seeds: Sequence[int] = (0, 1, 2, 3, 4)) -> dict[str, Any]:
    committed = json.loads((results / "paper_regime_noise05.json").read_text())["runs"]
    base = {m: [r for r in committed if r["method"] == m and r["reward_form"] == "logit" and r["seed"] in seeds]
            for m in ("BC", "I", "II", "III", "IV", "V")}
    rows = [_row("BC (committed study)", base["BC"], None, "", COMMITTED_CPU),
            *[_row(f"{m} without the term (committed study)", base[m], None, "", COMMITTED_CPU)
              for m in ("I", "II", "III", "IV", "V") if base[m]]]
    for label, tag, method, overrides, form in VARIANTS:
        runs_dir = results / "runs" / tag
        runs = ([r for r in load_runs(runs_dir) if r["method"] == method and r["reward_form"] == form and r["seed"] in seeds]
                if runs_dir.is_dir() else [])
        if runs:
            rows.append(_row(label, runs, runs_dir, overrides))
    bcs = [r for r in rows if r["label"].startswith("BC (")]
    for tag in BC_RERUNS:
        runs_dir = results / "runs" / tag
        runs = [r for r in load_runs(runs_dir) if r["method"] == "BC" and r["seed"] in seeds] if runs_dir.is_dir() else []
        if runs:
            bcs.append(_row(f"BC (rerun, {tag})", runs, None, ""))
            rows.insert(len(bcs) - 1, bcs[-1])
    for row in rows:
        # the bar is BC on the same processor where there is one, else the committed study's
        bc = next((b for b in bcs if b["cpu"] == row["cpu"]), bcs[0])
        if row is not bc:
            row["bc_label"] = bc["label"]
            _difference(row, bc, "BC")
    by_label = {row["label"]: row for row in rows}
    chosen: dict[str, Any] = {}
    for form, labels in CHOSEN.items():
        present = [by_label[label] for label in labels if label in by_label]
        ref = next((r for r in present if r["method"] == "I"), None)
        if ref is None:
            continue
        for row in present:
            if row is not ref:
                _difference(row, ref, "I")
            without = by_label.get(f"{row['method']} without the term (committed study)")
            if without is not None and form == without["reward_form"]:
                _difference(row, without, "without")
        chosen[form] = [row["label"] for row in present]
    return {"rows": rows, "chosen": chosen}


def _difference(row: dict[str, Any], other: dict[str, Any], name: str) -> None:
    """``row``'s held-out det and stoch minus ``other``'s on the seeds both have (two at least), with a 95%
    bootstrap interval paired by seed: ``heldout_<policy>_minus_<name>`` and ``..._ci95``."""
    same = [s for s in row["seeds"] if s in other["seeds"]]
    if len(same) < 2:
        return
    for policy in ("det", "stoch"):
        key = f"heldout_{policy}"
        mine = [v for s, v in zip(row["seeds"], row[key]["per_seed"]) if s in same]
        theirs = [v for s, v in zip(other["seeds"], other[key]["per_seed"]) if s in same]
        row[f"{key}_minus_{name}"] = float(np.mean(mine) - np.mean(theirs))
        row[f"{key}_minus_{name}_ci95"] = bootstrap_difference(mine, theirs, paired=True)


def _cell(row: dict[str, Any], key: str) -> str:
    return f"{row[key]['mean']:.2f} +/- {row[key]['std']:.2f}"


def _diff(row: dict[str, Any], key: str) -> str:
    if key not in row:
        return ""
    lo, hi = row[f"{key}_ci95"]
    return f"{row[key]:+.2f} [{lo:+.2f}, {hi:+.2f}]"


def write(study: dict[str, Any], results: Path = RESULTS) -> Path:
    lines = ["# The behaviour-cloning term in the paper regime (FastDrawer, half expert noise, "
             "100k env steps, 1 SAC update per 16 env steps; logit reward unless a row says otherwise)", "",
             "Success, mean +/- std over seeds (10 episodes per instance and policy). Held-out - BC: the difference "
             "from BC's row on the same seeds and the same processor (runs part where float rounding differs), with a "
             "95% bootstrap interval over seeds, paired by seed. Holds: rollout success over "
             "the last 20% of training >= 0.8 x its best 10k-step window (runs with a progress file).", "",
             "| row | seeds | held-out det | held-out stoch | train det | train stoch | held-out det - BC | "
             "held-out stoch - BC | holds | env steps | SAC updates | training s | processor |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in study["rows"]:
        diffs = [_diff(row, f"heldout_{policy}_minus_BC") for policy in ("det", "stoch")]
        w = row["windows"]
        holds = f"{sum(x['holds'] for x in w)} of {len(w)}" if w else ""
        lines.append(f"| {row['label']} | {len(row['seeds'])} | {_cell(row, 'heldout_det')} | {_cell(row, 'heldout_stoch')} "
                     f"| {_cell(row, 'train_det')} | {_cell(row, 'train_stoch')} | {diffs[0]} | {diffs[1]} | {holds} "
                     f"| {row['env_steps']} | {row['gradient_updates']} | {row['train_seconds']:.0f} | {row['cpu']} |")
    by_label = {row["label"]: row for row in study["rows"]}
    for form, labels in study.get("chosen", {}).items():
        reward = "logit reward" if form == "logit" else "-log D reward (the paper's)"
        lines += ["", f"## Methods I-V on the chosen learner (BC term, MSE, coef 300), {reward}", "",
                  "Does the progressive D (II), self-imitation (III), CLIB (IV) or all of them (V) add anything over "
                  "GAIL + BC (I)? Difference from I on the same seeds, 95% bootstrap interval over seeds, paired by seed; the rows "
                  "without the term ran on another processor (see the table above), BC's on the same one.", "",
                  "| method | seeds | held-out det | held-out stoch | - I, det | - I, stoch | - without the term (committed study), det "
                  "| - BC, det | holds | training s |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for label in labels:
            row = by_label[label]
            w = row["windows"]
            holds = f"{sum(x['holds'] for x in w)} of {len(w)}" if w else ""
            lines.append(f"| {row['method']} | {len(row['seeds'])} | {_cell(row, 'heldout_det')} | "
                         f"{_cell(row, 'heldout_stoch')} | {_diff(row, 'heldout_det_minus_I')} | "
                         f"{_diff(row, 'heldout_stoch_minus_I')} | {_diff(row, 'heldout_det_minus_without')} | "
                         f"{_diff(row, 'heldout_det_minus_BC')} | {holds} | "
                         f"{row['train_seconds']:.0f} |")
    lines += ["", "Per seed, held-out det: "]
    for row in study["rows"]:
        w = row["windows"]
        per = ", ".join(f"s{s}: {v:.2f}" for s, v in zip(row["seeds"], row["heldout_det"]["per_seed"]))
        win = "; rollout best 10k -> last 20%: " + ", ".join(f"{x['best_10k']:.2f} -> {x['last_20']:.2f}" for x in w) if w else ""
        lines.append(f"- {row['label']}: {per}{win}")
    (results / "bc_term_study.md").write_text("\n".join(lines) + "\n")
    (results / "bc_term_study.json").write_text(json.dumps(study, indent=1))
    _plot(study, results / "bc_term_study_heldout_curves.png")
    return results / "bc_term_study.md"


def _plot(study: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(20, 5.5), sharey=True)
    for row in study["rows"]:
        curves = [c for c in row["curves"] if c]
        if row["label"].startswith("BC ("):
            for ax in axes:
                ax.axhline(row["heldout_det"]["mean"], color="tab:brown", ls="--", label="BC (final)")
            continue
        if not curves:
            continue
        steps = np.asarray([s for s, _ in curves[0]])
        n = min(len(c) for c in curves)
        mean = np.mean([[v for _, v in c[:n]] for c in curves], axis=0)
        ax = axes[2] if row.get("reward_form") == "neg_log_d" else axes[0] if row["method"] == "I" else axes[1]
        ax.plot(steps[:n], mean, label=f"{row['label']} ({len(curves)} seeds)")
    axes[0].set_title("Method I: without the term, and its variants")
    axes[1].set_title("Methods II-V with and without the term")
    axes[2].set_title("Methods I-V with the term (coef 300), -log D reward")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.set_ylabel("held-out success (det, 1 episode per instance)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    print(write(build(args.results), args.results).read_text())


if __name__ == "__main__":
    main()
