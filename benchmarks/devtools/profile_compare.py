"""Where the time goes, before and after a change, two ways: whole runs, and the parts interleaved in one process.

1. Whole runs: :mod:`benchmarks.profile_breakdown` on two source trees, a "before" git revision
   and an "after" one (default: this checkout), each exported (``git archive``) to a temporary
   folder; the two run in turn (before, after, before, after...) in fresh processes, so that a
   load on the shared cores falls on both alike, as far as it stays the same for minutes.
2. Interleaved: with ``--swap module:attribute`` (a function or a method of the library, as
   ``sb3_gasil.policies.torch_layers:PointCloudBackbone.forward``), one model of the profile in this process
   (this checkout's library, the "after" side) and the before tree's version of each attribute
   put in and taken out by turns, between short
   timed pieces of work: relabelling a replay batch (D's forward pass), one SAC step, one D update,
   one rollout prediction. The ratio is the median over rounds of after / before, which a load
   that changes from minute to minute barely moves.

Written: ``<name>.json`` and ``<name>.md`` (the interleaved table, both whole-run tables of the last
round and the after / before ratio of env steps/s of every round).

    python -m benchmarks.devtools.profile_compare --before HEAD~1 [--after HEAD] [--rounds 2] [--steps 6400]
        [--swap sb3_gasil.policies.torch_layers:PointCloudBackbone.forward [--paper-backbone]]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from benchmarks.profile_breakdown import CADENCES, PROFILES
from benchmarks.summary import write_result
from sb3_gasil._moved import FORMER_PATHS

ROOT = Path(__file__).resolve().parents[2]


def export_revision(revision: str, dest: Path) -> str:
    """The files of ``revision`` in ``dest``; returns its full commit id."""
    commit = subprocess.run(["git", "rev-parse", revision], cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()
    dest.mkdir(parents=True, exist_ok=True)
    archive = dest / "tree.tar"
    subprocess.run(["git", "archive", "--format=tar", "-o", str(archive), commit], cwd=ROOT, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(dest, filter="data")
    archive.unlink()
    return commit


def profile_tree(tree: Path, out: Path, name: str, args: Sequence[str]) -> dict[str, Any]:
    """One ``profile_breakdown`` run with ``tree`` first on the path (its ``sb3_gasil`` and ``benchmarks``)."""
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    subprocess.run([sys.executable, "-m", "benchmarks.profile_breakdown", "--out", str(out), "--name", name, *args],
                   cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    return json.loads((out / f"{name}.json").read_text())


def whole_runs(trees: dict[str, Path], rounds: int, profile_args: Sequence[str], scratch: Path) -> dict[str, Any]:
    runs: dict[str, list[dict[str, Any]]] = {side: [] for side in trees}
    for r in range(rounds):
        for side, tree in trees.items():
            start = os.getloadavg()[0]
            result = profile_tree(tree, scratch, f"{side}_{r}", profile_args)
            result["load_average_1min"] = [start, os.getloadavg()[0]]  # the other jobs on the shared cores
            runs[side].append(result)
            print(f"round {r} {side}: " + ", ".join(f"{x['profile']} {x['cadence']} {x['env_steps_per_s']:.1f} steps/s"
                                                    for x in result["runs"]), flush=True)
    ratios = [[a["env_steps_per_s"] / b["env_steps_per_s"] for a, b in zip(ra["runs"], rb["runs"])]
              for ra, rb in zip(runs["after"], runs["before"])]
    return {"runs": runs, "after_over_before_steps_per_s": ratios}


def _module_from(tree: Path, module: str) -> Any:
    """``module`` as the file of ``tree`` holds it (at its former path in a tree older than the subpackages), loaded
    under another name (the imports it makes are this process's)."""
    path = tree / Path(*module.split(".")).with_suffix(".py")
    if not path.is_file() and module in FORMER_PATHS:  # a revision from before the package had subpackages
        path = tree / Path(*FORMER_PATHS[module].split(".")).with_suffix(".py")
    spec = importlib.util.spec_from_file_location(f"_before_{module.replace('.', '_')}", path)
    assert spec is not None and spec.loader is not None
    loaded = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loaded)
    return loaded


def _resolve(root: Any, dotted: str) -> tuple[Any, str, Any]:
    """``(owner, name, value)`` of ``dotted`` under ``root`` (``Class.method``: the class and the method)."""
    *path, name = dotted.split(".")
    owner = root
    for part in path:
        owner = getattr(owner, part)
    return owner, name, owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)


def interleaved(before_tree: Path, swaps: Sequence[str], profile: str, method: str, rounds: int,
                paper_backbone: bool = False) -> dict[str, Any]:
    """Median seconds of each part with this process's attributes ("after") and the before tree's, by turns.

    "After" is the library this process imports (this checkout, whatever ``--after`` says); the
    before tree's versions of ``swaps`` are loaded from its files and set in place during "before" pieces.
    """
    import torch as th
    from stable_baselines3 import SAC

    import sb3_gasil  # noqa: F401
    from sb3_gasil.experiments.zoo import ExperimentConfig

    th.set_num_threads(1)
    versions: dict[str, list[tuple[Any, str, Any]]] = {"before": [], "after": []}
    for swap in swaps:
        module, dotted = swap.split(":")
        owner, name, after_value = _resolve(importlib.import_module(module), dotted)
        versions["after"].append((owner, name, after_value))
        versions["before"].append((owner, name, _resolve(_module_from(before_tree, module), dotted)[2]))

    def use(side: str) -> None:
        for owner, name, value in versions[side]:
            setattr(owner, name, value)

    config = ExperimentConfig.from_yaml(PROFILES[profile]).with_method(method).replace(n_envs=8)
    config = config.with_hyperparams(learning_starts=1000, prefill_replay_with_demos=False)
    model = config.build_model(0, config.record_demos(seed=0, episodes_per_instance=1), verbose=0)
    model.learn(1000)  # random actions: the replay buffer and B_G hold 1000 transitions
    model.adversary.generated_buffer.clear = lambda: None  # B_G kept between the timed D updates
    batch_size = int(config.hyperparams["batch_size"])
    batch = model.replay_buffer.sample(batch_size)
    obs = model._last_obs

    def disc_update() -> None:
        model.adversary.n_updates = 1
        model.adversary.train(model.num_timesteps)

    parts: dict[str, tuple[Callable[[], Any], int]] = {
        "reward relabelling (D forward, one batch)": (lambda: model.adversary.reward(batch.observations, batch.actions), 8),
        "SAC update (one step, batch relabelled)": (lambda: SAC.train(model, 1, batch_size), 2),
        "D update (one)": (disc_update, 2),
        "policy inference (one rollout step, 8 envs)": (lambda: model.predict(obs), 16),
    }
    if paper_backbone:  # the paper's sizes, as benchmarks.extractor_speed runs them
        from benchmarks.extractor_speed import _obs
        from sb3_gasil.common.spaces import PointCloudLayout
        from sb3_gasil.policies.torch_layers import PointCloudBackbone

        net = PointCloudBackbone(PointCloudLayout(1200, 2, 7), extra_dim=4, width=192)
        paper_obs, paper_extra = _obs(256, 1200), th.randn(256, 4)

        def backbone_step() -> None:
            net.zero_grad()
            net(paper_obs, paper_extra).sum().backward()

        parts["backbone forward + backward (batch 256, 1200 points, width 192)"] = (backbone_step, 1)
    seconds: dict[str, dict[str, list[float]]] = {p: {"before": [], "after": []} for p in parts}
    for r in range(rounds):
        for part, (fn, n) in parts.items():
            for side in (("before", "after") if r % 2 == 0 else ("after", "before")):
                use(side)
                fn()  # the first call after a swap is not timed
                t0 = time.perf_counter()
                for _ in range(n):
                    fn()
                seconds[part][side].append((time.perf_counter() - t0) / n)
    use("after")
    return {"profile": profile, "method": method, "batch_size": batch_size, "rounds": rounds, "swaps": list(swaps),
            "parts": {p: {"before_s": statistics.median(s["before"]), "after_s": statistics.median(s["after"]),
                          "after_over_before": statistics.median(a / b for a, b in zip(s["after"], s["before"]))}
                      for p, s in seconds.items()}}


def markdown(result: dict[str, Any]) -> str:
    lines = [f"# Profile before ({result['before_commit'][:10]}) and after ({result['after_commit'][:10]})", "",
             f"`python -m benchmarks.devtools.profile_compare {' '.join(result['argv'])}`; one torch thread.", ""]
    ab = result.get("interleaved")
    if ab:
        lines += [f"## Interleaved in one process ({ab['profile']} profile, Method {ab['method']}, batch {ab['batch_size']}; "
                  f"median of {ab['rounds']} rounds; the before tree's {', '.join(ab['swaps'])} swapped in by turns)", "",
                  "| part | before | after | after / before |", "| --- | --- | --- | --- |"]
        for part, p in ab["parts"].items():
            lines.append(f"| {part} | {1e3 * p['before_s']:.2f} ms | {1e3 * p['after_s']:.2f} ms | {p['after_over_before']:.3f} |")
        lines.append("")
    w = result.get("whole_runs")
    if w:
        lines += ["## Whole runs, the two trees in turn in fresh processes (seconds of each part, its share)", "",
                  "Other jobs share the cores and their load changes between runs minutes long, so these ratios "
                  "move from round to round more than the change does; the interleaved table above is the measure.", ""]
        from benchmarks.profile_breakdown import PARTS

        for r, (before, after) in enumerate(zip(w["runs"]["before"], w["runs"]["after"])):
            pairs = list(zip(before["runs"], after["runs"]))
            loads = ", ".join(f"{side} {x['load_average_1min'][0]:.1f}-{x['load_average_1min'][1]:.1f}"
                              for side, x in (("before", before), ("after", after)) if "load_average_1min" in x)
            lines += [f"### Round {r}" + (f" (load average: {loads})" if loads else ""), "",
                      "| part | " + " | ".join(f"{b['cadence']} before | {b['cadence']} after" for b, _ in pairs) + " |",
                      "|" + " --- |" * (2 * len(pairs) + 1)]
            for part in PARTS:
                cells = [f"{x['seconds'][part]:.1f} s ({100 * x['share'][part]:.0f}%)" for pair in pairs for x in pair]
                lines.append(f"| {part} | " + " | ".join(cells) + " |")
            lines.append("| total (env steps/s) | " + " | ".join(f"{x['total_seconds']:.1f} s ({x['env_steps_per_s']:.0f})"
                                                                 for pair in pairs for x in pair) + " |")
            ratios = [f"{a['env_steps_per_s'] / b['env_steps_per_s']:.3f}" for b, a in pairs]
            lines += ["| after / before, env steps/s | " + " | ".join(f" | {x}" for x in ratios) + " |", ""]
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--before", required=True, help="git revision of the 'before' tree")
    parser.add_argument("--after", default=None, help="git revision of the 'after' tree (default: this checkout as it is)")
    parser.add_argument("--rounds", type=int, default=2, help="whole runs per tree (0: none)")
    parser.add_argument("--steps", type=int, default=6400)
    parser.add_argument("--method", default="V")
    parser.add_argument("--profiles", nargs="+", choices=tuple(PROFILES), default=["pointcloud"])
    parser.add_argument("--cadences", nargs="+", choices=tuple(CADENCES), default=list(CADENCES))
    parser.add_argument("--swap", nargs="*", default=[], help="module:attribute to interleave (none: no interleaved part)")
    parser.add_argument("--swap-rounds", type=int, default=20)
    parser.add_argument("--paper-backbone", action="store_true",
                        help="interleave the backbone's forward + backward at the paper's sizes too (seconds a round)")
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--name", default="profile_before_after")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    profile_args = ["--steps", str(args.steps), "--method", args.method, "--profiles", *args.profiles,
                    "--cadences", *args.cadences]
    with tempfile.TemporaryDirectory(prefix="profile_compare_") as tmp:
        trees = {"before": Path(tmp) / "before", "after": Path(tmp) / "after" if args.after else ROOT}
        result: dict[str, Any] = {"argv": list(argv if argv is not None else sys.argv[1:]),
                                  "before_commit": export_revision(args.before, trees["before"])}
        if args.after:
            result["after_commit"] = export_revision(args.after, trees["after"])
        else:
            result["after_commit"] = "working tree"
        if args.swap:
            result["interleaved"] = interleaved(trees["before"], args.swap, args.profiles[0], args.method, args.swap_rounds,
                                                paper_backbone=args.paper_backbone)
            print(markdown(result), flush=True)
        if args.rounds:
            result["whole_runs"] = whole_runs(trees, args.rounds, profile_args, Path(tmp) / "results")
    write_result(out, args.name, result, markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
