"""``compile=True`` against eager GAILSAC, side by side in one process: update speed and compile time.

For the state and the point-cloud profiles (``zoo_configs/fastdrawer.yml``, ``fastdrawer_pointcloud.yml``,
Method I, their batch sizes): two models with the same seed and replay contents, one eager, one with
``compile=True``. The compiled one's first updates (rollout, SAC and D, which compile the graphs) are
timed as its compile cost; then SAC steps (on batches relabelled by D) and D updates of the two are
timed in turn over a few rounds, the fastest round of each kept. The end is a short ``learn`` of each
(rollouts and updates at the profile's cadence), also in turn: env steps/s.

    python -m benchmarks.compile_speed [--quick] [--out bench_results]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Optional, Sequence

from benchmarks.summary import write_result

ZOO = Path(__file__).resolve().parent.parent / "zoo_configs"
PROFILES = {"state": ZOO / "fastdrawer.yml", "pointcloud": ZOO / "fastdrawer_pointcloud.yml"}


def _models(profile: str, seed: int = 0) -> tuple[Any, Any, int]:
    from sb3_gasil.experiments.zoo import ExperimentConfig

    config = ExperimentConfig.from_yaml(PROFILES[profile]).with_method("I")
    config = config.with_hyperparams(learning_starts=1000, buffer_size=20_000, prefill_replay_with_demos=False)
    demos = config.record_demos(seed=seed, episodes_per_instance=1)
    models = [config.replace(hyperparams={**config.hyperparams, "compile": flag}).build_model(seed, demos, verbose=0)
              for flag in (False, True)]
    for model in models:
        model.learn(1000)  # random actions: both replay buffers hold the same 1000 transitions
        model.adversary.generated_buffer.clear = lambda: None  # B_G kept between the timed D phases
    return models[0], models[1], int(config.hyperparams["batch_size"])


def measure(profile: str, steps: int, rounds: int, learn_steps: int) -> dict[str, Any]:
    import torch as th
    from stable_baselines3 import SAC

    th.set_num_threads(1)
    eager, compiled, batch = _models(profile)

    def sac_steps(model: Any, n: int) -> None:
        SAC.train(model, n, batch)

    def disc_updates(model: Any, n: int) -> None:
        model.adversary.n_updates = n
        model.adversary.train(model.num_timesteps)

    warm_seconds = {}
    for name, model in (("compiled", compiled), ("eager", eager)):
        t0 = time.perf_counter()  # the compiled model's first calls compile (forward and backward, train and inference)
        sac_steps(model, 3)
        disc_updates(model, 3)
        model.learn(64, reset_num_timesteps=False)
        warm_seconds[name] = time.perf_counter() - t0
    best: dict[str, dict[str, float]] = {"eager": {}, "compiled": {}}
    for _ in range(rounds):
        for part, fn, n in (("sac", sac_steps, steps), ("disc", disc_updates, steps)):
            for name, model in (("eager", eager), ("compiled", compiled)):
                t0 = time.perf_counter()
                fn(model, n)
                rate = n / (time.perf_counter() - t0)
                best[name][part] = max(best[name].get(part, 0.0), rate)
    for name, model in (("eager", eager), ("compiled", compiled)):
        t0 = time.perf_counter()
        model.learn(learn_steps, reset_num_timesteps=False)
        best[name]["learn_env_steps"] = learn_steps / (time.perf_counter() - t0)
    return {"profile": profile, "batch_size": batch, "steps_per_round": steps, "rounds": rounds,
            "warm_up_seconds": warm_seconds, "compile_seconds": warm_seconds["compiled"] - warm_seconds["eager"],
            "sac_updates_per_s": {k: v["sac"] for k, v in best.items()},
            "disc_updates_per_s": {k: v["disc"] for k, v in best.items()},
            "learn_env_steps_per_s": {k: v["learn_env_steps"] for k, v in best.items()},
            "compiled_over_eager_sac": best["compiled"]["sac"] / best["eager"]["sac"],
            "compiled_over_eager_disc": best["compiled"]["disc"] / best["eager"]["disc"],
            "compiled_over_eager_learn": best["compiled"]["learn_env_steps"] / best["eager"]["learn_env_steps"]}


def run(quick: bool = False, profiles: Sequence[str] = tuple(PROFILES)) -> dict[str, Any]:
    import torch as th

    steps, rounds, learn_steps = (2, 1, 64) if quick else (20, 3, 800)
    return {"torch": th.__version__, "quick": quick,
            "profiles": {p: measure(p, steps if p == "state" else max(steps // 2, 2), rounds, learn_steps)
                         for p in profiles}}


def markdown(result: dict[str, Any]) -> str:
    lines = [f"# compile=True against eager (torch {result['torch']}{', quick' if result['quick'] else ''})", "",
             "| profile | compile seconds | SAC updates/s eager / compiled | D updates/s eager / compiled | "
             "env steps/s in learn, eager / compiled |", "| --- | --- | --- | --- | --- |"]
    for p, r in result["profiles"].items():
        cells = []
        for key, ratio in (("sac_updates_per_s", "sac"), ("disc_updates_per_s", "disc"), ("learn_env_steps_per_s", "learn")):
            v = r[key]
            cells.append(f"{v['eager']:.1f} / {v['compiled']:.1f} ({r[f'compiled_over_eager_{ratio}']:.2f}x)")
        lines.append(f"| {p} (batch {r['batch_size']}) | {r['compile_seconds']:.0f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--profiles", nargs="+", choices=tuple(PROFILES), default=list(PROFILES))
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args(argv)
    result = run(args.quick, args.profiles)
    write_result(Path(args.out), "compile_speed", result, markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
