"""Can the policy's point-cloud extractor tell where the handle is from the hand? A supervised probe.

    python -m benchmarks.studies.handle_probe --config benchmarks/studies/configs/opencabinetdrawer_balanced.yml \\
        [--inputs both state points] [--updates 3000] --out benchmarks/results/handle_probe_drawer

The scripted expert's episodes on the config's training cabinets (2 per cabinet, seeds 700 + ...) give frames
and, for each, the handle's grasp point minus the TCP (what a policy must know to reach it). A fresh
:class:`~sb3_gasil.policies.torch_layers.PointCloudExtractor` with the config's policy settings and a linear head
learn it (Adam, lr 3e-4, batches of 256) on the first 80% of the cabinets and are scored on the other 20%,
cabinets they never saw: from the points and the state (``both``), the state alone (the points at 0: what
the robot's own joints tell of where the expert is heading), or the points alone (the state at 0).

Writes ``<out>.json`` and ``<out>.md``: the error (root mean square distance, cm) on the unseen cabinets after
100, 300, 1000 and 3000 updates (and the last).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

INPUTS = {"both": "points + state", "state": "state only (points at 0)", "points": "points only (state at 0)"}
CHECKPOINTS = (100, 300, 1000, 3000)


def record(config_path: str, episodes: int = 2, instances: Optional[int] = None) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Expert frames of the config's training cabinets: observations, handle minus TCP (m), each frame's cabinet index."""
    import sb3_gasil  # noqa: F401
    from sb3_gasil.experiments.zoo import ExperimentConfig

    config = ExperimentConfig.from_yaml(config_path)
    env = config.make_env("train")
    base = env.unwrapped
    if not callable(getattr(base, "handle_grasp_point", None)):
        raise SystemExit(f"handle_probe: {config_path}: {config.env_id} has no handle (a cabinet task is needed)")
    obs_list, labels, cabinet = [], [], []
    for k, iid in enumerate(list(base.instance_ids("train"))[:instances]):
        for ep in range(episodes):
            obs, _ = env.reset(seed=700 + episodes * k + ep, options={"instance_id": int(iid)})
            expert = base.make_expert()
            expert.reset()
            for _ in range(env.spec.max_episode_steps or 100):
                obs_list.append(obs)
                labels.append((base.handle_grasp_point()[0] - base.agent.tcp.pose.p[0]).cpu().numpy())
                cabinet.append(k)
                obs, _, terminated, truncated, _ = env.step(expert.act())
                if terminated or truncated:
                    break
    env.close()
    stacked = {key: np.stack([o[key] for o in obs_list]) for key in obs_list[0]}
    return stacked, np.stack(labels).astype(np.float32), np.array(cabinet)


def fit(config_path: str, obs: dict[str, np.ndarray], labels: np.ndarray, cabinet: np.ndarray, inputs: str,
        updates: int, seed: int = 0) -> list[dict[str, float]]:
    """Train the probe on the first 80% of the cabinets; its error on the rest at each checkpoint."""
    import torch as th

    from sb3_gasil.envs import make
    from sb3_gasil.experiments.zoo import ExperimentConfig
    from sb3_gasil.policies.torch_layers import PointCloudExtractor

    th.set_num_threads(1)
    th.manual_seed(seed)
    config = ExperimentConfig.from_yaml(config_path)
    space = make(config.env_id, **config.env_kwargs).observation_space
    kwargs = config.hyperparams.get("policy_kwargs", {}).get("features_extractor_kwargs", {})
    extractor = PointCloudExtractor(space, **kwargs)
    head = th.nn.Linear(extractor.features_dim, 3)
    opt = th.optim.Adam([*extractor.parameters(), *head.parameters()], lr=3e-4)
    cut = int(0.8 * (cabinet.max() + 1))
    train, test = cabinet < cut, cabinet >= cut
    x = {k: th.as_tensor(v) for k, v in obs.items()}
    y = th.as_tensor(labels)

    def predict(batch: dict[str, th.Tensor]) -> th.Tensor:
        if inputs == "state":
            batch = {**batch, "xyz": th.zeros_like(batch["xyz"]), "rgb": th.zeros_like(batch["rgb"])}
        elif inputs == "points":
            batch = {**batch, "state": th.zeros_like(batch["state"])}
        return head(extractor({k: v.float() for k, v in batch.items()})) * 0.1  # offsets of 0-0.3 m

    train_idx, test_idx = th.as_tensor(np.flatnonzero(train)), th.as_tensor(np.flatnonzero(test))
    rows, t0 = [], time.time()
    for u in range(1, updates + 1):
        idx = train_idx[th.randint(0, len(train_idx), (256,))]
        loss = ((predict({k: v[idx] for k, v in x.items()}) - y[idx]) ** 2).sum(1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if u in CHECKPOINTS or u == updates:
            with th.no_grad():
                err = th.cat([predict({k: v[test_idx[i:i + 512]] for k, v in x.items()}) - y[test_idx[i:i + 512]]
                              for i in range(0, len(test_idx), 512)])
            rows.append({"updates": u, "train_rmse_cm": 100 * float(loss.detach().sqrt()), "unseen_rmse_cm": 100 * float(err.pow(2).sum(1).mean().sqrt()),
                         "seconds": time.time() - t0})
    return rows


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", nargs="+", required=True)
    parser.add_argument("--inputs", nargs="+", default=list(INPUTS), choices=tuple(INPUTS))
    parser.add_argument("--updates", type=int, default=3000)
    parser.add_argument("--instances", type=int, default=None, help="the first N training cabinets (default all)")
    parser.add_argument("--out", required=True, help="output path without suffix")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    for config_path in args.config:
        obs, labels, cabinet = record(config_path, instances=args.instances)
        mean_only = float(np.sqrt(((labels[cabinet >= int(0.8 * (cabinet.max() + 1))] - labels.mean(0)) ** 2).sum(1).mean()))
        for inputs in args.inputs:
            rows = fit(config_path, obs, labels, cabinet, inputs, args.updates)
            results.append({"config": config_path, "inputs": inputs, "frames": len(labels), "mean_rmse_cm": 100 * mean_only,
                            "curve": rows})
            print(f"{config_path}, {INPUTS[inputs]}: {rows[-1]['unseen_rmse_cm']:.2f} cm on unseen cabinets", flush=True)
    lines = ["| config | inputs | frames | " + " | ".join(f"{u} updates" for u in CHECKPOINTS) + " | the mean offset |",
             "| --- | --- | --- | " + " | ".join("---" for _ in CHECKPOINTS) + " | --- |"]
    for r in results:
        by_u = {row["updates"]: row["unseen_rmse_cm"] for row in r["curve"]}
        cells = " | ".join(f"{by_u[u]:.2f}" if u in by_u else "" for u in CHECKPOINTS)
        lines.append(f"| {r['config']} | {INPUTS[r['inputs']]} | {r['frames']} | {cells} | {r['mean_rmse_cm']:.1f} |")
    out.with_suffix(".md").write_text("Error on unseen cabinets, cm (root mean square distance):\n\n" + "\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
