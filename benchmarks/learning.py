"""Held-out and train success on GASIL-FastDrawer-v0 after a fixed budget, per method and seed.

Runs are independent processes (one torch thread each) so that seeds run side
by side on the cores. Each run records the ``disc/expert_reward`` curve too.

The profiles use ``disc_reward_form="logit"``: FastDrawer episodes end at
success, and the paper's ``-log D`` (never negative) pays the policy to put
success off; ``-logit`` does not (see :mod:`sb3_gasil.adversarial.discriminator`).

    python -m benchmarks.learning --methods I V --seeds 0 1 2 --steps 40000
    python -m benchmarks.learning --methods BC SACfD I --seeds 0 1 2      # the baselines beside Method I
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

ZOO = Path(__file__).resolve().parent.parent / "zoo_configs"
#: baseline rows, and the zoo ``algo`` each runs (the GAILSAC methods I-V are ``gailsac``)
BASELINES = {"BC": "bc", "SACfD": "sacfd"}
#: The benchmark's profiles are the zoo configs (what `sb3-gasil train` runs), by short name.
PROFILES: dict[str, Path] = {
    "state": ZOO / "fastdrawer.yml",                    # privileged state, 4-token D (make train)
    "quick": ZOO / "fastdrawer_pointcloud.yml",         # 128-point clouds, width-32 nets
    "paper_regime": ZOO / "fastdrawer_paper_regime.yml",  # hard category, the authors' cadence
}


def run_one(method: str, seed: int, steps: Optional[int] = None, profile: str = "state",
            demos_per_instance: Optional[int] = None, eval_episodes: int = 3, n_envs: Optional[int] = None,
            extra: Optional[dict[str, Any]] = None, bc_updates: Optional[int] = None,
            eval_freq: Optional[int] = None) -> dict[str, Any]:
    """One run of a profile's zoo config; ``extra`` overrides its hyperparams (as a test's smaller sizes),
    ``bc_updates`` BC's budget (``bc.n_updates``). Held-out success (deterministic, one episode per
    instance) is recorded every ``eval_freq`` env steps (default: an eighth of the budget; BC: none)."""
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    import sb3_gasil  # noqa: F401
    from sb3_gasil.experiments.callbacks import SuccessEvalCallback
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy, random_policy
    from sb3_gasil.experiments.zoo import ExperimentConfig

    th.set_num_threads(1)
    config = ExperimentConfig.from_yaml(PROFILES[profile]).with_method("I" if method in BASELINES else method)
    if method in BASELINES:  # the baselines share the env, demos, SAC settings and evaluation
        config = config.replace(algo=BASELINES[method])
    if bc_updates is not None:
        config = config.replace(bc={**config.bc, "n_updates": int(bc_updates)})
    config = config.with_hyperparams(**(extra or {}))
    if n_envs is not None:
        config = config.replace(n_envs=n_envs)
    # BC's budget is gradient updates (bc.n_updates; it never steps the env); the others' env steps.
    steps = int(config.budget if method == "BC" else (steps or config.budget))
    demos = config.record_demos(seed=1_000_000, episodes_per_instance=demos_per_instance)
    model = config.build_model(seed, demos, verbose=0)

    curve: list[tuple[int, float]] = []

    class Record(BaseCallback):
        def _on_rollout_end(self) -> None:
            value = self.model.logger.name_to_value.get("disc/expert_reward")
            if value is not None and (not curve or curve[-1][0] + 1000 <= self.num_timesteps):
                curve.append((self.num_timesteps, float(value)))

        def _on_step(self) -> bool:
            return True

    callbacks: list[BaseCallback] = [Record()]
    if method != "BC":
        ev = config.make_env("heldout")
        evaluator = SuccessEvalCallback(ev, ev.unwrapped.instance_ids("heldout"), eval_freq or max(steps // 8, 1),
                                        seed=70_000 + seed * 1000)
        callbacks.append(evaluator)
    t0 = time.time()
    model.learn(steps, callback=CallbackList(callbacks))
    seconds = time.time() - t0
    out: dict[str, Any] = {"method": method, "seed": seed, "steps": 0 if method == "BC" else steps, "profile": profile,
                           "train_seconds": seconds - (sum(evaluator.seconds) if method != "BC" else 0.0),
                           "gradient_updates": int(getattr(model, "_n_updates", 0)),
                           "expert_reward_curve": curve, "heldout_curve": evaluator.curve if method != "BC" else []}
    for split in ("train", "heldout"):
        ev = config.make_env(split)
        ids = ev.unwrapped.instance_ids(split)
        rates = evaluate_success(model_policy(model), ev, ids, eval_episodes, seed=50_000 + seed * 1000)
        out[f"success_{split}"] = float(np.mean(list(rates.values())))
        out[f"per_instance_{split}"] = rates
        stoch = evaluate_success(model_policy(model, deterministic=False), ev, ids, eval_episodes,
                                 seed=60_000 + seed * 1000)
        out[f"success_{split}_stoch"] = float(np.mean(list(stoch.values())))
        if method == "I":
            rnd = evaluate_success(random_policy(ev.action_space, seed), ev, ids, eval_episodes, seed=50_000 + seed * 1000)
            out[f"random_{split}"] = float(np.mean(list(rnd.values())))
    cb = getattr(model, "self_imitation_callback", None)
    if cb is not None:
        out["pushed_episodes"] = cb.pushed_episodes
        out["instance_shares"] = {str(k): v for k, v in model.expert_buffer.instance_shares().items()}
        out["sampling_shares"] = {str(k): v for k, v in model.expert_buffer.sampling_shares().items()}
    return out


def _job(args: tuple) -> dict[str, Any]:
    return run_one(*args[:-1], **args[-1])


def run(methods: list[str], seeds: list[int], steps: int, profile: str = "state", workers: int = 2,
        out: Optional[Path] = None, name: Optional[str] = None, **kwargs: Any) -> dict[str, Any]:
    """Every method and seed, ``workers`` at a time; with ``out``, ``<name>.json`` (default
    ``learning_<profile>``) and plots there."""
    name = name or f"learning_{profile}"
    jobs = [(m, s, steps, profile, kwargs) for m in methods for s in seeds]
    ctx = mp.get_context("spawn")
    t0 = time.time()
    with ctx.Pool(workers) as pool:
        results = pool.map(_job, jobs, chunksize=1)
    table: dict[str, Any] = {}
    for m in methods:
        rs = [r for r in results if r["method"] == m]
        table[m] = {
            "heldout_mean": float(np.mean([r["success_heldout"] for r in rs])),
            "heldout_per_seed": [r["success_heldout"] for r in rs],
            "train_mean": float(np.mean([r["success_train"] for r in rs])),
            "train_per_seed": [r["success_train"] for r in rs],
            "heldout_stoch_mean": float(np.mean([r["success_heldout_stoch"] for r in rs])),
            "heldout_stoch_per_seed": [r["success_heldout_stoch"] for r in rs],
            "train_stoch_mean": float(np.mean([r["success_train_stoch"] for r in rs])),
            "gradient_updates": [r["gradient_updates"] for r in rs],
            "train_seconds": [r["train_seconds"] for r in rs],
        }
        if m == "I":
            table["random"] = {
                "heldout_mean": float(np.mean([r["random_heldout"] for r in rs])),
                "train_mean": float(np.mean([r["random_train"] for r in rs])),
            }
    summary = {"profile": profile, "steps": steps, "seeds": seeds, "wall_seconds": time.time() - t0, "table": table,
               "runs": results}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.json").write_text(json.dumps(summary, indent=1))
        from sb3_gasil.experiments.plotting import plot_bars, plot_curves

        plot_bars({m: table[m]["heldout_per_seed"] for m in methods}, out / f"{name}_heldout.png",
                  "held-out success", f"FastDrawer, {steps} steps, {len(seeds)} seeds")
        plot_curves({f"{r['method']} s{r['seed']}": r["expert_reward_curve"] for r in results},
                    out / f"{name}_expert_reward.png", "-log D on policy data", "expert reward")
        from benchmarks.studies.plot_paper_regime import plot_heldout_curves

        plot_heldout_curves([{"reward_form": profile, "heldout_det_curve": r["heldout_curve"] or [(0, 0.0)],
                              "heldout_det": r["success_heldout"], **r} for r in results],
                            out / f"{name}_heldout_curves.png",
                            title="FastDrawer, {form} profile: held-out success during training")
    return summary


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--methods", nargs="+", default=["I"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (default: the config's)")
    parser.add_argument("--profile", default="state", choices=sorted(PROFILES))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--name", default=None, help="file stem of the outputs (default: learning_<profile>)")
    parser.add_argument("--eval-freq", type=int, default=None,
                        help="env steps between held-out evaluations (default: an eighth of the budget)")
    args = parser.parse_args()
    summary = run(args.methods, args.seeds, args.steps, args.profile, args.workers, Path(args.out), name=args.name,
                  eval_freq=args.eval_freq)
    print(json.dumps(summary["table"], indent=1))
    print(f"wall {summary['wall_seconds']:.0f} s")


if __name__ == "__main__":
    main()
