"""What training costs beside the env: GAILSAC's env steps/s as a share of random actions' on the same envs.

For each SAPIEN task, on ``zoo_configs/opencabinetdrawer.yml``'s settings (mesh source, 256 points,
width-32 nets on the CPU, 8 envs in one process, the authors' cadence: 4 SAC updates per 64 env
steps, a D phase per >= 8 episodes) with the task's id swapped in, one process times, by turns,
in ``--rounds`` rounds (default 4):

1. random actions through a vector env built as the model's (the same config, 8 envs in one
   process, resets included);
2. ``GAILSAC.learn`` for ``steps / rounds`` more env steps (after an untimed warm-up), split into
   parts as :mod:`benchmarks.profile_breakdown` splits them;

and random actions once more at the end, ``2 * steps`` random env steps in all. A drift in the
machine's speed (it moves by up to 2x here within a session) so lands on both sides of each round.

The share is GAILSAC's env steps/s over the random actions' (each pooled over its rounds): 1.0 means
training costs nothing beside the env; the goal is >= 0.5. Each round's own share (its training over
the mean of the random actions before and after it) is reported too, as the spread.
With ``--encoders separate shared`` step (2) is done once per encoder layout of the policy
(separate extractors and ``shared_critic_encoder=True``; ``shared-next-target`` adds
``next_action_from_target_encoder=True``, ``shared-online-next`` ``target_q_on_online_encoder=True``), by turns
within each round, the order flipped every round.
The point-cloud wrapper's own time (``PointCloudObservationWrapper.observation``) is clocked in the random-action runs too and
reported per env step and as a share of the random-action time.
``--threads 1 2`` times each task with each torch thread count (the env steps in this one
process either way; SB3's vector env runs the 8 scenes in turn).
``--heaps default kept`` makes the whole measurement once per ``malloc`` setting, each in a fresh
process of its own (``spawn``): glibc's defaults, then the heap kept (:func:`sb3_gasil.keep_heap`, what
``sb3-gasil`` and the study's runs use), so that a setting made in one never reaches the other.

    python -m benchmarks.training_share [--quick] [--tasks GASIL-OpenCabinetDrawer-v0 ...] [--steps 2048] [--threads 1]
        [--encoders separate shared] [--heaps default kept] [--rounds 4] [--demo-cache DIR]

Writes ``training_share.{json,md}`` and ``training_share.png`` (the parts of each task's run) to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.profile_breakdown import CADENCES, PARTS, Clock, LearnTimer, build
from benchmarks.profile_breakdown import plot as plot_parts
from benchmarks.shared_encoder import VARIANTS
from benchmarks.summary import write_result

CONFIG = Path(__file__).resolve().parent.parent / "zoo_configs" / "opencabinetdrawer.yml"
GOAL = 0.5
#: the policy's encoder layouts: ``PointCloudPolicy``'s ``shared_critic_encoder`` off and on, and on with
#: ``next_action_from_target_encoder`` (s' encoded once, by the target's encoder) or with
#: ``target_q_on_online_encoder`` (s' encoded once, by the online encoder)
ENCODERS = VARIANTS
#: the malloc settings timed: glibc's own, and :func:`sb3_gasil.keep_heap`'s
HEAPS = ("default", "kept")
#: rounds of random actions and training by turns (``--quick``: 2)
ROUNDS = 4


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


def _chunk(total: int, parts: int, multiple: int) -> int:
    """``total / parts`` rounded to a multiple of ``multiple`` (at least one)."""
    return max(1, round(total / parts / multiple)) * multiple


def measure(task: str, steps: int, method: str = "V", learning_starts: int = 1000,
            demos_per_instance: int = 1, threads: int = 1, encoders: Sequence[str] = ("separate",),
            reverse: bool = False, rounds: int = ROUNDS, demo_cache: Optional[str] = None) -> list[dict[str, Any]]:
    """One task, in ``rounds`` rounds: random actions, then GAILSAC with each encoder layout in turn (the
    order flips every round; ``reverse`` flips the first), and random actions once more at the end; one
    result per encoder layout. ``demo_cache``: a :class:`~sb3_gasil.data.cache.DemoCache` directory the demos
    are read from when recorded there before (by another heap's process, say) and stored in otherwise."""
    import torch as th

    from sb3_gasil.experiments.zoo import ExperimentConfig
    from sb3_gasil.policies.sac import with_encoder_layout

    if rounds < 1:
        raise ValueError(f"training_share: rounds must be >= 1, got {rounds}")
    official = CADENCES["official"]
    rollout = official["n_envs"] * official["hyper"]["train_freq"]  # env steps between two SAC phases
    if steps % rounds or (steps // rounds) % rollout:
        raise ValueError(f"training_share: {steps} env steps do not split into {rounds} rounds of whole "
                         f"rollouts ({rollout} env steps each); pick --steps as a multiple of {rollout * rounds}")
    config = ExperimentConfig.from_yaml(CONFIG).replace(env_id=task)
    models, setup = {}, {}
    # the layouts' demos are the same
    demos = config.record_demos(seed=0, episodes_per_instance=demos_per_instance, cache=demo_cache)
    for encoder in encoders:
        policy_kwargs = with_encoder_layout(config.hyperparams.get("policy_kwargs", {}), encoder)
        t0 = time.perf_counter()
        models[encoder] = build(config.with_hyperparams(policy_kwargs=policy_kwargs), steps, method, "official",
                                learning_starts=learning_starts, demos=demos)
        setup[encoder] = time.perf_counter() - t0
    th.set_num_threads(threads)  # build() set one
    venv = config.make_train_venv(seed=1)  # its own envs: the model's episodes stay whole
    venv.reset()
    clock = Clock()
    n_wrappers = wrap_pointcloud_wrappers(venv, clock)
    random_chunk = _chunk(2 * steps, rounds + 1, venv.num_envs)  # as many random env steps as before, in all
    timers = {e: LearnTimer(models[e]) for e in encoders}
    random_rates, random_seconds = [], 0.0
    order = list(encoders)[::-1] if reverse else list(encoders)
    for k in range(rounds + 1):
        t0 = time.perf_counter()
        random_rates.append(random_rate(venv, random_chunk, seed=k))
        random_seconds += time.perf_counter() - t0
        if k < rounds:
            for e in order:
                timers[e].learn(steps // rounds)
            order.reverse()
    wrapper_seconds = clock.seconds.get("point-cloud wrapper", 0.0)
    venv.close()
    random_steps = (rounds + 1) * random_chunk
    pooled = random_steps / random_seconds
    wrapper = {"wrappers": n_wrappers, "ms_per_env_step": 1e3 * wrapper_seconds / random_steps,
               "share_of_random_actions": wrapper_seconds / random_seconds}
    results = []
    for e in encoders:
        trained = timers[e].result()
        per_round = [(steps // rounds) / sec / ((random_rates[k] + random_rates[k + 1]) / 2)
                     for k, sec in enumerate(timers[e].part_seconds)]
        results.append({"task": task, "method": method, "encoder": e, "torch_threads": threads,
                        "robot": config.env_kwargs.get("robot"), "n_points": config.env_kwargs.get("n_points"),
                        "source": config.env_kwargs.get("source"), "rounds": rounds,
                        "random_steps_per_s": random_rates, "random_pooled_steps_per_s": pooled,
                        "gailsac_steps_per_s": trained["env_steps_per_s"], "share": trained["env_steps_per_s"] / pooled,
                        "share_per_round": per_round, "seconds_per_round": list(timers[e].part_seconds),
                        "setup_seconds": setup[e], "profile": trained,
                        "wrapper_in_random_actions": wrapper})
    return results


def table(results: list[dict[str, Any]]) -> str:
    lines = ["| task | heap | encoder | torch threads | random actions, env steps/s (rounds' range) | GAILSAC env steps/s "
             "| share (goal >= 0.5; rounds' range) "
             "| env step + wrapper | SAC update | policy inference | relabelling | D update | SAC / D updates "
             "| wrapper, ms / env step (share of random actions) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        sh = r["profile"]["share"]
        pct = {k: f"{100 * sh[k]:.0f}%" for k in PARTS}
        env = f"{100 * (sh['env step'] + sh['point-cloud wrapper']):.0f}%"
        wr = r.get("wrapper_in_random_actions")
        wrapper = f"{wr['ms_per_env_step']:.2f} ({100 * wr['share_of_random_actions']:.0f}%)" if wr else "-"
        rates, rounds = r["random_steps_per_s"], r["share_per_round"]
        lines.append(f"| {r['task']} | {r.get('heap', 'default')} | {r.get('encoder', 'separate')} | {r['torch_threads']} "
                     f"| {r['random_pooled_steps_per_s']:.0f} ({min(rates):.0f}-{max(rates):.0f}) "
                     f"| {r['gailsac_steps_per_s']:.0f} | {r['share']:.2f} ({min(rounds):.2f}-{max(rounds):.2f}) | {env} | {pct['SAC update']} "
                     f"| {pct['policy inference']} | {pct['reward relabelling']} | {pct['D update']} "
                     f"| {r['profile']['sac_updates']} / {r['profile']['disc_updates']} | {wrapper} |")
    return "\n".join(lines)


def measure_all(tasks: Sequence[str], steps: int, learning_starts: int, threads: Sequence[int],
                encoders: Sequence[str], heap: str, rounds: int = ROUNDS,
                demo_cache: Optional[str] = None) -> list[dict[str, Any]]:
    """Every task at every thread count, in this process, with its heap set to ``heap`` first."""
    from sb3_gasil.common import heap as heap_settings

    kept = heap_settings.apply(heap)
    return [dict(r, heap="kept" if kept else "default") for i, t in enumerate(tasks) for n in threads
            for r in measure(t, steps, learning_starts=learning_starts, threads=n, encoders=encoders, reverse=i % 2 == 1,
                             rounds=rounds, demo_cache=demo_cache)]


def run(quick: bool = False, tasks: Optional[Sequence[str]] = None, steps: Optional[int] = None,
        out: Optional[Path] = None, threads: Sequence[int] = (1,),
        encoders: Sequence[str] = ("separate", "shared"), heaps: Sequence[str] = HEAPS,
        rounds: Optional[int] = None, demo_cache: Optional[str] = None) -> dict[str, Any]:
    """Each of ``heaps`` in a fresh process of its own, one after the other (see the module's docstring).
    The demos are recorded once, in the first process, and read by the others from ``demo_cache`` (see
    :func:`measure`; by default a temporary directory, removed after)."""
    import multiprocessing as mp
    import tempfile

    if demo_cache is None:
        with tempfile.TemporaryDirectory(prefix="training_share_demos_") as tmp:
            return run(quick, tasks, steps, out, threads, encoders, heaps, rounds, demo_cache=tmp)

    from sb3_gasil.envs.maniskill import TASK_IDS

    tasks = list(tasks or (TASK_IDS[:1] if quick else TASK_IDS))
    steps = int(steps or (256 if quick else 2048))
    rounds = int(rounds or (2 if quick else ROUNDS))
    results = []
    for heap in heaps:
        with mp.get_context("spawn").Pool(1) as pool:
            results += pool.apply(measure_all, (tasks, steps, 64 if quick else 1000, tuple(threads), tuple(encoders), heap,
                                                 rounds, None if demo_cache is None else str(demo_cache)))
    res = {"config": CONFIG.name, "steps": steps, "rounds": rounds, "goal": GOAL, "heaps": list(heaps), "runs": results,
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
    parser.add_argument("--rounds", type=int, default=None,
                        help=f"rounds of random actions and training by turns (default {ROUNDS}; --quick: 2)")
    parser.add_argument("--demo-cache", default=None, metavar="DIR",
                        help="record the demos once and read them in every heap's process (a DemoCache directory)")
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args(argv)
    res = run(args.quick, args.tasks, args.steps, Path(args.out), args.threads, args.encoders, args.heaps, args.rounds,
              args.demo_cache)
    print(res["table"])


if __name__ == "__main__":
    main()
