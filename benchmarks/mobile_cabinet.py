"""The cabinet tasks on the mobile Fetch (``robot="fetch"``) against the fixed Panda (``robot="panda_fixed"``).

    python -m benchmarks.mobile_cabinet [--quick] [--out bench_results]

Per task and robot: random-action env steps/s in one process with the mesh
source at 256 points (resets included), the scripted expert's success with
one episode per instance of each split (seed = instance id), and a uniform
random policy's success over at least 30 episodes per split (every instance,
repeated as needed). The helpers are :mod:`benchmarks.maniskill_tasks`'.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import gymnasium as gym

from benchmarks.maniskill_tasks import expert_success, steps_per_second
from sb3_gasil.envs.maniskill.cabinet import OpenCabinetDoorEnv, OpenCabinetDrawerEnv

TASKS = {"GASIL-OpenCabinetDrawer-v0": OpenCabinetDrawerEnv, "GASIL-OpenCabinetDoor-v0": OpenCabinetDoorEnv}
ROBOTS = ("panda_fixed", "fetch")
RANDOM_EPISODES = 30


def action_dim(task: str, robot: str) -> int:
    env = gym.make(task, obs_mode="none", sim_backend="physx_cpu", robot=robot)
    dim = int(env.unwrapped.single_action_space.shape[0])
    env.close()
    return dim


def run(quick: bool = False) -> dict:
    result: dict = {}
    for task, cls in TASKS.items():
        for robot in ROBOTS:
            limit = 3 if quick else None
            sizes = {"train": cls.N_TRAIN, "heldout": cls.N_HELDOUT}
            entry = {
                "action_dim": action_dim(task, robot),
                "steps_per_s_mesh_256": steps_per_second(task, "mesh", 100 if quick else 600, n_points=256, robot=robot),
                "expert": {split: expert_success(task, split, limit, robot=robot) for split in sizes},
                "random": {
                    split: expert_success(task, split, limit, random=True, repeats=1 if quick else math.ceil(RANDOM_EPISODES / n),
                                          robot=robot)
                    for split, n in sizes.items()
                },
            }
            result[f"{task} {robot}"] = entry
            print(task, robot, json.dumps(entry), flush=True)
    return result


def markdown(result: dict) -> str:
    lines = [
        "| task, robot | action dim | steps/s mesh 256 | expert train | expert held-out | expert mean steps train / held-out "
        "| random train | random held-out |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, e in result.items():
        x, r = e["expert"], e["random"]
        lines.append(
            f"| {key} | {e['action_dim']} | {e['steps_per_s_mesh_256']:.0f} | {x['train']['success_rate']:.2f} ({x['train']['episodes']}) "
            f"| {x['heldout']['success_rate']:.2f} ({x['heldout']['episodes']}) "
            f"| {x['train']['mean_steps_of_successes']:.0f} / {x['heldout']['mean_steps_of_successes']:.0f} "
            f"| {r['train']['success_rate']:.2f} ({r['train']['episodes']}) | {r['heldout']['success_rate']:.2f} ({r['heldout']['episodes']}) |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args()
    result = run(args.quick)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mobile_cabinet.json").write_text(json.dumps(result, indent=1))
    (out / "mobile_cabinet.md").write_text(markdown(result) + "\n")
    print(markdown(result))


if __name__ == "__main__":
    main()
