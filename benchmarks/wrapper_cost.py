"""What the point-cloud wrapper itself costs per env step on the SAPIEN tasks, and what its CPU pose reader saves.

    python -m benchmarks.wrapper_cost [--quick] [--n-points 256] [--robots panda_fixed mobile]

Per task and robot, mesh source, one env (``physx_cpu``), after a few random steps:

- ``direct``: ``PointCloudObservationWrapper.observation`` as it runs (the mesh sampler reads SAPIEN's entities
  with :class:`~sb3_gasil.envs.maniskill.mesh_sampling.CpuPoseReader`);
- ``maniskill``: the same call with the reader switched off, so that every body's pose comes from ManiSkill's
  batched ``pose.raw_pose`` (what the wrapper did before the reader);
- ``step``: a whole env step through the wrapper (simulation, the task's own bookkeeping and the observation),
  with random actions, resets included.

The three are timed by turns, ``BLOCK`` calls at a time, so that they share the machine's load; the figures to
read are the wrapper's share of a step (``direct / step``) and the saving (``maniskill / direct``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from benchmarks.summary import write_result
from sb3_gasil.envs.maniskill import TASK_IDS, make_env
from sb3_gasil.envs.maniskill.pointcloud import PointCloudObservationWrapper

ROBOTS = ("panda_fixed", "mobile")
BLOCK = 25
CALLS = 400
QUICK_CALLS = 50
#: the wrapper's share of an env step this benchmark's summary row asks for ("a few percent")
GOAL = 0.05


def _wrapper(env: Any) -> PointCloudObservationWrapper:
    while not isinstance(env, PointCloudObservationWrapper):
        env = env.env
    return env


def measure(task: str, robot: str, n_points: int = 256, calls: int = CALLS, block: int = BLOCK,
            seed: int = 0) -> dict[str, Any]:
    """One task and robot: ms per call of the three timings (see the module's docstring), by turns."""
    env = make_env(task, source="mesh", n_points=n_points, robot=robot)
    try:
        env.reset(seed=seed)
        wrapper = _wrapper(env)
        sampler = wrapper.point_source.sampler
        reader = sampler.cpu_poses
        if reader is None:
            raise RuntimeError(f"{task}: the mesh sampler has no CPU pose reader (not the physx_cpu backend?)")
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1, 1, (calls, *env.action_space.shape)).astype(np.float32)
        for a in actions[:10]:
            env.step(a)

        def observe() -> None:
            wrapper.observation(None)

        def observe_maniskill() -> None:
            sampler.cpu_poses = None
            try:
                wrapper.observation(None)
            finally:
                sampler.cpu_poses = reader

        resets = [0]

        def step(i: int) -> None:
            _, _, terminated, truncated, _ = env.step(actions[i])
            if terminated or truncated:
                resets[0] += 1
                env.reset(seed=seed + resets[0])

        timings: dict[str, Callable[[int], None]] = {"direct": lambda i: observe(),
                                                     "maniskill": lambda i: observe_maniskill(), "step": step}
        seconds = dict.fromkeys(timings, 0.0)
        for start in range(0, calls, block):
            for name, fn in timings.items():
                t0 = time.perf_counter()
                for i in range(start, min(start + block, calls)):
                    fn(i)
                seconds[name] += time.perf_counter() - t0
        ms = {name: 1e3 * s / calls for name, s in seconds.items()}
        return {"task": task, "robot": robot, "n_points": n_points, "pose_rows": len(reader),
                "ms": {k: round(v, 4) for k, v in ms.items()}, "share": round(ms["direct"] / ms["step"], 4),
                "share_before": round(ms["maniskill"] / (ms["step"] - ms["direct"] + ms["maniskill"]), 4),
                "saving": round(ms["maniskill"] / ms["direct"], 3), "calls": calls, "block": block}
    finally:
        env.close()


def run(quick: bool = False, n_points: int = 256, tasks: Sequence[str] = TASK_IDS,
        robots: Sequence[str] = ROBOTS) -> dict[str, Any]:
    """Every task and robot (``--quick``: the fixed Panda's drawer, a few calls)."""
    calls = QUICK_CALLS if quick else CALLS
    if quick:
        tasks, robots = tasks[:1], robots[:1]
    rows = []
    for task in tasks:
        for robot in robots:
            row = measure(task, robot, n_points, calls)
            print(json.dumps(row), flush=True)
            rows.append(row)
    return {"n_points": n_points, "goal": GOAL, "rows": rows}


def markdown(result: dict[str, Any]) -> str:
    """The table: ms per call and the wrapper's share of a step, before (ManiSkill's poses) and now."""
    lines = [f"Point-cloud wrapper, mesh source, {result['n_points']} points, one env on physx_cpu; the three timings by "
             "turns in one process. Share: the wrapper's part of a whole env step (before: with ManiSkill's batched "
             "poses in place of the direct reader).", "",
             "| task | robot | bodies | env step, ms | wrapper, ms | wrapper with ManiSkill's poses, ms | saving "
             "| share before | share now |", "|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        ms = r["ms"]
        lines.append(f"| {r['task']} | {r['robot']} | {r['pose_rows']} | {ms['step']:.2f} | {ms['direct']:.2f} | "
                     f"{ms['maniskill']:.2f} | {r['saving']:.1f}x | {100 * r['share_before']:.0f}% | "
                     f"{100 * r['share']:.0f}% |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--n-points", type=int, default=256)
    parser.add_argument("--tasks", nargs="+", default=list(TASK_IDS))
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS))
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    result = run(args.quick, args.n_points, args.tasks, args.robots)
    write_result(Path(args.out), "wrapper_cost", result, markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
