"""``make bench``: every benchmark, side by side, results in bench_results/.

    python -m benchmarks.run_all [--quick] [--skip-learning]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from benchmarks import (
    checkpoint_cost,
    env_speed,
    extractor_speed,
    gail_overhead,
    learning,
    maniskill_tasks,
    storage_bytes,
)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test of the benchmarks)")
    parser.add_argument("--skip-learning", action="store_true")
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    benches = (
        ("env_speed", env_speed.run),
        ("extractor_speed", extractor_speed.run),
        ("gail_overhead", gail_overhead.run),
        ("storage_bytes", storage_bytes.run),
        ("maniskill_tasks", maniskill_tasks.run),
        ("checkpoint_cost", checkpoint_cost.run),
    )
    for name, fn in benches:
        t0 = time.time()
        result = fn(quick=args.quick)
        (out / f"{name}.json").write_text(json.dumps(result, indent=1))
        print(f"== {name} ({time.time() - t0:.0f} s)\n{json.dumps(result, indent=1)}", flush=True)
    if not args.skip_learning:
        steps = 4000 if args.quick else 40_000
        summary = learning.run(["I"], [0, 1, 2], steps, "state", out=out)
        print(f"== learning (state profile, {steps} steps)\n{json.dumps(summary['table'], indent=1)}")


if __name__ == "__main__":
    main()
