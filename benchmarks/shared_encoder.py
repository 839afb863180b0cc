"""The shared critic encoder (``PointCloudPolicy(shared_critic_encoder=True)``) beside separate extractors.

Two measurements, each side by side in one process, by turns:

- ``update``: the time of SB3's SAC update (``SAC.train``, one gradient step at a time, on a fixed
  batch of the profile's own observations, so that neither sampling nor D's relabelling is in it),
  separate / shared, on the FastDrawer point-cloud profile at 256 points and on the SAPIEN drawer
  (``zoo_configs/opencabinetdrawer.yml``: mesh source, 256 points, batch 256); goal >= 1.8x;
- ``learning``: Method I on ``zoo_configs/fastdrawer_pointcloud.yml``, separate and shared, one run
  at a time (separate then shared for each seed), held-out success (deterministic and stochastic),
  env steps and training seconds.

    python -m benchmarks.shared_encoder update [--quick] [--out DIR]
    python -m benchmarks.shared_encoder learning --seeds 0 --steps 40000 [--out DIR] [--name NAME]
    python -m benchmarks.shared_encoder merge --inputs DIR/a.json DIR/b.json [--out DIR] [--name NAME]

A learning study resumes (runs already in ``DIR/NAME.json`` are kept); studies run side by side, one
seed each under its own ``--name``, are joined into one table (with per-encoder means) by ``merge``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from benchmarks.summary import write_result
from sb3_gasil.policies.sac import ENCODER_LAYOUTS, with_encoder_layout

ZOO = Path(__file__).resolve().parent.parent / "zoo_configs"
#: the profiles of the update timing: zoo config, the env settings changed, and the batch size
UPDATE_PROFILES: dict[str, dict[str, Any]] = {
    "FastDrawer, 256 points": dict(config=ZOO / "fastdrawer_pointcloud.yml", env_kwargs=dict(n_points=256)),
    "SAPIEN drawer, mesh, 256 points": dict(config=ZOO / "opencabinetdrawer.yml", env_kwargs={}),
}
GOAL = 1.8
#: the encoder layouts (:data:`sb3_gasil.policies.sac.ENCODER_LAYOUTS`)
VARIANTS = tuple(ENCODER_LAYOUTS)


def _policy_kwargs(config: Any, variant: str) -> dict[str, Any]:
    """The config's policy options with the variant's layout, whatever layout the config chose."""
    return with_encoder_layout(config.hyperparams.get("policy_kwargs", {}), variant)


def _models(config: Any, batch_size: int, seed: int = 0) -> dict[str, Any]:
    """A SAC model per variant on one env of ``config``, each holding the same fixed batch of real observations."""
    import numpy as np
    import torch as th
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import configure

    env = config.make_env()
    models = {}
    for variant in VARIANTS:
        th.manual_seed(seed)
        sac_keys = ("gamma", "tau", "learning_rate")
        model = SAC("PointCloudPolicy", env, buffer_size=batch_size + 1, learning_starts=0, batch_size=batch_size,
                    policy_kwargs=_policy_kwargs(config, variant), seed=seed, device="cpu",
                    **{k: v for k, v in config.hyperparams.items() if k in sac_keys})
        model.set_logger(configure(None, []))
        models[variant] = model
    # One batch of the env's own observations (random actions), for both models.
    rng = np.random.default_rng(seed)
    buffer = models["separate"].replay_buffer
    obs, _ = env.reset(seed=seed)
    for _ in range(batch_size):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        buffer.add({k: v[None] for k, v in obs.items()}, {k: v[None] for k, v in next_obs.items()}, action[None],
                   np.array([reward]), np.array([terminated]), [{}])
        obs = next_obs if not (terminated or truncated) else env.reset()[0]
    batch = buffer.sample(batch_size)
    env.close()
    for model in models.values():
        model.replay_buffer.sample = lambda *args, _batch=batch, **kwargs: _batch  # type: ignore[method-assign]
    return models


def profile_models(name: str) -> tuple[Any, int, dict[str, Any]]:
    """The config of update profile ``name``, its batch size, and a model per layout holding one fixed batch."""
    from sb3_gasil.experiments.zoo import ExperimentConfig

    spec = UPDATE_PROFILES[name]
    config = ExperimentConfig.from_yaml(spec["config"])
    config = config.replace(env_kwargs={**config.env_kwargs, **spec["env_kwargs"]})
    batch_size = int(config.hyperparams["batch_size"])
    return config, batch_size, _models(config, batch_size)


def _time_by_turns(fns: dict[str, Callable[[], None]], rounds: int) -> dict[str, list[float]]:
    """Seconds of each function per round, called in turn (the order reversed every other round)."""
    for fn in fns.values():
        fn()  # warm-up
    seconds: dict[str, list[float]] = {name: [] for name in fns}
    for r in range(rounds):
        for name in (list(fns) if r % 2 == 0 else list(fns)[::-1]):
            t0 = time.perf_counter()
            fns[name]()
            seconds[name].append(time.perf_counter() - t0)
    return seconds


def update_time(name: str, rounds: int = 8, updates_per_round: int = 8) -> dict[str, Any]:
    """SAC update seconds, separate and shared, on one profile (one torch thread)."""
    import torch as th

    th.set_num_threads(1)
    config, batch_size, models = profile_models(name)

    def update(model: Any) -> Callable[[], None]:
        from stable_baselines3 import SAC

        return lambda: SAC.train(model, gradient_steps=updates_per_round, batch_size=batch_size)

    seconds = _time_by_turns({v: update(m) for v, m in models.items()}, rounds)
    per_update = {v: statistics.median(s) / updates_per_round for v, s in seconds.items()}
    ratios = [a / b for a, b in zip(seconds["separate"], seconds["shared"])]
    target, online = "shared-next-target", "shared-online-next"
    return {"profile": name, "n_points": config.env_kwargs.get("n_points"), "batch_size": batch_size,
            "width": config.hyperparams["policy_kwargs"]["features_extractor_kwargs"]["width"],
            "rounds": rounds, "updates_per_round": updates_per_round,
            "separate_ms_per_update": 1e3 * per_update["separate"], "shared_ms_per_update": 1e3 * per_update["shared"],
            "ratio": per_update["separate"] / per_update["shared"], "ratio_per_round": ratios, "goal": GOAL,
            "shared_next_from_target_ms_per_update": 1e3 * per_update[target],
            "shared_over_next_from_target": per_update["shared"] / per_update[target],
            "separate_over_next_from_target": per_update["separate"] / per_update[target],
            "shared_online_next_ms_per_update": 1e3 * per_update[online],
            "shared_over_online_next": per_update["shared"] / per_update[online],
            "separate_over_online_next": per_update["separate"] / per_update[online]}


def update_table(results: list[dict[str, Any]]) -> str:
    lines = ["| profile | batch | separate, ms / update | shared, ms / update | separate / shared (goal >= 1.8) "
             "| per round (min-max) | shared with a' from the target, ms / update | shared / that | separate / that "
             "| shared with Q' on the online features, ms / update | shared / that | separate / that |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        extra = ""
        for key in ("next_from_target", "online_next"):
            ms = r.get(f"shared_{key}_ms_per_update")
            extra += (f"| {ms:.1f} | {r[f'shared_over_{key}']:.2f} | {r[f'separate_over_{key}']:.2f} "
                      if ms is not None else "| - | - | - ")
        extra += "|"
        lines.append(f"| {r['profile']} | {r['batch_size']} | {r['separate_ms_per_update']:.1f} "
                     f"| {r['shared_ms_per_update']:.1f} | {r['ratio']:.2f} "
                     f"| {min(r['ratio_per_round']):.2f}-{max(r['ratio_per_round']):.2f} " + extra)
    return "\n".join(lines)


def run(quick: bool = False, profiles: Sequence[str] = tuple(UPDATE_PROFILES)) -> dict[str, Any]:
    """The update timing on every profile (``quick``: FastDrawer only, two short rounds)."""
    if quick:
        results = [update_time(next(iter(UPDATE_PROFILES)), rounds=2, updates_per_round=1)]
    else:
        results = [update_time(p) for p in profiles]
    return {"runs": results, "table": update_table(results)}


def learning(seeds: Sequence[int], steps: int, eval_freq: Optional[int] = None,
             out: Optional[Path] = None, name: str = "shared_encoder_learning",
             variants: Sequence[str] = VARIANTS[:2]) -> dict[str, Any]:
    """Method I on the quick point-cloud profile, each of ``variants`` for each seed (by default separate then
    shared), one run at a time.

    With ``out``, the table is written after every run, and runs already in ``out/<name>.json`` (same
    steps) are kept and not run again: a stopped study resumes where it stopped.
    """
    from benchmarks.learning import run_one
    from sb3_gasil.experiments.zoo import ExperimentConfig

    config = ExperimentConfig.from_yaml(ZOO / "fastdrawer_pointcloud.yml")
    runs = _load_runs(out / f"{name}.json", steps) if out is not None and (out / f"{name}.json").exists() else []
    done = {(r["variant"], r["seed"]) for r in runs}
    t0 = time.time()
    for seed in seeds:
        for variant in variants:
            if (variant, seed) in done:
                print(f"{variant} seed {seed}: kept from {out / f'{name}.json'}", flush=True)
                continue
            extra = {"policy_kwargs": _policy_kwargs(config, variant)}
            result = run_one("I", seed, steps, "quick", extra=extra, eval_freq=eval_freq)
            runs.append({"variant": variant, **result})
            print(f"{variant} seed {seed}: held-out {result['success_heldout']:.2f} / {result['success_heldout_stoch']:.2f}"
                  f", {result['train_seconds']:.0f} s", flush=True)
            if out is not None:  # after every run: a stopped study keeps what it did
                _write_learning(out, name, runs, steps, time.time() - t0)
    return _learning_summary(runs, steps, time.time() - t0)


def _load_runs(path: Path, steps: Optional[int] = None) -> list[dict[str, Any]]:
    """The runs of a written learning table, checked: every run names its variant and seed, at ``steps``."""
    try:
        data = json.loads(path.read_text())
        runs = list(data["runs"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a learning table of benchmarks.shared_encoder ({exc!r})") from exc
    for i, r in enumerate(runs):
        missing = [k for k in ("variant", "seed", "steps", "success_heldout", "success_heldout_stoch",
                               "train_seconds") if k not in r]
        if missing:
            raise ValueError(f"{path}: run {i} lacks {', '.join(missing)}")
        if r["variant"] not in VARIANTS:
            raise ValueError(f"{path}: run {i} has variant {r['variant']!r}, expected one of {VARIANTS}")
        if steps is not None and r["steps"] != steps:
            raise ValueError(f"{path}: run {i} ({r['variant']}, seed {r['seed']}) has {r['steps']} env steps, "
                             f"this study {steps}; give it another --name")
    return runs


def merge(paths: Sequence[Path], out: Path, name: str) -> dict[str, Any]:
    """One table of the runs of several learning tables (studies run side by side, one per seed)."""
    runs: list[dict[str, Any]] = []
    where: dict[tuple[str, int], Path] = {}
    for path in paths:
        for r in _load_runs(path):
            key = (r["variant"], r["seed"])
            if key in where:
                raise ValueError(f"{path}: {key[0]} seed {key[1]} is in {where[key]} too")
            where[key] = path
            runs.append(r)
    if not runs:
        raise ValueError("merge: no runs in " + ", ".join(map(str, paths)))
    steps = {r["steps"] for r in runs}
    if len(steps) != 1:
        raise ValueError(f"merge: the runs have different budgets ({sorted(steps)} env steps)")
    runs.sort(key=lambda r: (r["seed"], VARIANTS.index(r["variant"])))
    summary = _learning_summary(runs, steps.pop(), None)
    write_result(out, name, summary, summary["table"])
    plot_learning(summary, out / f"{name}.png")
    return summary


def _learning_summary(runs: list[dict[str, Any]], steps: int, wall: Optional[float]) -> dict[str, Any]:
    rows = []
    for r in runs:
        rows.append(f"| {r['variant']} | {r['seed']} | {r['success_heldout']:.2f} | {r['success_heldout_stoch']:.2f} "
                    f"| {r['success_train']:.2f} | {r['steps']} | {r['gradient_updates']} | {r['train_seconds']:.0f} "
                    f"| {r['steps'] / r['train_seconds']:.1f} |")
    means: dict[str, dict[str, float]] = {}
    for variant in VARIANTS:
        mine = [r for r in runs if r["variant"] == variant]
        if not mine:
            continue
        means[variant] = {k: statistics.fmean(r[k] for r in mine) for k in
                          ("success_heldout", "success_heldout_stoch", "success_train", "train_seconds")}
        means[variant]["n_seeds"] = len(mine)
        m = means[variant]
        rows.append(f"| **{variant}, mean of {len(mine)}** | | {m['success_heldout']:.2f} "
                    f"| {m['success_heldout_stoch']:.2f} | {m['success_train']:.2f} | | | {m['train_seconds']:.0f} | |")
    table = "\n".join(["| encoder | seed | held-out det | held-out stoch | train det | env steps | SAC updates "
                       "| train seconds | env steps/s |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |", *rows])
    summary: dict[str, Any] = {"profile": "fastdrawer_pointcloud.yml", "method": "I", "steps": steps,
                               "seeds": sorted({r["seed"] for r in runs}), "means": means, "table": table, "runs": runs}
    if wall is not None:
        summary["wall_seconds"] = wall
    if {"separate", "shared"} <= set(means):
        summary["seconds_ratio"] = means["separate"]["train_seconds"] / means["shared"]["train_seconds"]
    return summary


def plot_learning(summary: dict[str, Any], path: Path) -> Path:
    """Held-out success (deterministic, stochastic) and training seconds per encoder, one dot per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    present = [v for v in VARIANTS if any(r["variant"] == v for r in summary["runs"])]
    for i, variant in enumerate(present):
        mine = [r for r in summary["runs"] if r["variant"] == variant]
        color = f"C{VARIANTS.index(variant)}"  # a variant keeps its colour from plot to plot
        for j, key in enumerate(("success_heldout", "success_heldout_stoch")):
            x = (len(present) + 1) * j + i
            values = [r[key] for r in mine]
            axes[0].bar(x, statistics.fmean(values), color=color, alpha=0.5, label=variant if j == 0 else None)
            axes[0].scatter([x] * len(values), values, color=color, zorder=3)
        seconds = [r["train_seconds"] for r in mine]
        axes[1].bar(i, statistics.fmean(seconds), color=color, alpha=0.5)
        axes[1].scatter([i] * len(seconds), seconds, color=color, zorder=3)
    middle = (len(present) - 1) / 2
    axes[0].set_xticks([middle, middle + len(present) + 1], ["held-out, det", "held-out, stoch"])
    axes[0].set_ylabel("success")
    axes[0].set_ylim(0, 1)
    axes[0].legend()
    axes[1].set_xticks(range(len(present)), present, fontsize=8)
    axes[1].set_ylabel("training seconds")
    fig.suptitle(f"Method I, {summary['profile']}, {summary['steps']} env steps, seeds {summary['seeds']}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _write_learning(out: Path, name: str, runs: list[dict[str, Any]], steps: int, wall: float) -> None:
    summary = _learning_summary(runs, steps, wall)
    write_result(out, name, summary, summary["table"])
    plot_learning(summary, out / f"{name}.png")


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("update", "learning", "merge"))
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--profiles", nargs="+", choices=tuple(UPDATE_PROFILES), default=list(UPDATE_PROFILES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--eval-freq", type=int, default=None)
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--name", default=None)
    parser.add_argument("--inputs", nargs="+", default=[], help="merge: the learning tables (json) to join")
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS[:2]),
                        help="learning: the encoder layouts to run for each seed")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.what == "update":
        res = run(quick=args.quick, profiles=args.profiles)
        write_result(out, args.name or "shared_encoder_update", res, res["table"])
    elif args.what == "merge":
        if not args.inputs:
            parser.error("merge needs --inputs")
        res = merge([Path(p) for p in args.inputs], out, args.name or "shared_encoder_learning")
    else:
        res = learning(args.seeds, args.steps, args.eval_freq, out, args.name or "shared_encoder_learning", args.variants)
    print(res["table"])
    print(json.dumps({k: v for k, v in res.items() if k not in ("runs", "table")}, indent=1))


if __name__ == "__main__":
    main()
