"""What training costs beside the env: GAILSAC's env steps/s as a share of random actions' on the same envs.

For each SAPIEN task, on ``zoo_configs/opencabinetdrawer.yml``'s settings (mesh source, 256 points,
width-32 nets on the CPU, 8 envs in one process, the authors' cadence: 4 SAC updates per 64 env
steps, a D phase per >= 8 episodes) with the task's id swapped in, one process times, in turn:

1. random actions through a vector env built as the model's (the same config, 8 envs in one
   process, resets included) for ``steps`` env steps;
2. ``GAILSAC.learn`` for ``steps`` env steps after the warm-up, split into parts as
   :mod:`benchmarks.profile_breakdown` splits them;
3. random actions again (the two random rates are averaged, so a drift in the machine's speed
   lands on both sides).

The share is (2) / mean(1, 3): 1.0 means training costs nothing beside the env; the goal is >= 0.5.
``--threads 1 2`` times each task with each torch thread count (the env steps in this one
process either way; SB3's vector env runs the 8 scenes in turn).

    python -m benchmarks.training_share [--quick] [--tasks GASIL-OpenCabinetDrawer-v0 ...] [--steps 2048] [--threads 1]

Writes ``training_share.{json,md}`` and ``training_share.png`` (the parts of each task's run) to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.profile_breakdown import PARTS, build, timed_learn
from benchmarks.profile_breakdown import plot as plot_parts
from benchmarks.summary import write_result

CONFIG = Path(__file__).resolve().parent.parent / "zoo_configs" / "opencabinetdrawer.yml"
GOAL = 0.5


def random_rate(venv: Any, steps: int, seed: int = 0) -> float:
    """Env steps/s of uniform random actions through ``venv`` (it resets finished envs itself)."""
    rng = np.random.default_rng(seed)
    n = venv.num_envs
    shape = (n, *venv.action_space.shape)
    low, high = venv.action_space.low, venv.action_space.high
    t0 = time.perf_counter()
    for _ in range(max(1, steps // n)):
        venv.step(rng.uniform(low, high, shape).astype(np.float32))
    return n * max(1, steps // n) / (time.perf_counter() - t0)


def measure(task: str, steps: int, method: str = "V", learning_starts: int = 1000,
            demos_per_instance: int = 1, threads: int = 1) -> dict[str, Any]:
    import torch as th

    from sb3_gasil.zoo import ExperimentConfig

    config = ExperimentConfig.from_yaml(CONFIG).replace(env_id=task)
    t0 = time.perf_counter()
    model = build(config, steps, method, "official", learning_starts=learning_starts,
                  demos_per_instance=demos_per_instance)
    setup = time.perf_counter() - t0
    th.set_num_threads(threads)  # build() set one
    venv = config.make_train_venv(seed=1)  # its own envs: the model's episodes stay whole
    venv.reset()
    before = random_rate(venv, steps)
    trained = timed_learn(model, steps)
    after = random_rate(venv, steps, seed=1)
    venv.close()
    rand = (before + after) / 2
    return {"task": task, "method": method, "torch_threads": threads, "robot": config.env_kwargs.get("robot"),
            "n_points": config.env_kwargs.get("n_points"), "source": config.env_kwargs.get("source"),
            "random_steps_per_s": [before, after], "gailsac_steps_per_s": trained["env_steps_per_s"],
            "share": trained["env_steps_per_s"] / rand, "setup_seconds": setup, "profile": trained}


def table(results: list[dict[str, Any]]) -> str:
    lines = ["| task | torch threads | random actions, env steps/s (before / after) | GAILSAC env steps/s | share (goal >= 0.5) "
             "| env step + wrapper | SAC update | policy inference | relabelling | D update | SAC / D updates |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        sh = r["profile"]["share"]
        pct = {k: f"{100 * sh[k]:.0f}%" for k in PARTS}
        env = f"{100 * (sh['env step'] + sh['point-cloud wrapper']):.0f}%"
        lines.append(f"| {r['task']} | {r['torch_threads']} | {r['random_steps_per_s'][0]:.0f} / {r['random_steps_per_s'][1]:.0f} "
                     f"| {r['gailsac_steps_per_s']:.0f} | {r['share']:.2f} | {env} | {pct['SAC update']} "
                     f"| {pct['policy inference']} | {pct['reward relabelling']} | {pct['D update']} "
                     f"| {r['profile']['sac_updates']} / {r['profile']['disc_updates']} |")
    return "\n".join(lines)


def run(quick: bool = False, tasks: Optional[Sequence[str]] = None, steps: Optional[int] = None,
        out: Optional[Path] = None, threads: Sequence[int] = (1,)) -> dict[str, Any]:
    from sb3_gasil.envs.maniskill import TASK_IDS

    tasks = list(tasks or (TASK_IDS[:1] if quick else TASK_IDS))
    steps = int(steps or (256 if quick else 2048))
    results = [measure(t, steps, learning_starts=256 if quick else 1000, threads=n) for t in tasks for n in threads]
    res = {"config": CONFIG.name, "steps": steps, "goal": GOAL, "runs": results, "table": table(results)}
    if out is not None:
        write(res, out)
    return res


def write(res: dict[str, Any], out: Path) -> None:
    """``training_share.{json,md,png}`` in ``out`` (the png: each run's parts as stacked bars)."""
    write_result(out, "training_share", res, res["table"])
    parts = [dict(r["profile"], profile=r["task"].replace("GASIL-", "").replace("-v0", ""),
                  cadence=f"{r['torch_threads']} thread(s)", method=r["method"]) for r in res["runs"]]
    plot_parts(parts, out / "training_share.png")


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--tasks", nargs="+", default=None)
    parser.add_argument("--steps", type=int, default=None, help="env steps timed per side (default 2048)")
    parser.add_argument("--threads", nargs="+", type=int, default=[1], help="torch thread counts to time")
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args(argv)
    res = run(args.quick, args.tasks, args.steps, Path(args.out), args.threads)
    print(res["table"])


if __name__ == "__main__":
    main()
