"""``make bench``: every benchmark, side by side, results in benchmarks/results/ (``--quick``: bench_results/).

    python -m benchmarks.run_all [--quick] [--skip-learning] [--only NAME ...] [--out DIR]

The full run rewrites the committed tables (``benchmarks/results/summary.{json,md}`` and each
benchmark's own files); bench-quick's tiny figures go to the git-ignored ``bench_results/``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Optional, Sequence

from benchmarks import (
    cadence,
    checkpoint_cost,
    compile_speed,
    env_speed,
    extractor_speed,
    gail_overhead,
    learning,
    maniskill_tasks,
    profile_breakdown,
    scaling,
    storage_bytes,
    training_share,
)
from benchmarks.summary import write as write_summary


def main(argv: Optional[Sequence[str]] = None) -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test of the benchmarks)")
    parser.add_argument("--skip-learning", action="store_true")
    parser.add_argument("--out", default=None, help="default: benchmarks/results (bench_results with --quick)")
    parser.add_argument("--only", nargs="*", default=None, help="run only these benchmarks (by name)")
    args = parser.parse_args(argv)
    out = Path(args.out or ("bench_results" if args.quick else "benchmarks/results"))
    out.mkdir(parents=True, exist_ok=True)
    benches = (
        ("env_speed", env_speed.run),
        ("extractor_speed", extractor_speed.run),
        ("gail_overhead", gail_overhead.run),
        ("storage_bytes", storage_bytes.run),
        ("maniskill_tasks", maniskill_tasks.run),
        ("checkpoint_cost", checkpoint_cost.run),
        ("profile_breakdown", profile_breakdown.run),
        ("cadence", cadence.run),
        ("scaling", lambda quick: scaling.run(quick=quick, out=out)),
        ("compile_speed", compile_speed.run),
        ("training_share", lambda quick: training_share.run(quick=quick, out=out)),
    )
    results = {}
    for name, fn in benches:
        if args.only is not None and name not in args.only:
            continue
        t0 = time.time()
        result = fn(quick=args.quick)
        results[name] = result
        (out / f"{name}.json").write_text(json.dumps(result, indent=1))
        if name == "profile_breakdown":
            profile_breakdown.write(result, out)
        print(f"== {name} ({time.time() - t0:.0f} s)\n{json.dumps(result, indent=1)}", flush=True)
    summary = write_summary(out, results, args.quick)
    print((out / "summary.md").read_text(), flush=True)
    if not args.skip_learning:
        steps = 4000 if args.quick else 40_000
        learned = learning.run(["I"], [0, 1, 2], steps, "state", out=out)
        print(f"== learning (state profile, {steps} steps)\n{json.dumps(learned['table'], indent=1)}")
    return summary


if __name__ == "__main__":
    main()
