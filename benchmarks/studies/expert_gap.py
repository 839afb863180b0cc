"""How far a trained policy's actions are from the scripted expert's, on the states the policy itself reaches.

    python -m benchmarks.studies.expert_gap --run-dir benchmarks/results/runs/sapien_drawer_pc_bc_val/BC_logit_s0 \\
        [--run-dir ...] [--split train] [--episodes 2] [--instances 10] --out benchmarks/results/expert_gap_drawer

Each ``--run-dir`` is a :mod:`benchmarks.studies.paper_regime` run (its ``result.json`` names the config, method and
seed; ``model.zip`` is the trained policy). The policy drives its own episodes, deterministic, on the run's
env with the evaluation's seeds (so the successes are those of the run's own evaluation, a check that the
model and env are the ones measured), and at every step :func:`sb3_gasil.experiments.evaluation.expert_gap` asks the
scripted expert what it would do there. Compared with the run's validation loss (the same error on fresh
expert episodes' states), a gap that is larger on the policy's own states, and grows along the episode, is
drift off the demos' states; a gap as small as the validation loss with the episodes still failing is not.

Writes ``<out>.json``, ``<out>.md`` (per run: error by expert phase and action part, where failed episodes
stalled) and ``<out>.png`` (the error along the episode, and by phase).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.studies.paper_regime import load_trained

# Action parts of the project's arm tasks (pd_ee_delta_pose: 3 translation, 3 rotation, then the gripper).
PARTS = {"move": slice(0, 3), "turn": slice(3, 6), "grip": slice(6, None)}
#: Fetch's (the mobile drawer and door): the arm's pd_ee_delta_pose and gripper, then the body (3) and the base
#: (forward speed, turn rate), as the mobile expert writes them
FETCH_PARTS = {"move": slice(0, 3), "turn": slice(3, 6), "grip": slice(6, 7), "body": slice(7, 10), "base": slice(10, 12)}


def action_parts(action_dim: int) -> dict[str, slice]:
    """The named parts of an action of ``action_dim``: the fixed arm's (7), Fetch's (12), else the whole action."""
    if action_dim == 7:
        return PARTS
    if action_dim == 12:
        return FETCH_PARTS
    return {"action": slice(0, None)}


def _grip_index(action_dim: int) -> int:
    grip = action_parts(action_dim).get("grip")
    return action_dim - 1 if grip is None else grip.start


def summarise(episodes: Sequence[Any], n_bins: int = 10) -> dict[str, Any]:
    """Mean squared error by action part, by expert phase, and along the episode (``n_bins`` equal spans)."""
    err = np.concatenate([e.squared_error for e in episodes])
    phases = np.concatenate([np.array(e.phases) for e in episodes])
    named = action_parts(err.shape[1])
    parts = {name: float(err[:, sl].mean()) for name, sl in named.items() if err[:, sl].size}
    by_phase: dict[str, Any] = {}
    for phase in dict.fromkeys(phases.tolist()):
        rows = err[phases == phase]
        by_phase[phase] = {"steps": int(len(rows)), "mse": float(rows.mean()),
                           **{name: float(rows[:, sl].mean()) for name, sl in named.items() if rows[:, sl].size}}
    along = np.zeros(n_bins)
    counts = np.zeros(n_bins)
    for e in episodes:
        per_step = e.squared_error.mean(axis=1)
        bins = np.minimum((np.arange(len(per_step)) * n_bins) // max(1, len(per_step)), n_bins - 1)
        np.add.at(along, bins, per_step)
        np.add.at(counts, bins, 1)
    stalled: dict[str, int] = {}
    for e in episodes:
        if not e.success:
            stalled[e.phases[-1]] = stalled.get(e.phases[-1], 0) + 1
    return {"episodes": len(episodes), "success": float(np.mean([e.success for e in episodes])),
            "steps": int(len(err)), "mse": float(err.mean()), "parts": parts, "by_phase": by_phase,
            "along_episode": (along / np.maximum(counts, 1)).tolist(), "failed_last_phase": stalled}


def closing_distance(episodes: Sequence[Any]) -> Optional[dict[str, Any]]:
    """Where the driver first closed the gripper: the handle's grasp point minus the TCP there (the probe).

    Median distance over the episodes that closed it, the successful and the failed apart, and the mean
    absolute offset per world axis; ``None`` without probes.
    """
    rows = []
    for e in episodes:
        if e.probes is None:
            return None
        actions = e.policy_actions if e.drive == "policy" else e.expert_actions
        closed = np.flatnonzero(actions[:, _grip_index(actions.shape[1])] < 0)
        if len(closed):
            rows.append((e.success, e.probes[closed[0]], int(closed[0])))
    if not rows:
        return {"closed": 0}
    ok = np.array([r[0] for r in rows])
    offset = np.stack([r[1] for r in rows])
    dist = np.linalg.norm(offset, axis=1)

    def median(mask: np.ndarray) -> Optional[float]:
        return float(np.median(dist[mask])) if mask.any() else None

    return {"closed": len(rows), "median_m": float(np.median(dist)), "median_success_m": median(ok),
            "median_failed_m": median(~ok), "mean_abs_xyz_m": np.abs(offset).mean(axis=0).tolist(),
            "median_step": float(np.median([r[2] for r in rows]))}


def validation_mse(run_dir: Path) -> Optional[dict[str, float]]:
    """The run's last logged validation losses (``eval/*_demos_action_mse``), if it logged them."""
    import csv

    path = run_dir / "progress.csv"
    if not path.is_file():
        return None
    last: dict[str, float] = {}
    with path.open() as f:
        for row in csv.DictReader(f):
            for key in ("eval/train_demos_action_mse", "eval/heldout_demos_action_mse"):
                if row.get(key):
                    last[key.split("/")[1]] = float(row[key])
    return last or None


def measure(run_dir: Path, split: str, episodes: int, instances: Optional[int], drive: str = "policy") -> dict[str, Any]:
    import torch as th

    import sb3_gasil  # noqa: F401  (registers the envs)
    from sb3_gasil.experiments.evaluation import expert_gap, model_policy

    th.set_num_threads(1)
    model, config, result = load_trained(run_dir)
    env = config.make_env(split)
    ids = list(env.unwrapped.instance_ids(split))[: instances or None]  # type: ignore[attr-defined]
    t0 = time.time()
    # The evaluation's seeds in benchmarks.studies.paper_regime: episode k of the split is reset with 500_000 + 1000 * seed + k.
    base = env.unwrapped
    # The cabinets: how far from the handle the gripper closes (a policy that cannot place its hand closes short).
    probe = None
    if callable(getattr(base, "handle_grasp_point", None)):
        probe = lambda: (base.handle_grasp_point()[0] - base.agent.tcp.pose.p[0]).cpu().numpy()  # noqa: E731
    eps = expert_gap(model_policy(model, deterministic=True), env, ids, episodes, seed=500_000 + 1000 * result["seed"],
                     drive=drive, probe=probe)
    env.close()
    summary = summarise(eps)
    summary["closing"] = closing_distance(eps)
    expected = result.get(f"{split}_det_per_instance", {})
    if drive == "policy" and episodes == int(config.eval.get("episodes_per_instance", 10)) and expected:
        got = {str(i): float(np.mean([e.success for e in eps if e.instance_id == i])) for i in ids}
        summary["matches_run_evaluation"] = all(abs(got[i] - expected[i]) < 1e-9 for i in got if i in expected)
    summary.update(run=str(run_dir), method=result["method"], seed=result["seed"], config=result["config"],
                   split=split, drive=drive, instances=ids, seconds=time.time() - t0, validation_mse=validation_mse(run_dir),
                   per_episode=[{"instance": e.instance_id, "seed": e.seed, "success": e.success, "steps": len(e.phases),
                                 "mse": float(e.squared_error.mean()), "last_phase": e.phases[-1]} for e in eps])
    return summary


def _closing_cell(c: Optional[dict[str, Any]]) -> str:
    if not c or not c.get("closed"):
        return ""

    def m(v: Optional[float]) -> str:
        return "-" if v is None else f"{v:.3f}"

    return f"{m(c['median_m'])} ({m(c['median_success_m'])} / {m(c['median_failed_m'])}), {c['closed']} episodes"


def _part_names(rows: Sequence[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(name for r in rows for name in r["parts"]))


def write_report(rows: Sequence[dict[str, Any]], out: Path) -> None:
    names = _part_names(rows)

    def cells(values: dict[str, Any], sep: str = " / ") -> str:
        return sep.join(f"{values.get(n, float('nan')):.4f}" for n in names)

    lines = [f"| run | states of | split | episodes | success (det) | steps | gap MSE, all / {' / '.join(names)} "
             "| validation MSE, train / held-out demos | failed episodes' last phase "
             "| gripper first closed, |handle - TCP| median (success / failed), m |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        v = r.get("validation_mse") or {}
        lines.append(f"| {r['run']} | {r['drive']} | {r['split']} | {r['episodes']} | {r['success']:.2f} | {r['steps']} | "
                     f"{r['mse']:.4f} / {cells(r['parts'])} | {v.get('train_demos_action_mse', float('nan')):.4f} / "
                     f"{v.get('heldout_demos_action_mse', float('nan')):.4f} | "
                     + ", ".join(f"{k} {n}" for k, n in sorted(r["failed_last_phase"].items())) + " | "
                     + _closing_cell(r.get("closing")) + " |")
    lines += ["", f"By the expert's phase (steps, MSE all / {' / '.join(names)}):", "",
              f"| run | states of | phase | steps | MSE | {' | '.join(names)} |",
              "| --- | --- | --- | --- | --- |" + " --- |" * len(names)]
    for r in rows:
        for phase, b in r["by_phase"].items():
            lines.append(f"| {r['run']} | {r['drive']} | {phase} | {b['steps']} | {b['mse']:.4f} | {cells(b, ' | ')} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(list(rows), indent=1))


def plot(rows: Sequence[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for r in rows:
        label = (f"{Path(r['run']).parent.name}/{Path(r['run']).name}, {r['drive']}'s states "
                 f"({r['split']}, success {r['success']:.2f})")
        x = (np.arange(len(r["along_episode"])) + 0.5) / len(r["along_episode"])
        style = "-" if r["drive"] == "policy" else "--"
        line, = a.plot(x, r["along_episode"], marker="o", ls=style, label=label)
        for key, val_style in (("train_demos_action_mse", ":"), ("heldout_demos_action_mse", "--")):
            if (r.get("validation_mse") or {}).get(key) is not None:
                a.axhline(r["validation_mse"][key], color=line.get_color(), ls=val_style, lw=1)
        names = list(r["by_phase"])
        b.plot(names, [r["by_phase"][n]["mse"] for n in names], marker="o", ls=style, color=line.get_color(), label=label)
    a.set(xlabel="fraction of the episode", ylabel="MSE to the expert's action", yscale="log",
          title="on the policy's own states (lines: validation MSE on expert states)")
    b.set(xlabel="expert phase", ylabel="MSE to the expert's action", yscale="log", title="by the expert's phase")
    a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    plt.close(fig)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run-dir", nargs="+", required=True)
    parser.add_argument("--split", default="train", choices=("train", "heldout"))
    parser.add_argument("--episodes", type=int, default=2, help="episodes per instance")
    parser.add_argument("--instances", type=int, default=None, help="the split's first N instances (default all)")
    parser.add_argument("--drive", nargs="+", default=["policy", "expert"], choices=("policy", "expert"),
                        help="whose actions are taken: the policy's (its own states) and / or the expert's")
    parser.add_argument("--out", required=True, help="output path without suffix")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    for run_dir in map(Path, args.run_dir):
        for drive in args.drive:
            rows.append(measure(run_dir, args.split, args.episodes, args.instances, drive))
            print(f"{run_dir}, {drive}'s states: success {rows[-1]['success']:.2f}, gap MSE {rows[-1]['mse']:.4f} "
                  f"({rows[-1]['seconds']:.0f} s)", flush=True)
            write_report(rows, out)
    plot(rows, out)


if __name__ == "__main__":
    main()
