"""The chair and bucket tasks on the mobile two-Panda base (``robot="mobile_dual_panda"``) against the fixed Pandas.

    python -m benchmarks.mobile_bimanual [--quick] [--out bench_results] [--robots ...] [--tasks ...]

Per task and robot: random-action env steps/s in one process with the mesh
source at 256 points (resets included), the scripted expert's success with
one episode per instance of each split (seed = instance id), and a uniform
random policy's success over at least ``RANDOM_EPISODES`` episodes per split
(every instance, repeated as needed). The table is
:func:`benchmarks.mobile_cabinet.markdown`'s.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import gymnasium as gym

from benchmarks.maniskill_tasks import expert_success, steps_per_second
from benchmarks.mobile_cabinet import markdown
from sb3_gasil.envs.maniskill.bimanual import MoveBucketEnv, PushChairEnv

TASKS = {"GASIL-PushChair-v0": PushChairEnv, "GASIL-MoveBucket-v0": MoveBucketEnv}
ROBOTS = ("panda_fixed", "mobile_dual_panda")
RANDOM_EPISODES = {"GASIL-PushChair-v0": 100, "GASIL-MoveBucket-v0": 30}


def action_dim(task: str, robot: str) -> int:
    """The flattened action's size (the fixed robots' is a Dict of two arms')."""
    env = gym.make(task, obs_mode="none", sim_backend="physx_cpu", robot=robot)
    dim = int(gym.spaces.utils.flatdim(env.unwrapped.single_action_space))
    env.close()
    return dim


def run(quick: bool = False, robots: tuple = ROBOTS, tasks: tuple = tuple(TASKS)) -> dict:
    """The rows of :func:`markdown`, keyed ``"<task> <robot>"``.

    :param quick: three instances per split, one random episode each, 100 timed steps
    :param robots: which robots
    :param tasks: which tasks
    """
    result: dict = {}
    for task in tasks:
        cls = TASKS[task]
        for robot in robots:
            limit = 3 if quick else None
            sizes = {"train": cls.N_TRAIN, "heldout": cls.N_HELDOUT}
            entry = {
                "action_dim": action_dim(task, robot),
                "steps_per_s_mesh_256": steps_per_second(task, "mesh", 100 if quick else 600, n_points=256, robot=robot),
                "expert": {split: expert_success(task, split, limit, robot=robot) for split in sizes},
                "random": {
                    split: expert_success(task, split, limit, random=True,
                                          repeats=1 if quick else math.ceil(RANDOM_EPISODES[task] / n), robot=robot)
                    for split, n in sizes.items()
                },
            }
            result[f"{task} {robot}"] = entry
            print(task, robot, json.dumps(entry), flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=ROBOTS)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    args = parser.parse_args()
    result = run(args.quick, tuple(args.robots), tuple(args.tasks))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mobile_bimanual.json").write_text(json.dumps(result, indent=1))
    (out / "mobile_bimanual.md").write_text(markdown(result) + "\n")
    print(markdown(result))


if __name__ == "__main__":
    main()
