"""What a trained cabinet policy reads: its action's response to a moved handle and to hidden joint velocities.

    python -m benchmarks.studies.policy_sensitivity --run-dir benchmarks/results/runs/sapien_drawer_pc_bc_val/BC_logit_s0 \\
        [--run-dir ...] [--instances 10] [--shift 0.01] --out benchmarks/results/policy_sensitivity_drawer

On the scripted expert's own episodes (the states the demos hold: seeds 900 + k on the first ``--instances``
training cabinets), in the expert's "align" and "approach" phases (the hand on its way to the handle), each
``--run-dir``'s policy (a :mod:`benchmarks.studies.paper_regime` run of a cabinet config) is asked twice more:

- **the handle moved**: the target drawer and its handle ``--shift`` metres along world x, y and z in turn (for a
  point-cloud policy the points of the two task masks move, for a state policy the target's position, the
  handle's and the TCP-to-handle vector); the expert, asked about the same moved handle (its grasp point moved),
  says how its move command should change. The policy's **gain** is its move change projected on the expert's,
  over the expert's squared change: 1 moves the hand with the handle as the expert does, 0 ignores the handle;
- **the joint velocities hidden**: the state's joint velocities set to 0. The size of the move change says how
  much of its command a policy takes from its own last motion (the "copycat" of behaviour cloning from
  observations that show the previous action's effect).

Writes ``<out>.json`` and ``<out>.md``.
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import gymnasium as gym
import numpy as np

PHASES = ("align", "approach")
# GASIL-OpenCabinet*'s flat state (obs_mode="state"): qpos 0:9, qvel 9:18, TCP pose 18:25, target pose 25:32,
# handle position 32:35, TCP-to-handle 35:38, open fraction 38.
STATE_QVEL, STATE_MOVED = slice(9, 18), (slice(25, 28), slice(32, 35), slice(35, 38))


def _moved(obs: Any, shift: np.ndarray) -> Any:
    """The observation with the target drawer and its handle moved by ``shift``."""
    if isinstance(obs, dict):
        on_parts = obs["mask"].max(axis=1, keepdims=True) > 0
        return {**obs, "xyz": (obs["xyz"] + shift * on_parts).astype(np.float32)}
    out = np.array(obs, np.float32, copy=True)
    for sl in STATE_MOVED:
        out[sl] += shift
    return out


def _still(obs: Any, qvel: slice) -> Any:
    """The observation with the joint velocities at 0."""
    if isinstance(obs, dict):
        state = obs["state"].copy()
        state[qvel] = 0.0
        return {**obs, "state": state}
    out = np.array(obs, np.float32, copy=True)
    out[qvel] = 0.0
    return out


def _expert_moved(expert: Any, base: Any, shift: np.ndarray) -> np.ndarray:
    """What ``expert`` would command now with the handle's grasp point moved by ``shift`` (its phase left as it was)."""
    import torch as th

    saved = copy.deepcopy(expert.state)
    original: Callable[[], Any] = base.handle_grasp_point
    base.handle_grasp_point = lambda: original() + th.as_tensor(shift)
    try:
        return np.asarray(expert.act(), np.float32)
    finally:
        base.handle_grasp_point = original
        expert.state = saved


def measure(run_dir: Path, instances: int, shift: float) -> dict[str, Any]:
    import torch as th

    import sb3_gasil  # noqa: F401  (registers the envs)
    from benchmarks.studies.paper_regime import load_trained

    th.set_num_threads(1)
    model, config, result = load_trained(run_dir)
    env = config.make_env("train")
    base = env.unwrapped
    if not callable(getattr(base, "handle_grasp_point", None)):
        raise SystemExit(f"policy_sensitivity: {run_dir}: {config.env_id} has no handle (a cabinet task is needed)")
    point_cloud = isinstance(env.observation_space, gym.spaces.Dict)
    # The point-cloud state: per arm qpos (9), then qvel (9) unless the config leaves them out.
    has_qvel = config.env_kwargs.get("robot_velocities", True) or not point_cloud
    qvel = STATE_QVEL if has_qvel else None

    def act(obs: Any) -> np.ndarray:
        return np.asarray(model.predict(obs, deterministic=True)[0], np.float32)[:3]

    expert_changes, policy_changes, still_changes, expert_moves = [], [], [], []
    for k, iid in enumerate(list(base.instance_ids("train"))[:instances]):
        obs, _ = env.reset(seed=900 + k, options={"instance_id": int(iid)})
        expert = base.make_expert()
        expert.reset()
        for _ in range(env.spec.max_episode_steps or 100):
            before = copy.deepcopy(expert.state)
            action = np.asarray(expert.act(), np.float32)
            after = expert.state
            if before.phase in PHASES:
                expert.state = before
                now = act(obs)
                for axis in range(3):
                    d = np.zeros(3, np.float32)
                    d[axis] = shift
                    expert_changes.append(_expert_moved(expert, base, d)[:3] - action[:3])
                    policy_changes.append(act(_moved(obs, d)) - now)
                if qvel is not None:
                    still_changes.append(np.linalg.norm(act(_still(obs, qvel)) - now))
                expert_moves.append(np.linalg.norm(action[:3]))
                expert.state = after
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    env.close()
    e, p = np.array(expert_changes), np.array(policy_changes)
    return {"run": str(run_dir), "method": result["method"], "config": result["config"], "point_cloud": point_cloud,
            "frames": len(expert_moves), "shift_m": shift,
            "gain": float((p * e).sum() / (e * e).sum()),
            "expert_change": float(np.linalg.norm(e, axis=1).mean()), "policy_change": float(np.linalg.norm(p, axis=1).mean()),
            "still_change": float(np.mean(still_changes)) if still_changes else None,
            "expert_move": float(np.mean(expert_moves))}


def write_report(rows: Sequence[dict[str, Any]], out: Path) -> None:
    lines = ["| run | observations | frames | handle moved: gain (1 = as the expert) | its move change / the expert's | "
             "joint velocities at 0: move change | the expert's move |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        still = "no velocities" if r["still_change"] is None else f"{r['still_change']:.3f}"
        lines.append(f"| {r['run']} | {'points' if r['point_cloud'] else 'state'} | {r['frames']} | {r['gain']:.2f} | "
                     f"{r['policy_change']:.3f} / {r['expert_change']:.3f} | {still} | {r['expert_move']:.3f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(list(rows), indent=1))


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run-dir", nargs="+", required=True)
    parser.add_argument("--instances", type=int, default=10, help="the first N training cabinets")
    parser.add_argument("--shift", type=float, default=0.01, help="how far the handle moves, m")
    parser.add_argument("--out", required=True, help="output path without suffix")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    for run_dir in map(Path, args.run_dir):
        rows.append(measure(run_dir, args.instances, args.shift))
        r = rows[-1]
        print(f"{run_dir}: gain {r['gain']:.2f}, move change with the velocities at 0 {r['still_change']}", flush=True)
        write_report(rows, out)


if __name__ == "__main__":
    main()
