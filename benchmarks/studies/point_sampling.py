"""Part-balanced against area-proportional point sampling on the SAPIEN tasks: mask points and env steps/s.

    python -m benchmarks.studies.point_sampling [--quick] [--out benchmarks/results] [--n-points 256]

Per task, robot (``"mobile"``, the default, and ``"panda_fixed"``) and point source (mesh, camera), for
``sampling="area"`` (the earlier draw) and ``sampling="balanced"`` (the default, :mod:`sb3_gasil.common.point_sampling`):

- the fewest points on any task mask in any frame over ``RESETS`` resets (seeds 0..5), each followed by
  ``STEPS_PER_RESET`` uniform random steps (the reset's frame and every step's frame count), and each mask's mean;
- random-action env steps/s in one process, resets (a scene rebuild) included whenever an episode ends: the two
  draws' envs are stepped by turns, ``BLOCK`` steps at a time, with the same actions, so that both share the
  machine's load; the ratio balanced / area is the figure to read.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from benchmarks.summary import write_result
from sb3_gasil.common.point_sampling import SAMPLINGS, mask_minimum
from sb3_gasil.envs.maniskill import TASK_IDS, make_env

ROBOTS = ("mobile", "panda_fixed")
SOURCES = ("mesh", "camera")
RESETS = 6
STEPS_PER_RESET = 3
BLOCK = 25
TIMED_STEPS = {"mesh": 300, "camera": 50}
QUICK_STEPS = {"mesh": 50, "camera": 25}
SPEED_GOAL = 0.9  # balanced / area steps/s, mesh source


def mask_counts(task: str, robot: str, source: str, sampling: str, n_points: int, resets: int = RESETS,
                steps: int = STEPS_PER_RESET) -> np.ndarray:
    """Points on each task mask in every frame, ``(frames, K)``: ``resets`` resets (seeds 0, 1, ...) of
    ``steps`` uniform random steps each (actions seeded with the reset's seed)."""
    env = make_env(task, source=source, n_points=n_points, robot=robot, sampling=sampling)
    frames = []
    try:
        for seed in range(resets):
            obs, _ = env.reset(seed=seed)
            frames.append(obs["mask"].sum(axis=0))
            rng = np.random.default_rng(seed)
            for _ in range(steps):
                obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                frames.append(obs["mask"].sum(axis=0))
    finally:
        env.close()
    return np.stack(frames).astype(np.int64)


def steps_per_second_by_turns(task: str, robot: str, source: str, n_points: int, steps: int, block: int = BLOCK,
                              seed: int = 0) -> dict[str, float]:
    """Env steps/s of each draw (``{sampling: rate}``), the draws' envs stepped by turns ``block`` steps at a time
    with the same random actions, resets included."""
    envs = {s: make_env(task, source=source, n_points=n_points, robot=robot, sampling=s) for s in SAMPLINGS}
    try:
        shape = next(iter(envs.values())).action_space.shape
        actions = np.random.default_rng(seed).uniform(-1, 1, (steps, *shape)).astype(np.float32)
        seconds = dict.fromkeys(envs, 0.0)
        resets = dict.fromkeys(envs, 0)
        for env in envs.values():
            env.reset(seed=seed)
        for start in range(0, steps, block):
            for name, env in envs.items():
                t0 = time.perf_counter()
                for a in actions[start:start + block]:
                    _, _, terminated, truncated, _ = env.step(a)
                    if terminated or truncated:
                        resets[name] += 1
                        env.reset(seed=seed + resets[name])
                seconds[name] += time.perf_counter() - t0
    finally:
        for env in envs.values():
            env.close()
    return {name: steps / s for name, s in seconds.items()}


def run(quick: bool = False, n_points: int = 256, tasks: Sequence[str] = TASK_IDS, robots: Sequence[str] = ROBOTS,
        sources: Sequence[str] = SOURCES) -> dict[str, Any]:
    """Every row: ``{task, robot, source, fewest: {sampling: n}, mean: {sampling: [per mask]}, steps_per_s:
    {sampling: rate}, speed_ratio}``."""
    timed = QUICK_STEPS if quick else TIMED_STEPS
    rows = []
    for task in tasks:
        for robot in robots:
            for source in sources:
                counts = {s: mask_counts(task, robot, source, s, n_points, resets=2 if quick else RESETS) for s in SAMPLINGS}
                rates = steps_per_second_by_turns(task, robot, source, n_points, timed[source])
                row = {"task": task, "robot": robot, "source": source, "frames": int(len(counts["area"])),
                       "fewest": {s: int(c.min()) for s, c in counts.items()},
                       "mean": {s: [round(float(m), 1) for m in c.mean(axis=0)] for s, c in counts.items()},
                       "steps_per_s": {s: round(r, 2) for s, r in rates.items()},
                       "speed_ratio": round(rates["balanced"] / rates["area"], 3)}
                print(json.dumps(row), flush=True)
                rows.append(row)
    return {"n_points": n_points, "mask_minimum": mask_minimum(n_points), "resets": 2 if quick else RESETS,
            "steps_per_reset": STEPS_PER_RESET, "timed_steps": timed, "block": BLOCK, "rows": rows}


def markdown(result: dict[str, Any]) -> str:
    """The before/after table."""
    n, m = result["n_points"], result["mask_minimum"]
    lines = [f"Fewest points on any task mask in any frame ({result['resets']} resets x (1 + {result['steps_per_reset']}) "
             f"frames), N = {n} (balanced minimum {m}); env steps/s with the two draws stepped by turns.", "",
             "| task | robot | source | fewest, area | fewest, balanced | mean per mask, area | mean per mask, balanced "
             "| steps/s area | steps/s balanced | ratio |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['task']} | {r['robot']} | {r['source']} | {r['fewest']['area']} | {r['fewest']['balanced']} | "
                     f"{r['mean']['area']} | {r['mean']['balanced']} | {r['steps_per_s']['area']:.1f} | "
                     f"{r['steps_per_s']['balanced']:.1f} | {r['speed_ratio']:.2f} |")
    ratios = [r["speed_ratio"] for r in result["rows"]]
    if ratios:
        mesh = [r["speed_ratio"] for r in result["rows"] if r["source"] == "mesh"]
        lines += ["", f"Speed ratio balanced / area: geometric mean {math.exp(np.mean(np.log(ratios))):.3f}, "
                  f"lowest {min(ratios):.3f}."]
        if mesh:
            lines.append(f"Goal: the balanced draw keeps >= {SPEED_GOAL} of the area draw's steps/s on the mesh source: "
                         f"{'met' if min(mesh) >= SPEED_GOAL else 'missed'} (lowest {min(mesh):.3f}).")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--n-points", type=int, default=256)
    parser.add_argument("--tasks", nargs="+", default=list(TASK_IDS))
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS))
    parser.add_argument("--sources", nargs="+", default=list(SOURCES))
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    result = run(args.quick, args.n_points, args.tasks, args.robots, args.sources)
    write_result(Path(args.out), "point_sampling", result, markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
