"""Method I at a profile's own cadence against the authors' cadence, at an equal env-step budget.

The authors' cadence (their ``train_rl.py``, GAIL branch): 8 envs, 4 SAC updates per 64 env
steps (1 per 16), one discriminator phase of 5 updates per >= 8 finished episodes. Everything
else stays the profile's. Each run logs held-out success (deterministic, every ``--eval-freq``
env steps) against env steps and against training seconds (the evaluations' own time left
out), so the table gives the env steps and the seconds to reach 0.5 held-out success, and the
final success of both policies on both splits.

    python -m benchmarks.cadence --profile state --seeds 0 1 2          # fastdrawer.yml, 40k steps
    python -m benchmarks.cadence --profile state --seeds 0 --steps 4000 --eval-freq 2000  # a smoke run

Writes ``cadence_<profile>.{json,md}`` and ``cadence_<profile>.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.learning import PROFILES

#: the authors' cadence, as GAILSAC arguments (n_envs is the config's own key)
OFFICIAL = {"train_freq": 8, "gradient_steps": 4, "n_disc_updates": 5, "disc_train_freq": (8, "episode")}
OFFICIAL_ENVS = 8
CADENCES = ("profile", "official")
THRESHOLD = 0.5


def updates_per_env_step(config: Any) -> float:
    """SAC updates per env step of a config (train_freq counted in steps of the vec env)."""
    hp = config.hyperparams
    freq = hp.get("train_freq", 1)
    freq = freq[0] if isinstance(freq, (list, tuple)) else freq
    return float(hp.get("gradient_steps", 1)) / (float(freq) * config.n_envs)


def run_one(cadence: str, seed: int, profile: str, steps: Optional[int], eval_freq: int,
            eval_episodes: int) -> dict[str, Any]:
    import torch as th

    import sb3_gasil  # noqa: F401  (registers the envs)
    from sb3_gasil.experiments.callbacks import SuccessEvalCallback
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy
    from sb3_gasil.experiments.zoo import ExperimentConfig

    th.set_num_threads(1)
    config = ExperimentConfig.from_yaml(PROFILES[profile]).with_method("I")
    if cadence == "official":
        config = config.replace(n_envs=OFFICIAL_ENVS).with_hyperparams(**OFFICIAL)
    total = int(steps or config.budget)
    demos = config.record_demos(seed=1_000_000 + 10_000 * seed)
    model = config.build_model(seed, demos, verbose=0)
    env = config.make_env("heldout")
    curve = SuccessEvalCallback(env, env.unwrapped.instance_ids("heldout"), eval_freq,  # type: ignore[attr-defined]
                                episodes_per_instance=eval_episodes)
    t0 = time.time()
    model.learn(total, callback=curve)
    train_seconds = time.time() - t0 - sum(curve.seconds)
    result: dict[str, Any] = {
        "cadence": cadence, "seed": seed, "profile": profile, "steps": total, "n_envs": config.n_envs,
        "updates_per_env_step": updates_per_env_step(config), "gradient_updates": int(model._n_updates),
        "disc_updates": int(model.adversary.disc_updates_done), "train_seconds": train_seconds,
        "curve": [(s, v, t) for (s, v), t in zip(curve.curve, curve.curve_seconds)],
    }
    reached = [(s, t) for (s, v), t in zip(curve.curve, curve.curve_seconds) if v >= THRESHOLD]
    result["steps_to_threshold"], result["seconds_to_threshold"] = reached[0] if reached else (None, None)
    for split in ("train", "heldout"):
        ev = config.make_env(split)
        ids = ev.unwrapped.instance_ids(split)  # type: ignore[attr-defined]
        for policy in ("det", "stoch"):
            rates = evaluate_success(model_policy(model, deterministic=policy == "det"), ev, ids, eval_episodes,
                                     seed=50_000 + seed * 1000)
            result[f"{split}_{policy}"] = float(np.mean(list(rates.values())))
    return result


def _job(args: tuple) -> dict[str, Any]:
    return run_one(*args)


def _mean_sd(values: list[float]) -> str:
    return f"{np.mean(values):.2f} ± {np.std(values):.2f}" if values else "n/a"


def markdown(summary: dict[str, Any]) -> str:
    lines = [
        f"# Cadence: Method I on `{summary['profile']}` ({summary['config']}), {summary['steps']} env steps, "
        f"seeds {summary['seeds']}",
        "",
        f"Held-out curve: deterministic, {summary['eval_episodes']} episodes per held-out instance every "
        f"{summary['eval_freq']} env steps. Final: {summary['eval_episodes']} episodes per instance and policy. "
        f"Seconds are training wall time (evaluations left out), {summary['machine']}, one torch thread per run, "
        f"{summary['workers']} runs side by side.",
        "",
        "| cadence | envs | SAC updates / env step | SAC updates | D updates | train s | "
        f"steps to {THRESHOLD} held-out | seconds to {THRESHOLD} | held-out det | held-out stoch | train det | train stoch |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cadence in CADENCES:
        rs = [r for r in summary["runs"] if r["cadence"] == cadence]
        if not rs:
            continue
        reached = [r for r in rs if r["steps_to_threshold"] is not None]
        to_steps = (f"{np.mean([r['steps_to_threshold'] for r in reached]):.0f} ({len(reached)}/{len(rs)} seeds)"
                    if reached else f"not reached (0/{len(rs)})")
        to_secs = f"{np.mean([r['seconds_to_threshold'] for r in reached]):.0f}" if reached else "-"
        lines.append(
            f"| {cadence} | {rs[0]['n_envs']} | 1/{1 / rs[0]['updates_per_env_step']:.0f} | "
            f"{np.mean([r['gradient_updates'] for r in rs]):.0f} | {np.mean([r['disc_updates'] for r in rs]):.0f} | "
            f"{np.mean([r['train_seconds'] for r in rs]):.0f} | {to_steps} | {to_secs} | "
            + " | ".join(_mean_sd([r[k] for r in rs]) for k in ("heldout_det", "heldout_stoch", "train_det", "train_stoch"))
            + " |"
        )
    lines += ["", "Per seed (held-out det / stoch):", ""]
    for r in summary["runs"]:
        lines.append(f"- {r['cadence']} seed {r['seed']}: {r['heldout_det']:.2f} / {r['heldout_stoch']:.2f}, "
                     f"{r['train_seconds']:.0f} s, first >= {THRESHOLD} at {r['steps_to_threshold']} steps")
    return "\n".join(lines) + "\n"


def plot(summary: dict[str, Any], path: Path) -> Optional[Path]:
    from sb3_gasil.experiments.plotting import plot_curves

    by_steps = {f"{r['cadence']} s{r['seed']}": [(s, v) for s, v, _ in r["curve"]] for r in summary["runs"]}
    by_secs = {f"{r['cadence']} s{r['seed']}": [(t, v) for _, v, t in r["curve"]] for r in summary["runs"]}
    first = plot_curves(by_steps, path, "held-out success (det)", f"Method I, {summary['profile']}: by env steps")
    plot_curves(by_secs, path.with_name(path.stem + "_seconds.png"), "held-out success (det)",
                f"Method I, {summary['profile']}: by training seconds", xlabel="training seconds")
    return first


def run(quick: bool = False, profile: str = "state", cadences: Sequence[str] = CADENCES,
        seeds: Sequence[int] = (0, 1, 2), steps: Optional[int] = None, eval_freq: int = 4000, eval_episodes: int = 3,
        workers: int = 2, out: Optional[Path] = None, tag: str = "") -> dict[str, Any]:
    """Every (cadence, seed) run in ``workers`` processes; writes ``cadence_<profile>[_<tag>].{json,md,png}`` to ``out``."""
    from benchmarks.summary import machine, write_result
    from sb3_gasil.experiments.zoo import ExperimentConfig

    if quick:
        seeds, steps, eval_freq, eval_episodes = seeds[:1], 2000, 1000, 1
    jobs = [(c, s, profile, steps, eval_freq, eval_episodes) for c in cadences for s in seeds]
    t0 = time.time()
    with mp.get_context("spawn").Pool(workers) as pool:
        runs = pool.map(_job, jobs, chunksize=1)
    info = machine()
    summary = {
        "profile": profile, "config": PROFILES[profile].name, "seeds": list(seeds),
        "steps": int(steps or ExperimentConfig.from_yaml(PROFILES[profile]).budget), "eval_freq": eval_freq,
        "eval_episodes": eval_episodes, "workers": workers, "quick": quick,
        "machine": f"{info.get('cpu', 'cpu')} ({info.get('cores', '?')} cores)", "wall_seconds": time.time() - t0,
        "runs": runs,
    }
    if out is not None:
        stem = f"cadence_{profile}" + (f"_{tag}" if tag else "")
        write_result(out, stem, summary, markdown(summary))
        plot(summary, out / f"{stem}.png")
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="state", choices=sorted(PROFILES))
    parser.add_argument("--cadences", nargs="+", default=list(CADENCES), choices=CADENCES)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (default: the config's)")
    parser.add_argument("--eval-freq", type=int, default=4000)
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tag", default="", help="a name for a variant, in the output files' names")
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args()
    summary = run(False, args.profile, args.cadences, args.seeds, args.steps, args.eval_freq, args.eval_episodes,
                  args.workers, Path(args.out), args.tag)
    print(markdown(summary))


if __name__ == "__main__":
    main()
