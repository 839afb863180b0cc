"""SAC update time with this checkout's point-cloud backbone against the backbone of a git revision.

Both backbones run in one process, by turns, on the same models and the same fixed batch
(:func:`benchmarks.shared_encoder.profile_models`): the revision's ``PointCloudBackbone.forward`` (and the
``PointNet`` methods it calls that this checkout no longer has) is loaded from
the revision's tree (``git archive``) and swapped in for its turns. Everything else (heads,
critics, SB3's ``SAC.train``) is this checkout's. Median per update of each layout (separate
extractors, shared encoder with ``a'`` from the target), revision / this checkout.

    python -m benchmarks.devtools.backbone_against --rev 191d6a0 [--profiles NAME ...] [--rounds 6] [--out DIR]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
import types
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from benchmarks.devtools.profile_compare import _module_from, export_revision
from benchmarks.shared_encoder import UPDATE_PROFILES, profile_models
from benchmarks.summary import write_result

LAYOUTS = ("separate", "shared-next-target")


def load_revision(rev: str) -> types.ModuleType:
    """``sb3_gasil.policies.torch_layers`` as it is at ``rev``, as a module of its own (:mod:`benchmarks.devtools.profile_compare`'s loaders)."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            export_revision(rev, Path(tmp))
        except subprocess.CalledProcessError as exc:
            raise SystemExit(f"backbone_against: cannot read revision {rev!r}: {(exc.stderr or '').strip()}") from exc
        module = _module_from(Path(tmp), "sb3_gasil.policies.torch_layers")
    if not hasattr(module, "PointCloudBackbone"):
        raise SystemExit(f"backbone_against: {rev}:sb3_gasil/policies/torch_layers.py has no PointCloudBackbone")
    return module


def _swapper(old: types.ModuleType) -> tuple[Callable[[bool], None], list[str]]:
    """``swap(True)`` puts the revision's backbone forward in place, ``swap(False)`` this checkout's; and the
    names of the revision's ``PointNet`` methods added to this checkout's class (to be removed after)."""
    from sb3_gasil.policies import torch_layers as new

    own_forward = new.PointCloudBackbone.forward
    # The revision's PointNet methods that this checkout lacks, added for the revision's forward to call.
    added = []
    for name, fn in vars(old.PointNet).items():
        if callable(fn) and not name.startswith("__") and not hasattr(new.PointNet, name):
            setattr(new.PointNet, name, fn)
            added.append(name)

    def swap(to_revision: bool) -> None:
        new.PointCloudBackbone.forward = old.PointCloudBackbone.forward if to_revision else own_forward  # type: ignore[method-assign]

    return swap, added


def compare(rev: str, profile: str, rounds: int = 6, updates_per_round: int = 4) -> dict[str, Any]:
    import torch as th
    from stable_baselines3 import SAC

    from sb3_gasil.policies import torch_layers

    th.set_num_threads(1)
    _, batch_size, models = profile_models(profile)

    swap, added = _swapper(load_revision(rev))
    rows = []
    try:
        for layout in LAYOUTS:
            model = models[layout]
            for side in (True, False):  # warm-up
                swap(side)
                SAC.train(model, gradient_steps=1, batch_size=batch_size)
            ms: dict[bool, list[float]] = {True: [], False: []}
            for r in range(rounds):
                for side in ((True, False) if r % 2 == 0 else (False, True)):
                    swap(side)
                    t0 = time.perf_counter()
                    SAC.train(model, gradient_steps=updates_per_round, batch_size=batch_size)
                    ms[side].append(1e3 * (time.perf_counter() - t0) / updates_per_round)
            before, after = statistics.median(ms[True]), statistics.median(ms[False])
            rows.append({"profile": profile, "layout": layout, "batch_size": batch_size, "revision_ms": before,
                         "checkout_ms": after, "ratio": before / after,
                         "ratio_per_round": [a / b for a, b in zip(ms[True], ms[False])]})
    finally:
        swap(False)
        for name in added:
            delattr(torch_layers.PointNet, name)
    return {"rev": rev, "rounds": rounds, "updates_per_round": updates_per_round, "rows": rows}


def table(results: Sequence[dict[str, Any]]) -> str:
    lines = ["| profile | layout | batch | revision, ms / update | this checkout, ms / update | revision / checkout | per round |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for res in results:
        for row in res["rows"]:
            per = row["ratio_per_round"]
            lines.append(f"| {row['profile']} | {row['layout']} | {row['batch_size']} | {row['revision_ms']:.1f} | "
                         f"{row['checkout_ms']:.1f} | {row['ratio']:.2f} | {min(per):.2f}-{max(per):.2f} |")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rev", required=True, help="the git revision whose backbone to time against")
    parser.add_argument("--profiles", nargs="+", choices=tuple(UPDATE_PROFILES), default=list(UPDATE_PROFILES))
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--updates-per-round", type=int, default=4)
    parser.add_argument("--out", default="bench_results")
    parser.add_argument("--name", default="backbone_against")
    args = parser.parse_args(argv)
    from sb3_gasil.common import heap

    heap.keep_heap()
    results = [compare(args.rev, p, args.rounds, args.updates_per_round) for p in args.profiles]
    md = (f"SAC update, the backbone at `{args.rev}` against this checkout's, by turns in one process "
          f"({args.rounds} rounds of {args.updates_per_round} updates, one torch thread, the heap kept):\n\n"
          + table(results))
    write_result(Path(args.out), args.name, {"rev": args.rev, "results": results}, md)
    print(md, flush=True)


if __name__ == "__main__":
    main()
