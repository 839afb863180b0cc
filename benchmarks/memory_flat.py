"""Resident memory through a point-cloud GAILSAC run, with and without the behaviour-cloning term.

    python -m benchmarks.memory_flat [--steps 20000] [--quick] [--out benchmarks/results] [--demo-cache DIR]

Each case trains the shipped SAPIEN drawer profile (:data:`CONFIG`, its own method and cadence; ``--quick``: the
FastDrawer point-cloud profile at a few thousand steps) in a process of its own, both at once, reading the
process's resident memory every :data:`FREQ` env steps (:class:`~sb3_gasil.experiments.callbacks.ResidentMemoryCallback`).
The figure of merit is the growth from 25% to 100% of the run, ``rss(100%) / rss(25%) - 1``; the goal is under
10%. Beside it: what the replay buffer's rows written over the same steps account for (its arrays are allocated
at the start and their pages become resident as they are filled), so a growth that the buffer explains is told
apart from one it does not. Writes ``memory_flat.{json,md,png}``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.summary import write_result

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "zoo_configs" / "opencabinetdrawer_mobile_pointcloud.yml"
QUICK_CONFIG = ROOT / "zoo_configs" / "fastdrawer_pointcloud.yml"
#: the two cases: no term, and the term on the actor's head and (through the shared encoder) its features
CASES = {"no_term": {}, "bc_term": {"bc_term": {"coef": 300, "encoder_coef": 300}}}
FREQ = 500
GOAL = 0.10


def _row_bytes(buffer: Any) -> int:
    """Bytes of one row of a replay buffer (one env step of every env)."""
    total = 0
    for value in vars(buffer).values():
        arrays = value.values() if isinstance(value, dict) else [value]
        for arr in arrays:
            if isinstance(arr, np.ndarray) and arr.ndim >= 1 and arr.shape[0] == buffer.buffer_size:
                total += arr[0].nbytes
    return total


def run_case(case: str, steps: int, config: str, demo_cache: Optional[str]) -> dict[str, Any]:
    """One case in this process: the resident-memory trace, and what the replay buffer's rows account for."""
    import time

    import torch as th
    from stable_baselines3.common.logger import configure

    import sb3_gasil
    from sb3_gasil.experiments.callbacks import ResidentMemoryCallback
    from sb3_gasil.experiments.zoo import ExperimentConfig

    th.set_num_threads(1)
    sb3_gasil.keep_heap()
    exp = ExperimentConfig.from_yaml(config).with_overrides(**CASES[case])
    demos = exp.record_demos(seed=0, cache=demo_cache)
    model = exp.build_model(0, demos, verbose=0)
    model.set_logger(configure(None, []))
    trace = ResidentMemoryCallback(freq=FREQ)
    t0 = time.time()
    model.learn(steps, callback=trace, log_interval=exp.log_interval)
    return {"case": case, "steps": steps, "config": str(Path(config).relative_to(ROOT)), "method": exp.method,
            "n_envs": exp.n_envs, "overrides": CASES[case], "trace": trace.trace,
            "replay_row_bytes": _row_bytes(model.replay_buffer), "seconds": time.time() - t0,
            "gradient_updates": int(model._n_updates)}


def growth(result: dict[str, Any]) -> dict[str, float]:
    """Resident growth from 25% to 100% of the run; the part the replay buffer's new rows account for."""
    trace = np.asarray(result["trace"], dtype=np.float64)
    steps, rss = trace[:, 0], trace[:, 1]
    start = int(np.searchsorted(steps, 0.25 * result["steps"]))
    at25, at100 = rss[start], rss[-1]
    rows = (steps[-1] - steps[start]) / result["n_envs"]
    buffer = rows * result["replay_row_bytes"]
    return {"rss_25_mb": at25 / 2**20, "rss_100_mb": at100 / 2**20, "growth": at100 / at25 - 1,
            "replay_rows_mb": buffer / 2**20, "growth_beyond_replay": (at100 - buffer) / at25 - 1}


def markdown(results: dict[str, dict[str, Any]]) -> str:
    lines = ["| case | env steps | updates | RSS at 25% (MB) | at 100% (MB) | growth | of it, replay rows (MB) | "
             "growth beyond them | goal < 10% |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for case, res in results.items():
        g = growth(res)
        lines.append(f"| {case} | {res['steps']} | {res['gradient_updates']} | {g['rss_25_mb']:.0f} | "
                     f"{g['rss_100_mb']:.0f} | {100 * g['growth']:.1f}% | {g['replay_rows_mb']:.0f} | "
                     f"{100 * g['growth_beyond_replay']:.1f}% | {'met' if g['growth'] < GOAL else 'not met'} |")
    first = next(iter(results.values()))
    lines.append(f"\n{first['config']}, method {first['method']}, seed 0, one torch thread, both cases at once; "
                 f"resident memory every {FREQ} env steps.")
    return "\n".join(lines) + "\n"


def plot(results: dict[str, dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for case, res in results.items():
        trace = np.asarray(res["trace"], dtype=np.float64)
        ax.plot(trace[:, 0], trace[:, 1] / 2**20, label=f"{case} ({100 * growth(res)['growth']:+.1f}% from 25%)")
    first = next(iter(results.values()))
    ax.axvline(0.25 * first["steps"], color="grey", linestyle=":", linewidth=1)
    ax.set_xlabel("env steps")
    ax.set_ylabel("resident memory (MB)")
    ax.set_title(f"{Path(first['config']).name}, method {first['method']}", fontsize=10)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run(quick: bool = False, out: Path = ROOT / "benchmarks" / "results", steps: Optional[int] = None,
        demo_cache: Optional[str] = None) -> dict[str, Any]:
    """Both cases, each in a process of its own, at once; writes ``memory_flat.{json,md,png}`` into ``out``."""
    import tempfile

    config = str(QUICK_CONFIG if quick else CONFIG)
    steps = int(steps or (3000 if quick else 20_000))
    if demo_cache is None:
        demo_cache = tempfile.mkdtemp(prefix="memory_flat_demos_")
    # The demos once, before both cases read them from the cache.
    run_case_demos(config, demo_cache)
    with tempfile.TemporaryDirectory() as tmp:
        procs = {case: subprocess.Popen([sys.executable, "-m", "benchmarks.memory_flat", "--case", case, "--steps",
                                         str(steps), "--config", config, "--demo-cache", demo_cache,
                                         "--json", str(Path(tmp) / f"{case}.json")], cwd=ROOT)
                 for case in CASES}
        for case, proc in procs.items():
            if proc.wait() != 0:
                raise RuntimeError(f"memory_flat: case {case} failed (exit {proc.returncode})")
        results = {case: json.loads((Path(tmp) / f"{case}.json").read_text()) for case in CASES}
    summary = {"cases": results, "growth": {case: growth(res) for case, res in results.items()}, "goal": GOAL}
    out = Path(out)
    write_result(out, "memory_flat", summary, markdown(results))
    plot(results, out / "memory_flat.png")
    return summary


def run_case_demos(config: str, demo_cache: str) -> None:
    from sb3_gasil.experiments.zoo import ExperimentConfig

    ExperimentConfig.from_yaml(config).record_demos(seed=0, cache=demo_cache)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    parser.add_argument("--demo-cache", default=None)
    parser.add_argument("--case", choices=sorted(CASES), default=None, help=argparse.SUPPRESS)
    parser.add_argument("--config", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--json", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.case:
        result = run_case(args.case, args.steps, args.config, args.demo_cache)
        Path(args.json).write_text(json.dumps(result))
        return
    summary = run(args.quick, Path(args.out), args.steps, args.demo_cache)
    print(json.dumps(summary["growth"], indent=1))


if __name__ == "__main__":
    main()
