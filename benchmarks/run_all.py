"""``make bench``: every benchmark, side by side, results in benchmarks/results/ (``--quick``: bench_results/).

    python -m benchmarks.run_all [--quick] [--skip-learning] [--only NAME ...] [--out DIR] [--share-threads 1 2]
        [--heap kept]

The benchmarks run with the heap kept (:func:`sb3_gasil.keep_heap`, as ``sb3-gasil`` trains; ``--heap default``:
glibc's settings; the summary's machine line says which); ``training_share`` times both, each in a process
of its own. The full run rewrites the committed tables (``benchmarks/results/summary.{json,md}`` and each
benchmark's own files); bench-quick's tiny figures go to the git-ignored ``bench_results/``.
With ``--only``, the benchmarks not named keep their rows from their ``<name>.json`` in the
output folder (if there), and the summary says at which commit and when each benchmark ran.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from benchmarks import (
    cadence,
    checkpoint_cost,
    compile_speed,
    env_speed,
    extractor_speed,
    gail_overhead,
    heap_cost,
    learning,
    maniskill_tasks,
    memory_flat,
    profile_breakdown,
    scaling,
    shared_encoder,
    storage_bytes,
    training_share,
    wrapper_cost,
)
from benchmarks.summary import write as write_summary
from benchmarks.summary import write_result
from sb3_gasil.common import heap
from sb3_gasil.experiments.zoo import git_commit


def benches(share_threads: Sequence[int] = (1, 2)) -> dict[str, Callable[[bool, Path], Any]]:
    """Every benchmark, in the order ``make bench`` runs them: ``run(quick, out)``; ``share_threads``: the torch
    thread counts ``training_share`` times (bench-quick: one)."""
    threads = tuple(share_threads)
    return {
        "env_speed": lambda quick, out: env_speed.run(quick=quick),
        "extractor_speed": lambda quick, out: extractor_speed.run(quick=quick),
        "heap_cost": lambda quick, out: heap_cost.run(quick=quick),
        "gail_overhead": lambda quick, out: gail_overhead.run(quick=quick),
        "storage_bytes": lambda quick, out: storage_bytes.run(quick=quick),
        "maniskill_tasks": lambda quick, out: maniskill_tasks.run(quick=quick),
        "checkpoint_cost": lambda quick, out: checkpoint_cost.run(quick=quick),
        "profile_breakdown": lambda quick, out: profile_breakdown.run(quick=quick),
        "cadence": lambda quick, out: cadence.run(quick=quick),
        "scaling": lambda quick, out: scaling.run(quick=quick, out=out),
        "compile_speed": lambda quick, out: compile_speed.run(quick=quick),
        "shared_encoder": lambda quick, out: shared_encoder.run(quick=quick),
        "wrapper_cost": lambda quick, out: wrapper_cost.run(quick=quick),
        "training_share": lambda quick, out: training_share.run(quick=quick, out=out, threads=(1,) if quick else threads),
        "memory_flat": lambda quick, out: memory_flat.run(quick=quick, out=out),
    }


#: every benchmark, in the order ``make bench`` runs them
BENCHES: dict[str, Callable[[bool, Path], Any]] = benches()

#: the benchmarks whose ``run(out=...)`` writes their json, tables and plots itself
WRITES_ITSELF = frozenset({"scaling", "training_share", "memory_flat"})

#: the benchmarks whose ``run`` leaves their json, tables and plots to the caller (the others: the json only)
WRITERS: dict[str, Callable[[Any, Path], None]] = {
    "compile_speed": lambda result, out: write_result(out, "compile_speed", result, compile_speed.markdown(result)),
    "maniskill_tasks": maniskill_tasks.write,
    "shared_encoder": lambda result, out: write_result(out, "shared_encoder", result, result["table"]),
    "heap_cost": lambda result, out: write_result(out, "heap_cost", result, result["table"]),
    "wrapper_cost": lambda result, out: write_result(out, "wrapper_cost", result, wrapper_cost.markdown(result)),
    "profile_breakdown": profile_breakdown.write,
}


def main(argv: Optional[Sequence[str]] = None) -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test of the benchmarks)")
    parser.add_argument("--skip-learning", action="store_true")
    parser.add_argument("--out", default=None, help="default: benchmarks/results (bench_results with --quick)")
    parser.add_argument("--only", nargs="*", default=None, help="run only these benchmarks (by name)")
    parser.add_argument("--share-threads", nargs="+", type=int, default=[1, 2],
                        help="torch thread counts of training_share (default: 1 and 2)")
    parser.add_argument("--heap", choices=heap.MODES, default="kept",
                        help="the malloc settings of this process (training_share times both in processes of their own)")
    args = parser.parse_args(argv)
    heap.apply(args.heap)
    all_benches = benches(args.share_threads)
    out = Path(args.out or ("bench_results" if args.quick else "benchmarks/results"))
    out.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(args.only or ()) - set(BENCHES))
    if unknown:
        parser.error(f"--only: no benchmark named {', '.join(unknown)}; the names: {', '.join(BENCHES)}")
    earlier = _earlier_runs(out) if args.only is not None and not args.quick else {}
    results, ran = {}, {}
    for name, fn in all_benches.items():
        if args.only is not None and name not in args.only:
            if name in earlier and (out / f"{name}.json").exists():
                results[name] = json.loads((out / f"{name}.json").read_text())
                ran[name] = dict(earlier[name], kept=True)
            continue
        t0 = time.time()
        result = fn(args.quick, out)
        results[name] = result
        if name in WRITERS:
            WRITERS[name](result, out)
        elif name not in WRITES_ITSELF:
            (out / f"{name}.json").write_text(json.dumps(result, indent=1))
        ran[name] = {"commit": git_commit(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), "seconds": time.time() - t0}
        print(f"== {name} ({time.time() - t0:.0f} s)\n{json.dumps(result, indent=1)}", flush=True)
    summary = write_summary(out, results, args.quick, ran)
    print((out / "summary.md").read_text(), flush=True)
    if not args.skip_learning:
        steps = 4000 if args.quick else 40_000
        learned = learning.run(["I"], [0, 1, 2], steps, "state", out=out)
        print(f"== learning (state profile, {steps} steps)\n{json.dumps(learned['table'], indent=1)}")
    return summary


def _earlier_runs(out: Path) -> dict[str, dict]:
    """When and at which commit each benchmark of ``out``'s summary ran (older summaries: the summary's own)."""
    path = out / "summary.json"
    if not path.exists():
        return {}
    summary = json.loads(path.read_text())
    if summary.get("quick"):
        return {}  # bench-quick's figures are not kept beside full ones
    mach = summary["machine"]
    fallback = {"commit": mach.get("git_commit"), "date": mach.get("date")}
    return {name: summary.get("benchmarks", {}).get(name, fallback) for name in summary.get("benchmarks") or BENCHES}


if __name__ == "__main__":
    main()
