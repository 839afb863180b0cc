"""Every SAPIEN task on its mobile robot (``robot="mobile"``, the default) against the fixed Panda(s) (``"panda_fixed"``).

    python -m benchmarks.studies.mobile_tasks [--quick] [--out bench_results] [--tasks ...] [--robots mobile panda_fixed]

Per task and robot:

- the flattened action's size;
- random-action env steps/s in one process at 256 points, resets (a scene rebuild with a new
  instance) included whenever an episode ends, with the mesh source and with the camera source
  (two 96x96 cameras). All timings come first, task by task; for each source the robots are timed
  back to back, twice in alternation, and the mean is reported (both runs and the 1-minute load
  average are kept), so that both robots of a row share the machine's load;
- the scripted expert's success, one episode per instance of each split (seed = instance id);
- a uniform random policy's success over at least ``RANDOM_EPISODES`` episodes per split (every
  instance, repeated as needed).

The helpers are :mod:`benchmarks.maniskill_tasks`'.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

import gymnasium as gym

from benchmarks.maniskill_tasks import expert_success, steps_per_second
from benchmarks.summary import write_result
from sb3_gasil.envs.maniskill import MoveBucketEnv, OpenCabinetDoorEnv, OpenCabinetDrawerEnv, PushChairEnv

TASKS = {"GASIL-OpenCabinetDrawer-v0": OpenCabinetDrawerEnv, "GASIL-OpenCabinetDoor-v0": OpenCabinetDoorEnv,
         "GASIL-PushChair-v0": PushChairEnv, "GASIL-MoveBucket-v0": MoveBucketEnv}
ROBOTS = ("panda_fixed", "mobile")
SOURCES = ("mesh", "camera")
N_POINTS = 256
TIMED_STEPS = {"mesh": 600, "camera": 150}
QUICK_STEPS = {"mesh": 50, "camera": 10}
# the fixed PushChair is often solved by chance (about 0.3): more episodes to pin that down
RANDOM_EPISODES = {"GASIL-OpenCabinetDrawer-v0": 30, "GASIL-OpenCabinetDoor-v0": 30, "GASIL-PushChair-v0": 100,
                   "GASIL-MoveBucket-v0": 30}


def action_dim(task: str, robot: str) -> int:
    """The flattened action's size (the fixed Pandas' is a Dict of two arms')."""
    env = gym.make(task, obs_mode="none", sim_backend="physx_cpu", robot=robot)
    dim = int(gym.spaces.utils.flatdim(env.unwrapped.single_action_space))
    env.close()
    return dim


def timings(task: str, robots: tuple[str, ...], quick: bool = False) -> dict[str, dict[str, dict]]:
    """``{robot: {source: {"steps_per_s": mean, "runs": [...], "load_1min": [...]}}}``, robots back to back."""
    steps = QUICK_STEPS if quick else TIMED_STEPS
    out: dict[str, dict[str, dict]] = {robot: {} for robot in robots}
    for source in SOURCES:
        runs: dict[str, list[float]] = {robot: [] for robot in robots}
        loads: dict[str, list[float]] = {robot: [] for robot in robots}
        for _ in range(1 if quick else 2):
            for robot in robots:
                loads[robot].append(os.getloadavg()[0])
                runs[robot].append(steps_per_second(task, source, steps[source], n_points=N_POINTS, robot=robot))
        for robot in robots:
            out[robot][source] = {"steps_per_s": sum(runs[robot]) / len(runs[robot]), "runs": runs[robot],
                                  "load_1min": loads[robot], "steps": steps[source]}
        print(task, source, {r: round(out[r][source]["steps_per_s"], 1) for r in robots}, flush=True)
    return out


def run(quick: bool = False, tasks: tuple[str, ...] = tuple(TASKS), robots: tuple[str, ...] = ROBOTS) -> dict:
    """The rows of :func:`markdown`, keyed ``"<task> <robot>"`` (the robot as resolved: ``mobile`` is named).

    :param quick: three instances per split, one random episode each, a few timed steps
    """
    speed = {task: timings(task, robots, quick) for task in tasks}
    result: dict = {}
    for task in tasks:
        cls = TASKS[task]
        for robot in robots:
            limit = 3 if quick else None
            sizes = {"train": cls.N_TRAIN, "heldout": cls.N_HELDOUT}
            entry = {
                "robot_option": robot,
                "robot": cls.resolve_robot(robot),
                "action_dim": action_dim(task, robot),
                "n_points": N_POINTS,
                "steps_per_s": speed[task][robot],
                "expert": {split: expert_success(task, split, limit, robot=robot) for split in sizes},
                "random": {
                    split: expert_success(task, split, limit, random=True,
                                          repeats=1 if quick else math.ceil(RANDOM_EPISODES[task] / n), robot=robot)
                    for split, n in sizes.items()
                },
            }
            result[f"{task} {entry['robot']}"] = entry
            print(task, robot, json.dumps({k: v for k, v in entry.items() if k != "steps_per_s"}), flush=True)
    return result


def _rate(split: dict) -> str:
    return f"{split['success_rate']:.2f} ({split['episodes']})"


def markdown(result: dict) -> str:
    lines = [
        "| task | robot | action dim | steps/s mesh | steps/s camera | expert train | expert held-out "
        "| expert mean steps train / held-out | random train | random held-out |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, e in result.items():
        x, r, s = e["expert"], e["random"], e["steps_per_s"]
        steps = " / ".join("-" if x[k]["mean_steps_of_successes"] is None else f"{x[k]['mean_steps_of_successes']:.0f}"
                           for k in ("train", "heldout"))
        lines.append(
            f"| {key.split()[0]} | {e['robot']} | {e['action_dim']} | {s['mesh']['steps_per_s']:.0f} "
            f"| {s['camera']['steps_per_s']:.1f} | {_rate(x['train'])} | {_rate(x['heldout'])} | {steps} "
            f"| {_rate(r['train'])} | {_rate(r['heldout'])} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=ROBOTS)
    args = parser.parse_args()
    result = run(args.quick, tuple(args.tasks), tuple(args.robots))
    write_result(Path(args.out), "mobile_tasks", result, markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
