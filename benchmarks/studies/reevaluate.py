"""A larger evaluation of finished study runs: more episodes per instance, on episode seeds the run never used.

    python -m benchmarks.studies.reevaluate --runs benchmarks/results/runs/sapien_drawer_pc_tcp_novel/BC_logit_s* \\
        benchmarks/results/runs/sapien_drawer_pc_tcp_novel_separate/*_logit_s* \\
        --episodes 10 --workers 2 --name reevaluate_sapien_drawer_pc

A :mod:`benchmarks.studies.paper_regime` run measures success at the config's episodes per instance (2 on the SAPIEN
drawer: 20 held-out episodes, a standard error of about 0.11 at a success of 0.4), enough to tell a run that
learns from one that does not, not to rank two that both learn. This evaluates each run's saved ``model.zip``
again, deterministic and stochastic, with ``--episodes`` per instance, on episode seeds
``700,000 + 1000 * seed`` (the run's own evaluation used ``500,000 + 1000 * seed``, its held-out curve
``900,000``), so the two evaluations are independent samples of the same policy's success.

Each run's numbers go to ``evaluation_<split>_e<N>.json`` beside its ``result.json`` (a run that has one is
skipped, so the study resumes), and the report to ``<out>/<name>.{md,json,png}``: per run both evaluations
with their binomial standard errors, per method the mean over seeds, and each method's difference from
Method I, paired by seed where the seeds match.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import signal
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.studies.paper_regime import METHOD_ORDER, POLICIES, _exit_on_signal, bootstrap_difference, load_trained
from benchmarks.summary import shown_path

#: episode seeds of this evaluation: ``SEED_BASE + 1000 * run seed + k`` (the run's own: 500,000 + ...)
SEED_BASE = 700_000


def evaluation_path(run_dir: Path, split: str, episodes: int) -> Path:
    return run_dir / f"evaluation_{split}_e{episodes}.json"


def evaluate_run(run_dir: Path, split: str = "heldout", episodes: int = 10, seed_base: int = SEED_BASE) -> dict[str, Any]:
    """One run's ``model.zip`` evaluated on ``split`` with ``episodes`` per instance, episode ``k`` seeded
    ``seed_base + 1000 * seed + k`` and torch's generator seeded for the stochastic policy, so a rerun gives the
    same row (``seed_base=500_000`` with the config's episodes repeats the run's own deterministic evaluation;
    its stochastic one drew from the generator where training left it)."""
    import torch as th

    import sb3_gasil  # noqa: F401  (registers the envs)
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy

    th.set_num_threads(1)
    model, config, result = load_trained(run_dir)
    env = config.make_env(split)
    ids = env.unwrapped.instance_ids(split)  # type: ignore[attr-defined]
    seed = int(seed_base) + 1000 * int(result["seed"])
    row: dict[str, Any] = {
        "run": shown_path(run_dir, "runs", keep=2), "tag": run_dir.parent.name, "method": result["method"],
        "reward_form": result["reward_form"], "seed": int(result["seed"]), "split": split,
        "instances": len(ids), "episodes_per_instance": int(episodes), "episodes": int(episodes) * len(ids),
        "episode_seed": seed,
        # the run's own evaluation ran the config's count (a study run with --eval-episodes records no other)
        "own_episodes_per_instance": int(config.eval.get("episodes_per_instance", 10)),
    }
    t0 = time.time()
    for policy in POLICIES:
        th.manual_seed(seed)  # the stochastic policy's draws: the same on a rerun
        rates = evaluate_success(model_policy(model, deterministic=policy == "det"), env, ids, episodes, seed=seed)
        row[policy] = float(np.mean(list(rates.values())))
        row[f"{policy}_per_instance"] = {str(k): v for k, v in rates.items()}
        row[f"own_{policy}"] = float(result[f"{split}_{policy}"])
    row["seconds"] = time.time() - t0
    env.close()
    return row


def _job(args: tuple[str, str, int]) -> dict[str, Any]:
    from sb3_gasil.common.atomic import atomic_write_text

    run_dir, split, episodes = args
    try:
        row = evaluate_run(Path(run_dir), split, episodes)
        atomic_write_text(evaluation_path(Path(run_dir), split, episodes), json.dumps(row, indent=1))
        return row
    except BaseException as err:  # noqa: B036  (a SystemExit in a pool worker would hang the pool)
        return {"error": f"{type(err).__name__}: {err}", "run": run_dir}


def evaluate_runs(run_dirs: Sequence[Path], split: str = "heldout", episodes: int = 10,
                  workers: int = 1) -> list[dict[str, Any]]:
    """Every run's row: read where its file exists, else evaluated (``workers`` processes)."""
    for run_dir in run_dirs:  # every run checked before any is evaluated
        for name in ("result.json", "model.zip"):
            if not (run_dir / name).is_file():
                raise SystemExit(f"reevaluate: {run_dir / name}: no such file (a finished benchmarks.studies.paper_regime "
                                 "run keeps both)")
    todo = [str(d) for d in run_dirs if not evaluation_path(d, split, episodes).is_file()]
    print(f"{len(todo)} of {len(run_dirs)} runs to evaluate ({episodes} episodes per {split} instance, "
          f"{workers} workers)", flush=True)
    if todo:
        t0 = time.time()
        with mp.get_context("spawn").Pool(min(workers, len(todo))) as pool:
            for done, row in enumerate(pool.imap_unordered(_job, [(d, split, episodes) for d in todo]), 1):
                if "error" in row:
                    raise SystemExit(f"reevaluate: {row['run']}: {row['error']}")
                print(f"[{done}/{len(todo)} {time.time() - t0:.0f} s] {row['run']}: det {row['det']:.2f} "
                      f"(own {row['own_det']:.2f}), stoch {row['stoch']:.2f} (own {row['own_stoch']:.2f})", flush=True)
    return [json.loads(evaluation_path(d, split, episodes).read_text()) for d in run_dirs]


def standard_error(success: float, episodes: int) -> float:
    """The binomial standard error of a success rate over ``episodes`` episodes."""
    return float(np.sqrt(success * (1.0 - success) / episodes))


def _own_episodes(row: dict[str, Any]) -> int:
    return int(row["own_episodes_per_instance"]) * int(row["instances"])


def _label(row: dict[str, Any], rows: Sequence[dict[str, Any]]) -> str:
    """The method, with its tag where two tags hold the same method."""
    tags = {r["tag"] for r in rows if r["method"] == row["method"]}
    return row["method"] if len(tags) == 1 else f"{row['method']} ({row['tag']})"


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per method: seeds, both evaluations' means, per-seed values and the difference from Method I."""
    if len({(r["split"], r["episodes_per_instance"]) for r in rows}) > 1:
        raise ValueError("reevaluate: the rows mix splits or episode counts; summarise one evaluation at a time")
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in sorted(rows, key=lambda r: int(r["seed"])):
        groups.setdefault(_label(row, rows), []).append(row)
    order = sorted(groups, key=lambda k: (METHOD_ORDER.index(groups[k][0]["method"])
                                          if groups[k][0]["method"] in METHOD_ORDER else len(METHOD_ORDER), k))
    table: dict[str, Any] = {}
    for label in order:
        group = groups[label]
        entry: dict[str, Any] = {"seeds": [r["seed"] for r in group], "episodes": group[0]["episodes"],
                                 "own_episodes": _own_episodes(group[0])}
        for policy in POLICIES:
            values = [r[policy] for r in group]
            entry[policy] = {"mean": float(np.mean(values)), "per_seed": values,
                             "se_per_seed": [standard_error(v, r["episodes"]) for v, r in zip(values, group)],
                             "own_mean": float(np.mean([r[f"own_{policy}"] for r in group])),
                             "own_per_seed": [r[f"own_{policy}"] for r in group]}
        table[label] = entry
    base = table.get("I")
    if base is not None:
        for label, entry in table.items():
            if label == "I":
                continue
            paired = entry["seeds"] == base["seeds"]
            for policy in POLICIES:
                low, high = bootstrap_difference(entry[policy]["per_seed"], base[policy]["per_seed"], paired=paired)
                entry[policy]["minus_I"] = entry[policy]["mean"] - base[policy]["mean"]
                entry[policy]["minus_I_ci95"] = [low, high]
                entry[policy]["minus_I_paired"] = paired
    return table


def write_report(rows: Sequence[dict[str, Any]], out: Path, name: str) -> dict[str, Any]:
    """``<out>/<name>.{md,json,png}``."""
    table = summarise(rows)
    split, per = rows[0]["split"], rows[0]["episodes_per_instance"]
    lines = [f"# A larger evaluation of finished runs: {per} episodes per {split} instance", "",
             f"Each run's saved model, evaluated again on episode seeds {SEED_BASE:,} + 1000 x seed (the run's own "
             "evaluation: 500,000 + 1000 x seed), deterministic (det) and stochastic (stoch); +/- is the binomial "
             "standard error of one run's rate, and the difference from Method I's 95% interval resamples the "
             "seeds (paired by seed where the seeds match; with fewer than 5 seeds it is only their spread).", "",
             "## Per method (mean over seeds)", "",
             "| method | seeds | episodes per run | det | stoch | own evaluation det / stoch (episodes) "
             "| det - I (95% CI) | stoch - I (95% CI) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, e in table.items():
        diffs = []
        for policy in POLICIES:
            if "minus_I" in e[policy]:
                low, high = e[policy]["minus_I_ci95"]
                mark = "" if e[policy]["minus_I_paired"] else " (unpaired)"
                diffs.append(f"{e[policy]['minus_I']:+.2f} [{low:+.2f}, {high:+.2f}]{mark}")
            else:
                diffs.append("")
        lines.append(f"| {label} | {', '.join(map(str, e['seeds']))} | {e['episodes']} | {e['det']['mean']:.2f} "
                     f"| {e['stoch']['mean']:.2f} | {e['det']['own_mean']:.2f} / {e['stoch']['own_mean']:.2f} "
                     f"({e['own_episodes']}) | {diffs[0]} | {diffs[1]} |")
    lines += ["", "## Per run", "",
              "| run | det | det, own evaluation | stoch | stoch, own evaluation | seconds |",
              "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        n, own_n = r["episodes"], _own_episodes(r)
        cells = []
        for policy in POLICIES:
            cells.append(f"{r[policy]:.2f} +/- {standard_error(r[policy], n):.2f}")
            cells.append(f"{r[f'own_{policy}']:.2f} +/- {standard_error(r[f'own_{policy}'], own_n):.2f}")
        lines.append(f"| {r['tag']}/{Path(r['run']).name} | {' | '.join(cells)} | {r['seconds']:.0f} |")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.md").write_text("\n".join(lines) + "\n")
    (out / f"{name}.json").write_text(json.dumps({"split": split, "episodes_per_instance": per, "table": table,
                                                  "runs": list(rows)}, indent=1))
    plot(rows, out / f"{name}.png")
    return table


def plot(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """Each run's success in both evaluations, with +/- 1 standard error, det and stoch side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 0.45 * len(rows) + 1.8), sharey=True)
    names = [f"{r['tag']}/{Path(r['run']).name}" for r in rows]
    y = np.arange(len(rows))
    for ax, policy in zip(axes, POLICIES):
        for offset, key, label, colour in ((-0.15, f"own_{policy}", "own evaluation", "#999999"),
                                           (0.15, policy, f"{rows[0]['episodes_per_instance']} per instance", "#c0392b")):
            n = [r["episodes"] if key == policy else _own_episodes(r) for r in rows]
            values = [r[key] for r in rows]
            ax.errorbar(values, y + offset, xerr=[standard_error(v, k) for v, k in zip(values, n)], fmt="o",
                        color=colour, label=label, capsize=3)
        ax.set_xlim(-0.05, 1.05)
        ax.set_title(f"{rows[0]['split']} success, {policy}")
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, names, fontsize=8)
    axes[0].invert_yaxis()
    axes[1].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", required=True, help="paper_regime run directories (result.json, model.zip)")
    parser.add_argument("--split", default="heldout", choices=("train", "heldout"))
    parser.add_argument("--episodes", type=int, default=10, help="episodes per instance and policy")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default="benchmarks/results")
    parser.add_argument("--name", default="reevaluate")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        raise SystemExit(f"reevaluate: --episodes: expected >= 1, got {args.episodes}")
    # `kill` (SIGTERM) ends it as Ctrl-C does: the pool's exit stops its workers too.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    rows = evaluate_runs([Path(d) for d in args.runs], args.split, args.episodes, args.workers)
    write_report(rows, Path(args.out), args.name)
    print((Path(args.out) / f"{args.name}.md").read_text())


if __name__ == "__main__":
    main()
