"""Forward + backward time of the K+2 PointNet backbone: gathered per part vs the naive form.

Batch 256, 1200 points, K = 2 (the issue's setting); also reports the fp32 difference of the outputs.
"""

from __future__ import annotations

import time

import torch as th

from sb3_gasil.common.spaces import PointCloudLayout
from sb3_gasil.policies.torch_layers import PointCloudBackbone


def _obs(batch: int, n: int, seed: int = 0) -> dict[str, th.Tensor]:
    g = th.Generator().manual_seed(seed)
    mask = th.zeros(batch, n, 2, dtype=th.uint8)
    mask[:, : n // 4, 0] = 1  # target link: 25% of the points
    mask[:, n // 4 : n // 4 + n // 10, 1] = 1  # handle: 10%
    perm = th.randperm(n, generator=g)
    return {
        "xyz": th.randn(batch, n, 3, generator=g),
        "rgb": th.randint(0, 256, (batch, n, 3), generator=g).to(th.uint8),
        "mask": mask[:, perm],
        "state": th.randn(batch, 7, generator=g),
    }


def _time_in_turn(fns: dict, repeats: int) -> dict:
    """Median seconds of each function, the functions called in turn (order reversed every other round), so that
    a load on shared cores that changes during the run falls on all of them alike."""
    import statistics

    for fn in fns.values():
        fn()  # warm-up
    seconds: dict = {name: [] for name in fns}
    for r in range(repeats):
        for name in (list(fns) if r % 2 == 0 else list(fns)[::-1]):
            t0 = time.perf_counter()
            fns[name]()
            seconds[name].append(time.perf_counter() - t0)
    return {name: statistics.median(s) for name, s in seconds.items()}


def run(quick: bool = False, batch: int = 256, n_points: int = 1200, width: int = 192, extra_dim: int = 4) -> dict:
    if quick:  # a smoke test of the harness: small enough for the default test run
        batch, n_points, width = 32, 300, 48
    th.manual_seed(0)
    net = PointCloudBackbone(PointCloudLayout(n_points, 2, 7), extra_dim=extra_dim, width=width)
    obs = _obs(batch, n_points)
    extra = th.randn(batch, extra_dim)
    repeats = 1 if quick else 4

    def step(forward):
        def go():
            net.zero_grad()
            forward(obs, extra).sum().backward()

        return go

    timed = _time_in_turn({"fast": step(net.forward), "naive": step(net.forward_naive)}, repeats)
    fast, naive = timed["fast"], timed["naive"]
    with th.no_grad():
        diff = float((net(obs, extra) - net.forward_naive(obs, extra)).abs().max())
    return {
        "batch": batch, "n_points": n_points, "width": width, "K": 2,
        "gathered_s": fast, "naive_s": naive, "speedup": naive / fast, "max_abs_diff": diff,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
