"""How wide a trained SAC policy's actions are on the demos' states: what its stochastic evaluation samples from.

    python -m benchmarks.studies.policy_spread --run-dir benchmarks/results/runs/sapien_drawer_pc_tcp_novel_separate/I_logit_s0 \\
        benchmarks/results/runs/sapien_drawer_pc_tcp_novel_separate/V_logit_s0 \\
        --demos benchmarks/results/demo_cache/da07b02f0ecf6f6139fefef1.h5 --out benchmarks/results/policy_spread_drawer_pc

A deterministic and a stochastic evaluation of the same SAC policy can differ by 0.3 in success. The stochastic one
samples ``tanh(mean + std * noise)``; this reads each run's actor (``actor.get_action_dist_params``) on the states of
the first ``--episodes`` demo episodes and reports the Gaussian's std per action dimension before the squashing, and
the share of states whose squashed mean is within 0.05 of the box's edge there (where the std hardly moves the
action). Each ``--run-dir`` is a :mod:`benchmarks.studies.paper_regime` run (``model.zip`` and ``result.json``; every
method's policy, BC's too, is a SAC actor); ``--demos`` defaults to the file its result names. Writes ``<out>.json`` and ``<out>.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.studies.paper_regime import load_trained


def demo_states(demos: Any, episodes: int) -> Any:
    """The states the first ``episodes`` demo episodes act in (each episode's last observation left out)."""
    chosen = demos.trajectories[:episodes]
    if not chosen:
        raise ValueError(f"policy_spread: {demos.source}: no demo episodes")
    if isinstance(chosen[0].obs, dict):
        return {key: np.concatenate([t.obs[key][:-1] for t in chosen]) for key in chosen[0].obs}
    return np.concatenate([t.obs[:-1] for t in chosen])


def policy_spread(model: Any, states: Any) -> dict[str, Any]:
    """The actor's pre-squash std per action dimension on ``states``, and how often its squashed mean is at the edge."""
    import torch as th

    actor: Any = getattr(model.policy, "actor", None)
    if not hasattr(actor, "get_action_dist_params"):
        raise ValueError(f"policy_spread: {type(model).__name__}'s policy has no SAC actor (GAILSAC's, SACfD's and "
                         "BC's have one)")
    obs, _ = model.policy.obs_to_tensor(states)
    with th.no_grad():
        mean, log_std, _ = actor.get_action_dist_params(obs)
    std = log_std.exp().cpu().numpy()
    edge = np.abs(np.tanh(mean.cpu().numpy())) > 0.95
    return {"states": int(std.shape[0]), "std_per_dim": std.mean(axis=0).tolist(), "std_mean": float(std.mean()),
            "edge_share_per_dim": edge.mean(axis=0).tolist()}


def main(argv: Optional[Sequence[str]] = None) -> None:
    import torch as th

    import sb3_gasil  # noqa: F401  (registers the envs)
    from sb3_gasil.data.demos import load_demos

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", nargs="+", required=True)
    parser.add_argument("--demos", default=None, help="a demo .h5 (default: the file each run's result.json names)")
    parser.add_argument("--demo-cache", default=None, metavar="DIR",
                        help="the demo cache the runs were made with, where a result.json names its file "
                             "<demo-cache>/<key>.h5")
    parser.add_argument("--episodes", type=int, default=30, help="demo episodes whose states are read")
    parser.add_argument("--out", required=True, help="output path without suffix")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    rows = []
    for run_dir in map(Path, args.run_dir):
        model, _, result = load_trained(run_dir)
        path = args.demos or result.get("demo_file")
        if not path:
            raise SystemExit(f"policy_spread: {run_dir / 'result.json'} names no demo_file; pass --demos")
        if path.startswith("<demo-cache>/"):
            if args.demo_cache is None:
                raise SystemExit(f"policy_spread: {run_dir / 'result.json'} names {path}: pass --demo-cache DIR "
                                 "(the cache the run was made with) or --demos")
            path = str(Path(args.demo_cache) / path.split("/", 1)[1])
        states = demo_states(load_demos(path), args.episodes)
        rows.append({"run": str(run_dir), "method": result["method"], "seed": result["seed"], "demos": str(path),
                     **policy_spread(model, states)})
        print(f"{run_dir}: std {rows[-1]['std_mean']:.3f} ({', '.join(f'{v:.3f}' for v in rows[-1]['std_per_dim'])})",
              flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    dims = len(rows[0]["std_per_dim"])
    lines = ["| run | states | std, mean | std per action dimension | squashed mean at the edge (> 0.95), per dimension |",
             "| --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['run']} | {r['states']} | {r['std_mean']:.3f} | "
                     f"{' / '.join(f'{v:.3f}' for v in r['std_per_dim'])} | "
                     f"{' / '.join(f'{v:.2f}' for v in r['edge_share_per_dim'])} |")
    out.with_suffix(".md").write_text(f"# The policies' action std on demo states ({dims} action dimensions, "
                                      "before the tanh)\n\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
