"""What glibc's heap settings cost the point-cloud network: the extractor timed with glibc's defaults and with
:func:`sb3_gasil.keep_heap`, each setting in a fresh process of its own (``spawn``), by turns.

The network is the SAPIEN drawer profile's (``zoo_configs/opencabinetdrawer.yml``: 256 points, 2 part masks,
a 25-dimensional state, width 32, one hidden PointNet layer of 32, Transformer + attention pooling) at its SAC
batch of 256, on a fixed random batch (the drawer 20% of the points, the handle 2%). One round times, in one
process, a no-grad forward (as for s' and for the reward) and a forward + backward (as for s), each
``repeats`` times (medians), and counts the minor page faults of the round; rounds alternate between the two
settings (default, kept, default, kept, ...), so that a load on the cores that drifts over the run falls on both.

    python -m benchmarks.heap_cost [--quick] [--rounds 3] [--repeats 20] [--out benchmarks/results]

Writes ``heap_cost.{json,md}``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import statistics
import time
from pathlib import Path
from typing import Any, Optional, Sequence

from benchmarks.summary import write_result

HEAPS = ("default", "kept")


def _obs(batch: int, n: int, state_dim: int, seed: int = 0) -> dict[str, Any]:
    import torch as th

    g = th.Generator().manual_seed(seed)
    mask = th.zeros(batch, n, 2, dtype=th.uint8)
    part = th.rand(batch, n, generator=g)
    mask[..., 0] = (part < 0.20).to(th.uint8)
    mask[..., 1] = ((part >= 0.20) & (part < 0.22)).to(th.uint8)
    return {"xyz": th.randn(batch, n, 3, generator=g), "rgb": th.randint(0, 256, (batch, n, 3), generator=g).to(th.uint8),
            "mask": mask, "state": th.randn(batch, state_dim, generator=g)}


def one_round(heap: str, batch: int, n_points: int, repeats: int) -> dict[str, Any]:
    """In this (fresh) process: the heap set to ``heap``, then the extractor's two passes timed."""
    import torch as th

    from sb3_gasil.common import heap as heap_settings
    from sb3_gasil.common.spaces import PointCloudLayout
    from sb3_gasil.policies.torch_layers import PointCloudExtractor

    heap_settings.apply(heap)
    th.set_num_threads(1)
    th.manual_seed(0)
    layout = PointCloudLayout(n_points, 2, 25)
    net = PointCloudExtractor(layout.space(), width=32, pointnet_hidden=(32,), state_hidden=(32,), n_heads=2)
    obs = _obs(batch, n_points, 25)
    obs = {k: v.float() if k in ("rgb", "mask") else v for k, v in obs.items()}  # as SB3's preprocess_obs hands them

    def forward() -> None:
        with th.no_grad():
            net(obs)

    def forward_backward() -> None:
        net.zero_grad()
        net(obs).sum().backward()

    out: dict[str, Any] = {"heap": heap_settings.mode()}
    faults0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for name, fn in (("forward_ms", forward), ("forward_backward_ms", forward_backward)):
        fn()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        out[name] = 1e3 * statistics.median(times)
    out["page_faults_per_pass"] = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults0) / (2 * (repeats + 1))
    return out


def run(quick: bool = False, rounds: int = 3, repeats: int = 20, batch: int = 256, n_points: int = 256) -> dict[str, Any]:
    if quick:
        rounds, repeats, batch = 1, 3, 64
    ctx = mp.get_context("spawn")
    per_heap: dict[str, list[dict[str, Any]]] = {h: [] for h in HEAPS}
    for _ in range(rounds):
        for heap in HEAPS:
            with ctx.Pool(1) as pool:
                per_heap[heap].append(pool.apply(one_round, (heap, batch, n_points, repeats)))
    summary = {h: {k: statistics.median(r[k] for r in rs) for k in ("forward_ms", "forward_backward_ms", "page_faults_per_pass")}
               for h, rs in per_heap.items()}
    ratios = {k: summary["default"][k] / summary["kept"][k] for k in ("forward_ms", "forward_backward_ms")}
    res = {"batch": batch, "n_points": n_points, "rounds": rounds, "repeats": repeats, "per_round": per_heap,
           "median": summary, "default_over_kept": ratios}
    res["table"] = table(res)
    return res


def table(res: dict[str, Any]) -> str:
    m = res["median"]
    lines = [f"Point-cloud extractor of the SAPIEN drawer profile, batch {res['batch']}, {res['n_points']} points, one torch "
             f"thread; medians of {res['rounds']} rounds x {res['repeats']} calls, each heap in processes of its own, by turns.", "",
             "| heap | no-grad forward, ms | forward + backward, ms | minor page faults per pass |", "| --- | --- | --- | --- |"]
    for h in HEAPS:
        lines.append(f"| {h} | {m[h]['forward_ms']:.1f} | {m[h]['forward_backward_ms']:.1f} | {m[h]['page_faults_per_pass']:.0f} |")
    r = res["default_over_kept"]
    lines.append(f"| default / kept | {r['forward_ms']:.2f}x | {r['forward_backward_ms']:.2f}x | |")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args(argv)
    res = run(args.quick, args.rounds, args.repeats)
    write_result(Path(args.out), "heap_cost", res, res["table"])
    print(res["table"])


if __name__ == "__main__":
    main()
