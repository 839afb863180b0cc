"""How the costs grow: env steps/s against the number of envs, update time against the batch size,
replay memory against the buffer size.

    python -m benchmarks.scaling [--quick] [--parts envs updates memory] [--out bench_results]

1. ``envs``: random-action env steps/s (resets included) of ``GASIL-FastDrawer-v0`` (point clouds,
   the point count of ``zoo_configs/fastdrawer_pointcloud.yml``) and of ``GASIL-OpenCabinetDrawer-v0``
   (mesh point source, 256 points, the fixed Panda) at 1, 2, 4 and 8 envs, with SB3's
   ``SubprocVecEnv`` (one process per env) and ``DummyVecEnv`` (all in this process). Every env
   runs the same number of steps, so each goes through the same resets; building the envs is not
   timed. Past ``os.cpu_count()`` workers the processes share cores and the curve flattens.
2. ``updates``: seconds per gradient step at batch 256, 512 and 1024 of GAILSAC (Method I) and
   SB3's SAC on the same env, networks and replay contents, for the state and the point-cloud
   profiles (``zoo_configs/fastdrawer.yml``, ``fastdrawer_pointcloud.yml``). A GAILSAC step is SAC's
   step on a batch relabelled by D (its compact replay decodes the batch, D's forward pass gives the
   rewards); the D update at the same batch per side is timed apart. After warm-up steps, in turn,
   over a few rounds; the fastest round is kept (the one the other jobs on the cores slowed least).
3. ``memory``: the bytes of a replay buffer's arrays (``nbytes``) for FastDrawer's point-cloud
   space at the paper's 1200 points and 8 envs, from 1e4 to the paper's 6e5 transitions: the
   compact layout (:class:`~sb3_gasil.buffers.replay.GAILCompactDictReplayBuffer`) against SB3's
   ``DictReplayBuffer`` with the space's own dtypes (float32 xyz, uint8 rgb and masks) and with
   every key float32. ``np.zeros`` commits no page until it is written, so ``nbytes`` is what a
   full buffer holds (the process's RSS would say nothing). A buffer that would not fit in the
   memory available is not allocated: its bytes are its per-transition bytes (the same at every
   size allocated) times the size, marked ``computed``. SB3's ``optimize_memory_usage`` (each
   observation once) is refused by ``DictReplayBuffer``; the compact buffer does it always. The
   compact buffer also keeps the terminal observation of every ended episode: measured on a short
   random-policy fill and given as bytes per transition beside the arrays.

Writes ``scaling.json``, ``scaling.md`` and ``scaling_envs.png``, ``scaling_updates.png``,
``scaling_memory.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from functools import partial
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from benchmarks.summary import write_result

ZOO = Path(__file__).resolve().parent.parent / "zoo_configs"
PROFILES = {"state": ZOO / "fastdrawer.yml", "pointcloud": ZOO / "fastdrawer_pointcloud.yml"}
PARTS = ("envs", "updates", "memory")
ENV_COUNTS = (1, 2, 4, 8)
BATCH_SIZES = (256, 512, 1024)
BUFFER_SIZES = (10_000, 100_000, 300_000, 600_000)
#: the paper's point count and parallel envs (zoo_configs/paper.yml)
PAPER_POINTS = 1200
PAPER_ENVS = 8
GIB = 2.0**30


def env_tasks(quick: bool) -> dict[str, tuple[str, dict[str, Any], tuple[int, ...], int]]:
    """``name -> (env id, env kwargs, env counts, steps per env)``; the SAPIEN task names its robot, whatever
    the default. Quick: FastDrawer at 1 and 2 envs, the SAPIEN task at 1 (its worker processes take seconds to start)."""
    from sb3_gasil.experiments.zoo import ExperimentConfig

    fast = ExperimentConfig.from_yaml(PROFILES["pointcloud"])
    return {
        "fastdrawer": (fast.env_id, dict(fast.env_kwargs), ENV_COUNTS[:2] if quick else ENV_COUNTS, 120 if quick else 1000),
        "sapien_drawer": ("GASIL-OpenCabinetDrawer-v0", dict(source="mesh", n_points=256, robot="panda_fixed",
                                                                sampling="area"),
                          ENV_COUNTS[:1] if quick else ENV_COUNTS, 10 if quick else 250),
    }


def _make_env(env_id: str, env_kwargs: dict[str, Any]) -> Any:
    """An env in a worker: one torch thread (ManiSkill computes with torch), so that workers do not contend."""
    import torch as th

    import sb3_gasil  # noqa: F401  (registers the envs)
    from sb3_gasil.envs import make

    th.set_num_threads(1)
    return make(env_id, **env_kwargs)


def env_steps_per_second(env_id: str, env_kwargs: dict[str, Any], n_envs: int, vec: str, steps_per_env: int,
                         seed: int = 0) -> float:
    """Random-action env steps/s of ``n_envs`` envs in a ``vec`` ("subproc" or "dummy") VecEnv, resets included."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cls = {"subproc": SubprocVecEnv, "dummy": DummyVecEnv}[vec]
    venv = cls([partial(_make_env, env_id, env_kwargs)] * n_envs)
    try:
        venv.seed(seed)
        venv.reset()
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1, 1, (steps_per_env + 1, n_envs, *venv.action_space.shape)).astype(np.float32)
        venv.step(actions[0])  # the first step of a worker pays for lazy set-up
        t0 = time.perf_counter()
        for a in actions[1:]:
            venv.step(a)
        return n_envs * steps_per_env / (time.perf_counter() - t0)
    finally:
        venv.close()


def measure_envs(quick: bool) -> dict[str, Any]:
    out: dict[str, Any] = {"cpu_count": os.cpu_count(),
                           "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
                           "tasks": {}}
    for name, (env_id, kwargs, counts, steps) in env_tasks(quick).items():
        rates = {vec: [env_steps_per_second(env_id, kwargs, n, vec, steps) for n in counts] for vec in ("subproc", "dummy")}
        out["tasks"][name] = {"env_id": env_id, "env_kwargs": kwargs, "env_counts": list(counts), "steps_per_env": steps,
                              "steps_per_s": rates, "subproc_speedup_max_over_1": rates["subproc"][-1] / rates["subproc"][0]}
    return out


def _update_models(profile: str, learning_starts: int, seed: int = 0) -> tuple[Any, Any]:
    """GAILSAC (Method I) and SB3's SAC on the profile's env and networks, replay buffers filled alike."""
    from stable_baselines3 import SAC

    from sb3_gasil.experiments.zoo import ExperimentConfig

    config = ExperimentConfig.from_yaml(PROFILES[profile]).with_method("I")
    config = config.with_hyperparams(learning_starts=learning_starts, buffer_size=4 * learning_starts,
                                     prefill_replay_with_demos=False)
    demos = config.record_demos(seed=seed, episodes_per_instance=1)
    gail = config.build_model(seed, demos, verbose=0)
    h = config.hyperparams
    sac = SAC(config.policy, config.make_train_venv(seed), learning_starts=learning_starts,
              buffer_size=4 * learning_starts, policy_kwargs=h.get("policy_kwargs"), gamma=h.get("gamma", 0.95),
              tau=h.get("tau", 0.005), seed=seed)
    for model in (gail, sac):
        model.learn(learning_starts)  # random actions only: every buffer holds learning_starts transitions
    # B_G is kept between the timed D phases (a phase empties it otherwise).
    gail.adversary.generated_buffer.clear = lambda: None
    return gail, sac


def update_times(profile: str, batches: Sequence[int], steps: int, rounds: int, warm: int) -> dict[str, Any]:
    """Seconds per gradient step of GAILSAC's SAC step, SB3's SAC step and GAILSAC's D update, per batch size."""
    from stable_baselines3 import SAC

    gail, sac = _update_models(profile, max(batches) + 64)

    def disc(n: int, batch: int) -> None:
        gail.adversary.batch_size = batch
        gail.adversary.n_updates = n
        gail.adversary.train(gail.num_timesteps)

    timed = {"gailsac": lambda n, b: SAC.train(gail, n, b), "sac": lambda n, b: sac.train(n, b), "disc": disc}
    series: dict[str, list[float]] = {k: [] for k in timed}
    for batch in batches:
        for fn in timed.values():
            fn(warm, batch)
        best = {k: float("inf") for k in timed}
        for _ in range(rounds):  # in turn, so that a load on the cores falls on all three alike
            for k, fn in timed.items():
                t0 = time.perf_counter()
                fn(steps, batch)
                best[k] = min(best[k], (time.perf_counter() - t0) / steps)
        for k in series:
            series[k].append(best[k])
    return {"seconds_per_step": series, "gailsac_over_sac": [g / s for g, s in zip(series["gailsac"], series["sac"])]}


def measure_updates(quick: bool) -> dict[str, Any]:
    import torch as th

    th.set_num_threads(1)
    batches = (32, 64) if quick else BATCH_SIZES
    steps, rounds, warm = (2, 1, 1) if quick else (8, 3, 2)
    return {"batch_sizes": list(batches), "steps_per_round": steps, "rounds": rounds,
            "torch_threads": th.get_num_threads(),
            "profiles": {p: update_times(p, batches, steps, rounds, warm) for p in PROFILES}}


def measure_memory(quick: bool, n_points: int = PAPER_POINTS, n_envs: int = PAPER_ENVS) -> dict[str, Any]:
    import gymnasium as gym
    from gymnasium import spaces
    from stable_baselines3.common.buffers import DictReplayBuffer

    from sb3_gasil.buffers.replay import GAILCompactDictReplayBuffer
    from sb3_gasil.common.guards import available_memory, replay_nbytes

    env = gym.make("GASIL-FastDrawer-v0", obs_mode="pointcloud", n_points=n_points)
    space, action_space = env.observation_space, env.action_space
    float_space = spaces.Dict({k: spaces.Box(-np.inf, np.inf, s.shape, np.float32) for k, s in space.spaces.items()})
    layouts = {
        "compact": lambda size: GAILCompactDictReplayBuffer(size, space, action_space, device="cpu", n_envs=n_envs),
        "sb3_native": lambda size: DictReplayBuffer(size, space, action_space, device="cpu", n_envs=n_envs),
        "sb3_float32": lambda size: DictReplayBuffer(size, float_space, action_space, device="cpu", n_envs=n_envs),
    }
    available = available_memory() or 0
    per_transition: dict[str, float] = {}
    rows = []
    for size in BUFFER_SIZES:
        row: dict[str, Any] = {"transitions": size}
        for name, build in layouts.items():
            # Every layout holds size // n_envs slots of n_envs transitions.
            if name in per_transition and per_transition[name] * size > available:
                row[name] = {"bytes": per_transition[name] * size, "computed": True}
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # SB3 warns when a buffer exceeds the memory available
                buffer = build(size)
            nbytes = replay_nbytes(buffer)
            del buffer
            per = nbytes / size
            if name in per_transition and abs(per - per_transition[name]) > 1e-6 * per:
                raise AssertionError(f"{name}: {per} bytes per transition at {size}, {per_transition[name]} before")
            per_transition[name] = per
            row[name] = {"bytes": nbytes, "computed": False}
        rows.append(row)
    terminal = compact_terminal_bytes(space, action_space, 200 if quick else 2000, n_envs)
    big = rows[-1]
    return {"n_points": n_points, "n_envs": n_envs, "available_bytes": available, "total_bytes": _total_memory(), "rows": rows,
            "bytes_per_transition": per_transition, "compact_terminal_bytes_per_transition": terminal,
            "compact_over_sb3_native": big["compact"]["bytes"] / big["sb3_native"]["bytes"],
            "compact_over_sb3_float32": big["compact"]["bytes"] / big["sb3_float32"]["bytes"]}


def _total_memory() -> Optional[int]:
    try:
        import psutil

        return int(psutil.virtual_memory().total)
    except ImportError:
        return None


def compact_terminal_bytes(space: Any, action_space: Any, steps: int, n_envs: int, seed: int = 0) -> float:
    """Bytes per transition of the terminal observations the compact buffer keeps, random actions, 100-step episodes."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_gasil.buffers.replay import GAILCompactDictReplayBuffer
    from sb3_gasil.common.obs import obs_nbytes
    from sb3_gasil.envs import make

    n_points = space["xyz"].shape[0]
    venv = DummyVecEnv([partial(make, "GASIL-FastDrawer-v0", obs_mode="pointcloud", n_points=n_points)] * n_envs)
    venv.seed(seed)
    buffer = GAILCompactDictReplayBuffer((steps + 1) * n_envs, space, action_space, device="cpu", n_envs=n_envs)
    rng = np.random.default_rng(seed)
    obs = venv.reset()
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (n_envs, *action_space.shape)).astype(np.float32)
        nxt, rewards, dones, infos = venv.step(actions)
        real_next = {k: v.copy() for k, v in nxt.items()}
        for i in np.flatnonzero(dones):
            for k in real_next:
                real_next[k][i] = infos[i]["terminal_observation"][k]
        buffer.add(obs, real_next, actions, rewards, dones, infos)
        obs = nxt
    return sum(obs_nbytes(t) for t in buffer.terminal_next.values()) / (steps * n_envs)


def run(quick: bool = False, parts: Sequence[str] = PARTS, out: Optional[Path] = None) -> dict[str, Any]:
    """The parts asked for; with ``out``, their json, markdown and plots are written there."""
    result: dict[str, Any] = {"quick": quick}
    for part, fn in (("envs", measure_envs), ("updates", measure_updates), ("memory", measure_memory)):
        if part in parts:
            start = _load_average()
            result[part] = fn(quick)
            # The cores are shared: the load that other jobs put on them says how far to trust the figures.
            result[part]["load_average_1min"] = [start, _load_average()]
    if out is not None:
        write(result, Path(out))
    return result


def _load_average() -> Optional[float]:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


# --- output ------------------------------------------------------------------------------------
def markdown(result: dict[str, Any]) -> str:
    lines = [f"# Scaling{' (quick: tiny sizes, figures not meaningful)' if result['quick'] else ''}", ""]
    e = result.get("envs")
    if e:
        counts = sorted({n for t in e["tasks"].values() for n in t["env_counts"]})
        lines += [f"## Env steps/s against the number of envs ({e['cpu_count']} cores, {e['cpus_usable']} usable; "
                  f"random actions, resets included; {_load_label(e)})", "",
                  "| task | VecEnv | " + " | ".join(f"{n} envs" for n in counts) + " |",
                  "|" + " --- |" * (len(counts) + 2)]
        for t in e["tasks"].values():
            for vec in ("subproc", "dummy"):
                rate = dict(zip(t["env_counts"], t["steps_per_s"][vec]))
                cells = " | ".join(f"{rate[n]:,.0f}" if n in rate else "" for n in counts)
                lines.append(f"| {t['env_id']} {_env_label(t['env_kwargs'])} | {vec} | {cells} |")
        lines.append("")
    u = result.get("updates")
    if u:
        lines += [f"## Milliseconds per gradient step against the batch size (one torch thread; fastest of "
                  f"{u['rounds']} rounds of {u['steps_per_round']} steps; {_load_label(u)})", "",
                  "| profile | what | " + " | ".join(f"batch {b}" for b in u["batch_sizes"]) + " |",
                  "|" + " --- |" * (len(u["batch_sizes"]) + 2)]
        labels = {"gailsac": "GAILSAC (Method I) SAC step, relabelled batch", "sac": "SB3 SAC step",
                  "disc": "GAILSAC D update (batch per side)"}
        for profile, p in u["profiles"].items():
            for k, label in labels.items():
                lines.append(f"| {profile} | {label} | " + " | ".join(f"{1e3 * s:.1f}" for s in p["seconds_per_step"][k]) + " |")
            lines.append(f"| {profile} | GAILSAC / SAC | " + " | ".join(f"{r:.2f}" for r in p["gailsac_over_sac"]) + " |")
        lines.append("")
    m = result.get("memory")
    if m:
        total = f" of {m['total_bytes'] / GIB:.1f}" if m.get("total_bytes") else ""
        lines += [f"## Replay memory against the buffer size ({m['n_points']} points, {m['n_envs']} envs; "
                  f"{m['available_bytes'] / GIB:.1f} GiB available{total})", "",
                  "| transitions | compact | SB3 DictReplayBuffer, the space's dtypes | SB3 DictReplayBuffer, float32 |",
                  "| --- | --- | --- | --- |"]
        for row in m["rows"]:
            cells = [f"{row[k]['bytes'] / GIB:.2f} GiB" + (" (computed)" if row[k]["computed"] else "")
                     for k in ("compact", "sb3_native", "sb3_float32")]
            lines.append(f"| {row['transitions']:,} | " + " | ".join(cells) + " |")
        per = m["bytes_per_transition"]
        lines += ["", f"Bytes per transition: compact {per['compact']:,.0f} (+ {m['compact_terminal_bytes_per_transition']:,.0f} "
                  f"of kept terminal observations, random policy, 100-step episodes), SB3 {per['sb3_native']:,.0f} "
                  f"(float32: {per['sb3_float32']:,.0f}). \"computed\": not allocated, since it would not fit in the memory "
                  "available; per-transition bytes times the size.", ""]
    return "\n".join(lines)


def _load_label(part: dict[str, Any]) -> str:
    start, end = part.get("load_average_1min") or (None, None)
    return "load average unknown" if start is None else f"load average {start:.1f} at the start, {end:.1f} at the end"


def _env_label(kwargs: dict[str, Any]) -> str:
    return "(" + ", ".join(f"{k}={v}" for k, v in kwargs.items()) + ")"


def _log2_panel(ax: Any, ticks: list[int], xlabel: str, ylabel: str, title: str, title_size: int) -> None:
    """A panel over powers of two (env counts, batch sizes), from 0 up, with a legend."""
    ax.set_xscale("log", base=2)
    ax.set_xticks(ticks, [str(n) for n in ticks])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=title_size)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot(result: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    e = result.get("envs")
    if e:
        fig, axes = plt.subplots(1, len(e["tasks"]), figsize=(5 * len(e["tasks"]), 3.8), squeeze=False)
        for ax, t in zip(axes[0], e["tasks"].values()):
            for vec, style in (("subproc", "o-"), ("dummy", "s--")):
                ax.plot(t["env_counts"], t["steps_per_s"][vec], style, label=f"{vec.capitalize()}VecEnv")
            ax.axvline(e["cpu_count"], color="grey", lw=0.8, ls=":", label=f"{e['cpu_count']} cores")
            _log2_panel(ax, t["env_counts"], "envs", "env steps/s", f"{t['env_id']}\n{_env_label(t['env_kwargs'])}", 8)
        paths.append(_save(fig, out / "scaling_envs.png"))
    u = result.get("updates")
    if u:
        fig, axes = plt.subplots(1, len(u["profiles"]), figsize=(5 * len(u["profiles"]), 3.8), squeeze=False)
        for ax, (profile, p) in zip(axes[0], u["profiles"].items()):
            for k, label, style in (("gailsac", "GAILSAC (I) SAC step", "o-"), ("sac", "SB3 SAC step", "s--"),
                                    ("disc", "GAILSAC D update", "^:")):
                ax.plot(u["batch_sizes"], [1e3 * s for s in p["seconds_per_step"][k]], style, label=label)
            _log2_panel(ax, u["batch_sizes"], "batch size", "ms per gradient step",
                        f"{profile} profile ({PROFILES[profile].name})", 9)
        paths.append(_save(fig, out / "scaling_updates.png"))
    m = result.get("memory")
    if m:
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
        sizes = [r["transitions"] for r in m["rows"]]
        for k, label in (("compact", "compact (sb3_gasil)"), ("sb3_native", "SB3 DictReplayBuffer"),
                         ("sb3_float32", "SB3 DictReplayBuffer, float32")):
            gib = [r[k]["bytes"] / GIB for r in m["rows"]]
            line, = ax.plot(sizes, gib, "-", label=label)
            for s, g, r in zip(sizes, gib, m["rows"]):
                ax.plot(s, g, "o", color=line.get_color(), mfc="none" if r[k]["computed"] else line.get_color())
        ax.axhline(m["available_bytes"] / GIB, color="grey", lw=0.8, ls=":", label="memory available")
        ax.set_xlabel("replay buffer size (transitions)")
        ax.set_ylabel("GiB (hollow: computed, not allocated)")
        ax.set_title(f"replay arrays, {m['n_points']} points, {m['n_envs']} envs", fontsize=9)
        ax.legend(fontsize=7)
        paths.append(_save(fig, out / "scaling_memory.png"))
    return paths


def write(result: dict[str, Any], out: Path) -> None:
    write_result(out, "scaling", result, markdown(result))
    plot(result, out)


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="tiny sizes (a smoke test)")
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS))
    parser.add_argument("--out", default="bench_results")
    args = parser.parse_args(argv)
    result = run(args.quick, args.parts, Path(args.out))
    print(markdown(result))


if __name__ == "__main__":
    main()
