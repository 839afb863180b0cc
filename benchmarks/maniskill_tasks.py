"""The SAPIEN tasks: env steps per second per point-cloud source, and scripted-expert success.

    python -m benchmarks.maniskill_tasks [--quick] [--tasks GASIL-OpenCabinetDrawer-v0 ...]

Steps/s: random actions in one process, 1200 points, resets (a scene rebuild
with a new instance) included whenever an episode ends, against the same task
with no observation at all (``obs_mode="none"``, no wrapper). Expert success:
one episode per instance of each split (seed = instance id), with the mesh
source (the expert reads privileged state, the observation does not matter),
next to a seeded uniform-random policy on the same episodes. On the fixed Panda(s)
(``robot="panda_fixed"``, pinned: the task table of docs/results/sapien.md is theirs); ``benchmarks.studies.mobile_tasks``
sets the mobile robots, the tasks' default, beside them.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import sb3_gasil  # noqa: F401
from benchmarks.summary import write_result
from sb3_gasil.common.rollout import expert_actor, run_episode
from sb3_gasil.envs.maniskill import TASK_IDS, make_env

FIXED = {"robot": "panda_fixed"}
#: the point draw the committed rates and successes were measured with (``sampling=`` of ``make_env``)
SAMPLING = "area"


def steps_per_second(task: str, source: str | None, steps: int, seed: int = 0, n_points: int = 1200,
                     **env_kwargs) -> float:
    """Random-action steps/s; ``source=None`` is the bare task with ``obs_mode="none"``; ``env_kwargs`` go to the task."""
    if source is None:
        env = gym.make(task, obs_mode="none", num_envs=1, **env_kwargs)
        space = env.unwrapped.single_action_space
        space = gym.spaces.utils.flatten_space(space) if isinstance(space, gym.spaces.Dict) else space

        def act(a: np.ndarray):
            if isinstance(env.unwrapped.single_action_space, gym.spaces.Dict):
                keys = list(env.unwrapped.single_action_space.spaces)
                half = len(a) // len(keys)
                return {k: a[None, i * half:(i + 1) * half] for i, k in enumerate(keys)}
            return a[None]
    else:
        env = make_env(task, source=source, n_points=n_points, **{"sampling": SAMPLING, **env_kwargs})
        space = env.action_space

        def act(a: np.ndarray):
            return a
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for k in range(steps):
        a = rng.uniform(-1, 1, space.shape).astype(np.float32)
        _, _, terminated, truncated, _ = env.step(act(a))
        if bool(terminated.any() if hasattr(terminated, "any") else terminated) or bool(truncated.any() if hasattr(truncated, "any") else truncated):
            env.reset(seed=seed + k + 1)
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def expert_success(task: str, split: str, limit: int | None = None, random: bool = False, repeats: int = 1,
                   **env_kwargs) -> dict:
    """``repeats`` episodes per instance of ``split`` (seeds: the instance id, then ``+ 1000 * k``) with the
    scripted expert (or, ``random=True``, uniform random actions); ``env_kwargs`` go to the task."""
    env = make_env(task, source="mesh", n_points=64, split=split, **{"sampling": SAMPLING, **env_kwargs})
    base = env.unwrapped
    rng = np.random.default_rng(0)
    expert = base.make_expert()
    if random:
        expert.act = lambda: rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
    ids = list(base.instance_ids(split))[:limit]
    outcome, lengths = {}, []
    t0 = time.perf_counter()
    for k in range(repeats):
        for iid in ids:
            episode = run_episode(env, expert_actor(expert), instance_id=iid, seed=iid + 1000 * k, on_reset=expert.reset)
            outcome[(iid, k)] = episode.success
            if episode.success:
                lengths.append(episode.length)
    env.close()
    return {
        "success_rate": float(np.mean(list(outcome.values()))),
        "episodes": len(outcome),
        "failed_instances": [i for (i, _), ok in outcome.items() if not ok],
        "mean_steps_of_successes": float(np.mean(lengths)) if lengths else None,
        "seconds": time.perf_counter() - t0,
    }


def run(quick: bool = False, tasks: tuple[str, ...] = TASK_IDS) -> dict:
    result: dict = {}
    for task in tasks:
        entry: dict = {
            "robot": FIXED["robot"],
            "steps_per_s": {
                "no_obs": steps_per_second(task, None, 100 if quick else 600, **FIXED),
                "mesh": steps_per_second(task, "mesh", 100 if quick else 600, **FIXED),
                "camera": steps_per_second(task, "camera", 30 if quick else 150, **FIXED),
            }
        }
        entry["expert"] = {split: expert_success(task, split, 3 if quick else None, **FIXED) for split in ("train", "heldout")}
        entry["random"] = {split: expert_success(task, split, 3 if quick else None, random=True, **FIXED)
                           for split in ("train", "heldout")}
        result[task] = entry
        print(task, json.dumps(entry), flush=True)
    return result


def markdown(result: dict) -> str:
    lines = [
        "| task | steps/s no obs | steps/s mesh | steps/s camera | expert success train | expert success held-out | random policy train / held-out |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for task, e in result.items():
        s, x, r = e["steps_per_s"], e["expert"], e["random"]
        lines.append(
            f"| {task} | {s['no_obs']:.0f} | {s['mesh']:.0f} | {s['camera']:.1f} | "
            f"{x['train']['success_rate']:.2f} ({x['train']['episodes']}) | {x['heldout']['success_rate']:.2f} ({x['heldout']['episodes']}) | "
            f"{r['train']['success_rate']:.2f} / {r['heldout']['success_rate']:.2f} |"
        )
    return "\n".join(lines)


def plot(result: dict, path: Path) -> None:
    """Steps/s per source (log scale) and expert success per split, one group of bars per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(result)
    x = np.arange(len(tasks))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4))
    for k, source in enumerate(("no_obs", "mesh", "camera")):
        ax1.bar(x + (k - 1) * 0.27, [result[t]["steps_per_s"][source] for t in tasks], 0.27, label=source)
    ax1.set_yscale("log")
    ax1.set_ylabel("env steps/s, one process (log)")
    for k, split in enumerate(("train", "heldout")):
        ax2.bar(x + (k - 0.5) * 0.4, [result[t]["expert"][split]["success_rate"] for t in tasks], 0.4, label=split)
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("scripted-expert success")
    for ax in (ax1, ax2):
        ax.set_xticks(x, [t.replace("GASIL-", "").replace("-v0", "") for t in tasks], rotation=15)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--tasks", nargs="*", default=list(TASK_IDS))
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args()
    result = run(args.quick, tuple(args.tasks))
    write(result, Path(args.out))
    print(markdown(result))


def write(result: dict, out: Path) -> None:
    """``maniskill_tasks.{json,md,png}`` in ``out``."""
    write_result(out, "maniskill_tasks", result, markdown(result))
    plot(result, out / "maniskill_tasks.png")


if __name__ == "__main__":
    main()
