"""One summary of ``make bench``: every row a figure measured side by side in one run, against its goal.

``summary.json`` holds the machine (CPU model, cores, GPU), the library versions, the git commit and
the rows; ``summary.md`` is the same as a table (docs/results/benchmarks.md quotes it).
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any, Callable, Optional

#: The K+2 backbone's FLOP bound for the gathered form. The naive form runs all K + 2 PointNets
#: (K parts, the rest, all points) on all N points: (K + 2) N point-passes. Gathered, each point
#: passes the all-points PointNet and the one of the group it belongs to (the K parts and the rest
#: partition the cloud): N + N = 2N. Bound: (K + 2) N / 2N = 2.0 for K = 2, on the PointNet work,
#: which is nearly all of it. (The naive form also multiplies by masks, so a measured ratio can
#: sit slightly above the bound.) The bound holds for the forward; the gathered form's backward runs on
#: each sample's arg-max points only (``torch_layers._PointNetMax``), so forward + backward now measures
#: well above it.
BACKBONE_BOUND = 2.0


#: the repository's root (a committed result names its files relative to it)
REPO_ROOT = Path(__file__).resolve().parents[1]


def shown_path(path: Any, label: str, keep: int = 1) -> str:
    """``path`` as a committed result records it: relative to the repository where the file lies inside it, else
    ``<label>/`` and its last ``keep`` parts (an entry of a demo cache, a file of a demo directory given on the
    command line), so that no machine's own directories reach a committed file."""
    resolved = Path(path).resolve()
    try:
        return str(resolved.relative_to(REPO_ROOT))
    except ValueError:
        return "/".join([f"<{label}>", *resolved.parts[-keep:]])


def write_result(out: Path, stem: str, result: Any, md: str) -> None:
    """``<out>/<stem>.json`` (the result) and ``<out>/<stem>.md`` (its table), ``out`` made if need be."""
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.json").write_text(json.dumps(result, indent=1))
    (out / f"{stem}.md").write_text(md if md.endswith("\n") else md + "\n")


def machine() -> dict[str, Any]:
    import numpy as np
    import stable_baselines3
    import torch as th

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {"python": platform.python_version(), "torch": th.__version__, "numpy": np.__version__,
                "stable_baselines3": stable_baselines3.__version__}
    for name in ("gymnasium", "mani_skill", "sapien"):
        try:
            versions[name] = __import__(name).__version__
        except Exception:  # noqa: BLE001  (a package that is absent or broken is reported as such)
            versions[name] = None
    from sb3_gasil.common import heap
    from sb3_gasil.experiments.zoo import git_commit

    return {"heap": heap.mode(), "cpu": cpu, "cores": os.cpu_count(), "torch_threads": th.get_num_threads(), "gpu": th.cuda.get_device_name(0) if th.cuda.is_available() else None,
            "versions": versions, "git_commit": git_commit(), "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def _row(name: str, value: Optional[float], goal: str, check: Optional[Callable[[float], bool]], detail: str) -> dict:
    met = None if value is None or check is None else bool(check(value))
    return {"row": name, "value": value, "goal": goal, "met": met, "detail": detail}


def rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The summary's rows from the benchmarks' results (whichever of them ran)."""
    out = []
    g = results.get("gail_overhead")
    if g:
        d = g["state_official_disc_off"]
        out.append(_row("GAILSAC with D off (n_disc_updates=0, env reward) / SAC, state, official cadence",
                        d["gailsac_over_sac"], ">= 0.95", lambda v: v >= 0.95,
                        f"{d['gailsac_steps_per_s']:.0f} / {d['sac_steps_per_s']:.0f} env steps/s{_spread(d)}"))
        for key, label in (("state_official", "state"), ("pointcloud_quick_official", "128-point clouds, width 32")):
            r = g[key]
            out.append(_row(f"GAILSAC / SAC, official cadence, {label}", r["gailsac_over_sac"], ">= 0.85",
                            lambda v: v >= 0.85, f"{r['gailsac_steps_per_s']:.1f} / {r['sac_steps_per_s']:.1f} env steps/s"
                            f"{_spread(r)}"))
        for key, label in (("state_dense", "state"), ("pointcloud_quick_dense", "128-point clouds, width 32")):
            r = g[key]
            out.append(_row(f"GAILSAC / SAC, dense cadence (2 updates per vec step, D every iteration), {label}",
                            r["gailsac_over_sac"], "report", None,
                            f"{r['gailsac_steps_per_s']:.1f} / {r['sac_steps_per_s']:.1f} env steps/s{_spread(r)}"))
    m = results.get("memory_flat")
    if m:
        for case, g in m["growth"].items():
            out.append(_row(f"resident memory growth from 25% to 100% of a point-cloud GAILSAC run, {case}", g["growth"],
                            "< 0.10", lambda v: v < 0.10,
                            f"{g['rss_25_mb']:.0f} -> {g['rss_100_mb']:.0f} MB, of it replay rows {g['replay_rows_mb']:.0f} MB"))
    e = results.get("extractor_speed")
    if e:
        out.append(_row(f"gathered / naive backbone speed, fwd+bwd, batch {e['batch']}, {e['n_points']} points, K = {e['K']}, "
                        "as a share of the FLOP bound", e["speedup"] / BACKBONE_BOUND, ">= 0.95 (and max diff <= 1e-5)",
                        lambda v, e=e: v >= 0.95 and e["max_abs_diff"] <= 1e-5,
                        f"{e['speedup']:.2f}x of a {BACKBONE_BOUND}x bound; max diff {e['max_abs_diff']:.1e}"))
    s = results.get("storage_bytes")
    if s:
        r = s["random_policy"]
        out.append(_row("compact / SB3 float32 replay bytes per transition", r["ratio"], "<= 0.15", lambda v: v <= 0.15,
                        f"{r['bytes_per_transition_compact']:.0f} / {r['bytes_per_transition_sb3_float32']:.0f} B"))
    v = results.get("env_speed")
    if v:
        out.append(_row("GASIL-FastDrawer-v0 env steps/s, 1200-point clouds, one process", v["pointcloud_1200_steps_per_s"],
                        ">= 3000", lambda x: x >= 3000, f"128 points {v['pointcloud_128_steps_per_s']:.0f}, "
                        f"state {v['state_steps_per_s']:.0f}"))
    m = results.get("maniskill_tasks")
    if m:
        for task, r in m.items():
            sps = r.get("steps_per_s", {})
            out.append(_row(f"{task} env steps/s, mesh source, {r.get('robot', 'panda_fixed')}", sps.get("mesh"), "report", None,
                            f"no obs {sps.get('no_obs', float('nan')):.0f}, camera {sps.get('camera', float('nan')):.1f}"))
    k = results.get("cadence")
    if k:
        for cad in ("profile", "official"):
            rs = [r for r in k["runs"] if r["cadence"] == cad]
            if not rs:
                continue
            reached = [r for r in rs if r["steps_to_threshold"] is not None]
            steps = float(sum(r["steps_to_threshold"] for r in reached) / len(reached)) if reached else None
            secs = f"{sum(r['seconds_to_threshold'] for r in reached) / len(reached):.0f} s" if reached else "not reached"
            out.append(_row(f"env steps to 0.5 held-out success, Method I, {k['config']}, {cad} cadence "
                            f"(1/{1 / rs[0]['updates_per_env_step']:.0f} SAC updates per env step)", steps, "report", None,
                            f"{len(reached)}/{len(rs)} seeds within {k['steps']} steps; training time to it: {secs}; "
                            f"final held-out det {sum(r['heldout_det'] for r in rs) / len(rs):.2f}"))
    out += _scaling_rows(results.get("scaling") or {})
    cs = results.get("compile_speed")
    if cs:
        for profile, r in cs["profiles"].items():
            sac, disc, learn = r["sac_updates_per_s"], r["disc_updates_per_s"], r["learn_env_steps_per_s"]
            out.append(_row(f"compile=True / eager SAC updates/s, {profile} profile, batch {r['batch_size']}",
                            r["compiled_over_eager_sac"], "report", None,
                            f"SAC {sac['eager']:.1f} / {sac['compiled']:.1f}, D {disc['eager']:.1f} / {disc['compiled']:.1f} "
                            f"updates/s, learn {learn['eager']:.0f} / {learn['compiled']:.0f} env steps/s (eager / compiled); "
                            f"compiling took {r['compile_seconds']:.0f} s"))
    hc = results.get("heap_cost")
    if hc:
        med = hc["median"]
        out.append(_row(f"default / kept heap, point-cloud extractor forward + backward time, SAPIEN drawer profile, "
                        f"batch {hc['batch']}, {hc['n_points']} points", hc["default_over_kept"]["forward_backward_ms"],
                        "report", None,
                        f"{med['default']['forward_backward_ms']:.1f} / {med['kept']['forward_backward_ms']:.1f} ms; no-grad forward "
                        f"{med['default']['forward_ms']:.1f} / {med['kept']['forward_ms']:.1f} ms; page faults per pass "
                        f"{med['default']['page_faults_per_pass']:.0f} / {med['kept']['page_faults_per_pass']:.0f}"))
    t = results.get("training_share")
    if t:
        for r in t["runs"]:
            sh = r["profile"]["share"]
            rand = r.get("random_pooled_steps_per_s") or sum(r["random_steps_per_s"]) / len(r["random_steps_per_s"])
            out.append(_row(f"GAILSAC ({r['method']}) / random-action env steps/s, {r['task']}, {r['source']} source, "
                            f"{r['n_points']} points, {r['robot']}, official cadence, width-32 nets on the CPU, "
                            f"{r.get('torch_threads', 1)} torch thread(s), {r.get('encoder', 'separate')} encoder(s), "
                            f"{r.get('heap', 'default')} heap",
                            r["share"], f">= {t['goal']}", lambda v, g=t["goal"]: v >= g,
                            f"{r['gailsac_steps_per_s']:.0f} / {rand:.0f} env steps/s (8 envs, one process); of training's "
                            f"time: SAC update {100 * sh['SAC update']:.0f}%, env step {100 * (sh['env step'] + sh['point-cloud wrapper']):.0f}%, "
                            f"relabelling {100 * sh['reward relabelling']:.0f}%" + _wrapper_detail(r)))
        out += _heap_rows(t["runs"])
    se = results.get("shared_encoder")
    if se:
        for r in se["runs"]:
            out.append(_row(f"SAC update time, separate / shared critic encoder, {r['profile']}, batch {r['batch_size']}, "
                            f"width {r['width']}", r["ratio"], f">= {r['goal']}", lambda v, g=r["goal"]: v >= g,
                            f"{r['separate_ms_per_update']:.1f} / {r['shared_ms_per_update']:.1f} ms per update; "
                            f"{r['rounds']} rounds by turns, each {min(r['ratio_per_round']):.2f}-{max(r['ratio_per_round']):.2f}"))
            if r.get("shared_next_from_target_ms_per_update") is not None:
                out.append(_row(f"SAC update time, shared / shared with the next action from the target encoder, "
                                f"{r['profile']}, batch {r['batch_size']}", r["shared_over_next_from_target"], "report", None,
                                f"{r['shared_ms_per_update']:.1f} / {r['shared_next_from_target_ms_per_update']:.1f} ms per update; "
                                f"separate / it {r['separate_over_next_from_target']:.2f}"))
            if r.get("shared_online_next_ms_per_update") is not None:
                out.append(_row(f"SAC update time, shared / shared with the target Q on the online encoder, "
                                f"{r['profile']}, batch {r['batch_size']}", r["shared_over_online_next"], "report", None,
                                f"{r['shared_ms_per_update']:.1f} / {r['shared_online_next_ms_per_update']:.1f} ms per update; "
                                f"separate / it {r['separate_over_online_next']:.2f}"))
    w = results.get("wrapper_cost")
    if w:
        for r in w["rows"]:
            ms = r["ms"]
            out.append(_row(f"point-cloud wrapper / env step, {r['task']}, mesh source, {r['n_points']} points, "
                            f"{r['robot']}", r["share"], f"<= {w['goal']}", lambda v, g=w["goal"]: v <= g,
                            f"{ms['direct']:.2f} of {ms['step']:.2f} ms; with ManiSkill's batched poses "
                            f"{ms['maniskill']:.2f} ms ({r['saving']:.1f}x), {100 * r['share_before']:.0f}% of a step"))
    c = results.get("checkpoint_cost")
    if c:
        out.append(_row(f"checkpoint write seconds, {c['transitions']}-transition point-cloud replay", c["save_seconds"],
                        "report", None, f"load {c['load_seconds']} s, {c['total_mib']} MiB"))
    return out


def _heap_rows(runs: list[dict[str, Any]]) -> list[dict]:
    """Kept / default heap, for each task, encoder layout and thread count timed with both."""
    by_key: dict[tuple, dict[str, dict[str, Any]]] = {}
    for r in runs:
        by_key.setdefault((r["task"], r.get("encoder", "separate"), r.get("torch_threads", 1)), {})[r.get("heap", "default")] = r
    out = []
    for (task, encoder, threads), pair in by_key.items():
        if set(pair) != {"default", "kept"}:
            continue
        d, k = pair["default"], pair["kept"]
        sac = [x["profile"]["seconds"]["SAC update"] / max(1, x["profile"]["sac_updates"]) for x in (d, k)]
        out.append(_row(f"kept / default heap, GAILSAC env steps/s, {task}, {encoder} encoder(s), {threads} torch thread(s)",
                        k["gailsac_steps_per_s"] / d["gailsac_steps_per_s"], "report", None,
                        f"share {d['share']:.2f} -> {k['share']:.2f}; SAC update {1e3 * sac[0]:.0f} -> {1e3 * sac[1]:.0f} ms "
                        "(each heap in a process of its own, one after the other)"))
    return out


def _wrapper_detail(r: dict[str, Any]) -> str:
    """``; point-cloud wrapper 0.8 ms per env step (5% of random actions)`` where it was clocked."""
    wr = r.get("wrapper_in_random_actions")
    if not wr:
        return ""
    return (f"; point-cloud wrapper {wr['ms_per_env_step']:.2f} ms per env step "
            f"({100 * wr['share_of_random_actions']:.0f}% of random actions)")


def _spread(r: dict[str, Any]) -> str:
    """``; rounds 0.91-0.97`` when a GAILSAC / SAC pair was timed by turns in rounds."""
    ratios = r.get("round_ratios")
    return f"; {len(ratios)} rounds by turns, each {min(ratios):.2f}-{max(ratios):.2f}" if ratios else ""


def _scaling_rows(s: dict[str, Any]) -> list[dict[str, Any]]:
    """The rows of ``benchmarks.scaling``: envs, updates and memory, whichever parts ran."""
    out = []
    e = s.get("envs")
    if e:
        for t in e["tasks"].values():
            rates, counts = t["steps_per_s"], t["env_counts"]
            out.append(_row(f"{t['env_id']} env steps/s, SubprocVecEnv {counts[-1]} envs / 1 env "
                            f"({e['cpu_count']} cores)", t["subproc_speedup_max_over_1"], "report", None,
                            f"at {', '.join(map(str, counts))} envs: subproc "
                            + ", ".join(f"{r:,.0f}" for r in rates["subproc"])
                            + "; dummy " + ", ".join(f"{r:,.0f}" for r in rates["dummy"])))
    u = s.get("updates")
    if u:
        batches = u["batch_sizes"]
        for profile, p in u["profiles"].items():
            ms = {k: ", ".join(f"{1e3 * v:.1f}" for v in vals) for k, vals in p["seconds_per_step"].items()}
            out.append(_row(f"GAILSAC (I) / SAC seconds per gradient step, batch {batches[-1]}, {profile} profile",
                            p["gailsac_over_sac"][-1], "report", None,
                            f"ms per step at batch {', '.join(map(str, batches))}: GAILSAC {ms['gailsac']}; "
                            f"SAC {ms['sac']}; D update {ms['disc']}"))
    m = s.get("memory")
    if m:
        big = m["rows"][-1]
        gib = {k: f"{big[k]['bytes'] / 2**30:.1f} GiB" + (" (computed: would not fit)" if big[k]["computed"] else "")
               for k in ("compact", "sb3_native", "sb3_float32")}
        out.append(_row(f"replay GiB at {big['transitions']:,} transitions, {m['n_points']} points, "
                        "compact / SB3 DictReplayBuffer", m["compact_over_sb3_native"], "report", None,
                        f"compact {gib['compact']}, SB3 {gib['sb3_native']}, SB3 float32 {gib['sb3_float32']}"))
    return out


def _fmt(value: Optional[float]) -> str:
    if value is None:
        return ""
    return f"{value:.3f}" if abs(value) < 10 else f"{value:,.0f}"


def write(out: Path, results: dict[str, Any], quick: bool, ran: Optional[dict[str, dict]] = None) -> dict[str, Any]:
    """``summary.{json,md}`` in ``out``; ``ran``: per benchmark, the commit and date it ran at (``kept``: an earlier run's)."""
    summary = {"quick": quick, "machine": machine(), "rows": rows(results), "benchmarks": ran or {}}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    mach = summary["machine"]
    lines = [f"# Benchmark summary{' (bench-quick: tiny sizes, figures not meaningful)' if quick else ''}", "",
             f"{mach['cpu']}, {mach['cores']} cores, GPU: {mach['gpu'] or 'none'}; heap {mach.get('heap', 'default')}; "
             f"commit {mach['git_commit']}; {mach['date']}; " + ", ".join(f"{k} {v}" for k, v in mach["versions"].items()), "",
             "| row | value | goal | met | detail |", "| --- | --- | --- | --- | --- |"]
    kept = {n: r for n, r in (ran or {}).items() if r.get("kept")}
    if kept:
        lines[4:4] = ["Kept from earlier runs (`run_all --only` reran the others): " + "; ".join(
            f"{n} (commit {str(r.get('commit'))[:10]}, {r.get('date')})" for n, r in kept.items()), ""]
    for r in summary["rows"]:
        met = "" if r["met"] is None else ("yes" if r["met"] else "no")
        lines.append(f"| {r['row']} | {_fmt(r['value'])} | {r['goal']} | {met} | {r['detail']} |")
    pb = results.get("profile_breakdown")
    if pb:
        steps = ", ".join(f"{r['profile']} {r['cadence']}: {r['steps']}" for r in pb["runs"])
        lines += ["", "## Where the time goes", "",
                  f"Wall time per part of one training run per profile and cadence (`benchmarks/profile_breakdown.py`; "
                  f"env steps timed after a 1,000-step warm-up: {steps}; stacked bars in `profile_breakdown.png`).", "",
                  pb["table"]]
    t = results.get("training_share")
    if t:
        lines += ["", "## Training beside the env, SAPIEN tasks", "",
                  f"`benchmarks/training_share.py` on `{t['config']}`'s settings, {t['steps']} env steps of training per "
                  f"layout, in {t.get('rounds', 1)} round(s) by turns with random actions (as many random env steps in all "
                  "as twice that); the parts as above (`training_share.png`).", "",
                  t["table"]]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return summary
