"""Where the time goes, before and after a change: :mod:`benchmarks.profile_breakdown` on two source trees.

The "before" tree is a git revision exported (``git archive``) to a temporary folder, the
"after" tree this checkout; the two run in turn (before, after, before, after...) in fresh
processes of the same interpreter, so that a load on the shared cores falls on both alike.
Written: ``<name>.json`` (every round of both), ``<name>.md`` (the tables of the last round
and the after / before ratio of env steps/s of every round).

    python -m benchmarks.profile_compare --before HEAD~1 [--rounds 2] [--steps 6400] [--profiles pointcloud]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any, Optional, Sequence

from benchmarks.profile_breakdown import CADENCES, PROFILES

ROOT = Path(__file__).resolve().parent.parent


def export_revision(revision: str, dest: Path) -> str:
    """The files of ``revision`` in ``dest``; returns its full commit id."""
    commit = subprocess.run(["git", "rev-parse", revision], cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()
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


def compare(before: str, rounds: int, profile_args: Sequence[str], out: Path, name: str) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="profile_before_") as tmp:
        before_tree = Path(tmp)
        commit = export_revision(before, before_tree)
        runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
        for r in range(rounds):
            for side, tree in (("before", before_tree), ("after", ROOT)):
                result = profile_tree(tree, Path(tmp) / "results", f"{side}_{r}", profile_args)
                runs[side].append(result)
                print(f"round {r} {side}: " + ", ".join(f"{x['profile']} {x['cadence']} {x['env_steps_per_s']:.1f} steps/s"
                                                        for x in result["runs"]), flush=True)
    ratios = [[a["env_steps_per_s"] / b["env_steps_per_s"] for a, b in zip(ra["runs"], rb["runs"])]
              for ra, rb in zip(runs["after"], runs["before"])]
    result = {"before_commit": commit, "after": "working tree", "rounds": rounds, "args": list(profile_args),
              "runs": runs, "after_over_before_steps_per_s": ratios}
    (out / f"{name}.json").write_text(json.dumps(result, indent=1))
    (out / f"{name}.md").write_text(markdown(result) + "\n")
    return result


def markdown(result: dict[str, Any]) -> str:
    last = result["rounds"] - 1
    runs = result["runs"]["after"][last]["runs"]
    labels = [f"{r['profile']} ({r['cadence']}, {r['method']})" for r in runs]
    lines = [f"# Profile before ({result['before_commit'][:10]}) and after ({result['after']})", "",
             f"`python -m benchmarks.profile_compare --before {result['before_commit'][:10]} --rounds {result['rounds']} "
             f"{' '.join(result['args'])}`; the two trees ran in turn, in fresh processes, one torch thread.", "",
             "After / before, env steps/s, per round: " + "; ".join(
                 f"round {i}: " + ", ".join(f"{lab} {x:.3f}" for lab, x in zip(labels, row))
                 for i, row in enumerate(result["after_over_before_steps_per_s"])), ""]
    for side in ("before", "after"):
        lines += [f"## {side} (round {last})", "", result["runs"][side][last]["table"], ""]
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--before", required=True, help="git revision of the 'before' tree")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=6400)
    parser.add_argument("--method", default="V")
    parser.add_argument("--profiles", nargs="+", choices=tuple(PROFILES), default=["pointcloud"])
    parser.add_argument("--cadences", nargs="+", choices=tuple(CADENCES), default=list(CADENCES))
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--name", default="profile_before_after")
    args = parser.parse_args(argv)
    profile_args = ["--steps", str(args.steps), "--method", args.method, "--profiles", *args.profiles,
                    "--cadences", *args.cadences]
    result = compare(args.before, args.rounds, profile_args, Path(args.out), args.name)
    print(markdown(result))


if __name__ == "__main__":
    main()
