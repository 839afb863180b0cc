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
With ``--encoders separate shared`` step (2) is done once per encoder layout of the policy
(separate extractors and ``shared_critic_encoder=True``; ``shared-next-target`` adds
``next_action_from_target_encoder=True``), by turns, between
the same two random-action measurements. The point-cloud wrapper's own time
(``PointCloudObservationWrapper.observation``) is clocked in the random-action runs too and
reported per env step and as a share of the random-action time.
``--threads 1 2`` times each task with each torch thread count (the env steps in this one
process either way; SB3's vector env runs the 8 scenes in turn).
``--heaps default kept`` makes the whole measurement once per ``malloc`` setting, each in a fresh
process of its own (``spawn``): glibc's defaults, then the heap kept (:func:`sb3_gasil.keep_heap`, what
``sb3-gasil`` and the study's runs use), so that a setting made in one never reaches the other.

    python -m benchmarks.training_share [--quick] [--tasks GASIL-OpenCabinetDrawer-v0 ...] [--steps 2048] [--threads 1]
        [--encoders separate shared] [--heaps default kept]

Writes ``training_share.{json,md}`` and ``training_share.png`` (the parts of each task's run) to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.profile_breakdown import PARTS, Clock, build, timed_learn
from benchmarks.profile_breakdown import plot as plot_parts
from benchmarks.summary import write_result

CONFIG = Path(__file__).resolve().parent.parent / "zoo_configs" / "opencabinetdrawer.yml"
GOAL = 0.5
#: the policy's encoder layouts: ``PointCloudPolicy``'s ``shared_critic_encoder`` off and on, and on with
#: ``next_action_from_target_encoder`` (s' encoded once, by the target's encoder)
ENCODERS = {"separate": dict(shared_critic_encoder=False),
            "shared": dict(shared_critic_encoder=True),
            "shared-next-target": dict(shared_critic_encoder=True, next_action_from_target_encoder=True)}
#: the malloc settings timed: glibc's own, and :func:`sb3_gasil.keep_heap`'s
HEAPS = ("default", "kept")


def wrap_pointcloud_wrappers(venv: Any, clock: Clock) -> int:
    """Clock every ``PointCloudObservationWrapper.observation`` in ``venv``'s envs; how many were found."""
    found = 0
    for env in getattr(venv, "envs", []):
        cur = env
        while cur is not None:
            if type(cur).__name__ == "PointCloudObservationWrapper":
                clock.wrap(cur, "observation", "point-cloud wrapper")
                found += 1
            cur = getattr(cur, "env", None)
    return found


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
            demos_per_instance: int = 1, threads: int = 1, encoders: Sequence[str] = ("separate",),
            reverse: bool = False) -> list[dict[str, Any]]:
    """One task: random actions, GAILSAC with each encoder layout in turn (``reverse``: the other order),
    random actions again; one result per encoder layout."""
    import torch as th

    from sb3_gasil.zoo import ExperimentConfig

    config = ExperimentConfig.from_yaml(CONFIG).replace(env_id=task)
    models, setup = {}, {}
    for encoder in encoders:
        policy_kwargs = {**config.hyperparams.get("policy_kwargs", {}), **ENCODERS[encoder]}
        t0 = time.perf_counter()
        models[encoder] = build(config.with_hyperparams(policy_kwargs=policy_kwargs), steps, method, "official",
                                learning_starts=learning_starts, demos_per_instance=demos_per_instance)
        setup[encoder] = time.perf_counter() - t0
    th.set_num_threads(threads)  # build() set one
    venv = config.make_train_venv(seed=1)  # its own envs: the model's episodes stay whole
    venv.reset()
    clock = Clock()
    n_wrappers = wrap_pointcloud_wrappers(venv, clock)
    t0 = time.perf_counter()
    before = random_rate(venv, steps)
    random_seconds = time.perf_counter() - t0
    trained = {e: timed_learn(models[e], steps) for e in (list(encoders)[::-1] if reverse else encoders)}
    t0 = time.perf_counter()
    after = random_rate(venv, steps, seed=1)
    random_seconds += time.perf_counter() - t0
    wrapper_seconds = clock.seconds.get("point-cloud wrapper", 0.0)
    venv.close()
    rand = (before + after) / 2
    random_steps = 2 * venv.num_envs * max(1, steps // venv.num_envs)
    wrapper = {"wrappers": n_wrappers, "ms_per_env_step": 1e3 * wrapper_seconds / random_steps,
               "share_of_random_actions": wrapper_seconds / random_seconds}
    return [{"task": task, "method": method, "encoder": e, "torch_threads": threads, "robot": config.env_kwargs.get("robot"),
             "n_points": config.env_kwargs.get("n_points"), "source": config.env_kwargs.get("source"),
             "random_steps_per_s": [before, after], "gailsac_steps_per_s": trained[e]["env_steps_per_s"],
             "share": trained[e]["env_steps_per_s"] / rand, "setup_seconds": setup[e], "profile": trained[e],
             "wrapper_in_random_actions": wrapper} for e in encoders]


def table(results: list[dict[str, Any]]) -> str:
    lines = ["| task | heap | encoder | torch threads | random actions, env steps/s (before / after) | GAILSAC env steps/s | share (goal >= 0.5) "
             "| env step + wrapper | SAC update | policy inference | relabelling | D update | SAC / D updates "
             "| wrapper, ms / env step (share of random actions) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        sh = r["profile"]["share"]
        pct = {k: f"{100 * sh[k]:.0f}%" for k in PARTS}
        env = f"{100 * (sh['env step'] + sh['point-cloud wrapper']):.0f}%"
        wr = r.get("wrapper_in_random_actions")
        wrapper = f"{wr['ms_per_env_step']:.2f} ({100 * wr['share_of_random_actions']:.0f}%)" if wr else "-"
        lines.append(f"| {r['task']} | {r.get('heap', 'default')} | {r.get('encoder', 'separate')} | {r['torch_threads']} | {r['random_steps_per_s'][0]:.0f} / {r['random_steps_per_s'][1]:.0f} "
                     f"| {r['gailsac_steps_per_s']:.0f} | {r['share']:.2f} | {env} | {pct['SAC update']} "
                     f"| {pct['policy inference']} | {pct['reward relabelling']} | {pct['D update']} "
                     f"| {r['profile']['sac_updates']} / {r['profile']['disc_updates']} | {wrapper} |")
    return "\n".join(lines)


def measure_all(tasks: Sequence[str], steps: int, learning_starts: int, threads: Sequence[int],
                encoders: Sequence[str], heap: str) -> list[dict[str, Any]]:
    """Every task at every thread count, in this process, with its heap set to ``heap`` first."""
    from sb3_gasil import heap as heap_settings

    kept = heap_settings.apply(heap)
    return [dict(r, heap="kept" if kept else "default") for i, t in enumerate(tasks) for n in threads
            for r in measure(t, steps, learning_starts=learning_starts, threads=n, encoders=encoders, reverse=i % 2 == 1)]


def run(quick: bool = False, tasks: Optional[Sequence[str]] = None, steps: Optional[int] = None,
        out: Optional[Path] = None, threads: Sequence[int] = (1,),
        encoders: Sequence[str] = ("separate", "shared"), heaps: Sequence[str] = HEAPS) -> dict[str, Any]:
    """Each of ``heaps`` in a fresh process of its own, one after the other (see the module's docstring)."""
    import multiprocessing as mp

    from sb3_gasil.envs.maniskill import TASK_IDS

    tasks = list(tasks or (TASK_IDS[:1] if quick else TASK_IDS))
    steps = int(steps or (256 if quick else 2048))
    results = []
    for heap in heaps:
        with mp.get_context("spawn").Pool(1) as pool:
            results += pool.apply(measure_all, (tasks, steps, 256 if quick else 1000, tuple(threads), tuple(encoders), heap))
    res = {"config": CONFIG.name, "steps": steps, "goal": GOAL, "heaps": list(heaps), "runs": results,
           "table": table(results)}
    if out is not None:
        write(res, out)
    return res


def write(res: dict[str, Any], out: Path) -> None:
    """``training_share.{json,md,png}`` in ``out`` (the png: each run's parts as stacked bars)."""
    write_result(out, "training_share", res, res["table"])
    parts = [dict(r["profile"], profile=r["task"].replace("GASIL-", "").replace("-v0", ""),
                  cadence=f"{r['torch_threads']} thread(s), {r.get('encoder', 'separate')}, {r.get('heap', 'default')} heap",
                  method=r["method"])
             for r in res["runs"]]
    plot_parts(parts, out / "training_share.png")


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--tasks", nargs="+", default=None)
    parser.add_argument("--steps", type=int, default=None, help="env steps timed per side (default 2048)")
    parser.add_argument("--threads", nargs="+", type=int, default=[1], help="torch thread counts to time")
    parser.add_argument("--encoders", nargs="+", choices=tuple(ENCODERS), default=["separate", "shared"],
                        help="the policy's encoder layouts to time, by turns")
    parser.add_argument("--heaps", nargs="+", choices=HEAPS, default=list(HEAPS),
                        help="the malloc settings to time, each in a process of its own")
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args(argv)
    res = run(args.quick, args.tasks, args.steps, Path(args.out), args.threads, args.encoders, args.heaps)
    print(res["table"])


if __name__ == "__main__":
    main()
