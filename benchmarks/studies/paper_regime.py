"""Methods I-V in the paper's regime: the authors' cadence, demo-filled expert buffers, a hard category.

The regime is ``zoo_configs/fastdrawer_paper_regime.yml`` (hard FastDrawer, state observations,
1 SAC update per 16 env steps, one D phase per >= 8 episodes, 50 demos per instance; the GAIL learner
with the config's behaviour-cloning term, ``--set bc_term.coef=0`` for the paper's method without it). Each run is
its own process with one torch thread, writes SB3's ``progress.csv`` and a ``result.json`` to
``<out>/runs/<tag>/<method>_<form>_s<seed>/`` (with the final ``model.zip``), and is skipped when its ``result.json`` exists, so
a study can be stopped and resumed. Success is measured with the deterministic *and* the
stochastic policy on every train and held-out instance.

    python -m benchmarks.studies.paper_regime --methods I II III IV V --seeds 0 1 2 3 4 \\
        --reward-forms logit neg_log_d --workers 2 --tag bc_mse300 --set bc_term.coef=300   # make bench-paper
    python -m benchmarks.studies.paper_regime --methods IV --tag mean_actions --set self_imitation_actions=mean
    python -m benchmarks.studies.paper_regime --report-only          # tables and plots from the runs on disk
    python -m benchmarks.studies.paper_regime --report-only --tag sapien_drawer_pc_tcp_novel_separate \
        --methods BC I V --reward-forms logit --runs-from sapien_drawer_pc_tcp_novel   # BC read from another tag

Outputs in ``<out>``: ``paper_regime[_<tag>].{md,json,csv}`` (a Table III layout with mean +/- std,
per-seed values and a 95% bootstrap interval of each method's difference from Method I) and plots.
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing as mp
import signal
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import yaml

from benchmarks.summary import shown_path

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "zoo_configs" / "fastdrawer_paper_regime.yml"
SPLITS = ("train", "heldout")
POLICIES = ("det", "stoch")
METHOD_ORDER = ("BC", "SACfD", "I", "II", "III", "IV", "V")
#: the baselines' rows, and the zoo ``algo`` each runs (the GAILSAC methods are ``gailsac``)
BASELINES = {"BC": "bc", "SACfD": "sacfd"}


def run_name(method: str, reward_form: str, seed: int) -> str:
    return f"{method}_{reward_form}_s{seed}"


def recorded_config(config: str) -> str:
    """A config path as a result records it: relative to the repository when the file is inside it, so that the
    record reads the same in every checkout."""
    path = Path(config).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(config)


#: the studies' overlays that moved from zoo_configs/ to benchmarks/studies/configs/ (runs recorded before name them there)
STUDY_CONFIGS = ROOT / "benchmarks" / "studies" / "configs"


def config_file(recorded: str) -> Path:
    """The config file of a recorded path: relative to the repository, or absolute. An absolute path of another
    checkout (runs recorded before :func:`recorded_config`) is read from this one's ``zoo_configs/``, and a study's
    overlay recorded in ``zoo_configs/`` from :data:`STUDY_CONFIGS`, where it moved."""
    path = Path(recorded)
    if path.is_absolute() and path.is_file():
        return path
    parts = path.parts
    inside = ROOT / Path(*parts[parts.index("zoo_configs"):]) if "zoo_configs" in parts else ROOT / path
    if inside.is_file():
        return inside
    moved = STUDY_CONFIGS / path.name
    if inside.parent == ROOT / "zoo_configs" and moved.is_file():
        return moved
    raise FileNotFoundError(f"{recorded}: no such config file, here, in {ROOT / 'zoo_configs'} or in {STUDY_CONFIGS}")


def run_settings(config: str, method: str, reward_form: str, overrides: Optional[dict[str, Any]] = None,
                 bc_updates: Optional[int] = None) -> Any:
    """The experiment config of one run: the config file, the method (a baseline runs its algorithm on Method I's
    settings), the reward form and the overrides, each override where the algorithm reads it (SACfD's own,
    ``demo_ratio`` and its ``bc_term``, in its block)."""
    from sb3_gasil.experiments.zoo import ExperimentConfig

    exp = ExperimentConfig.from_yaml(config).with_method("I" if method in BASELINES else method)
    exp = exp.replace(algo=BASELINES.get(method, "gailsac"))
    exp = exp.with_hyperparams(disc_reward_form=reward_form).with_overrides(**(overrides or {}))
    if method == "BC" and bc_updates:
        exp = exp.replace(bc={**exp.bc, "n_updates": int(bc_updates)})
    return exp


def run_one(method: str, reward_form: str, seed: int, run_dir: str, config: str = str(CONFIG),
            steps: Optional[int] = None, eval_episodes: Optional[int] = None,
            overrides: Optional[dict[str, Any]] = None, demos_per_instance: Optional[int] = None,
            diagnostics: bool = False, bc_updates: Optional[int] = None,
            validation_demos: int = 0, demo_cache: Optional[str] = None) -> dict[str, Any]:
    """Train one method on the regime's config and evaluate it; writes ``result.json`` into ``run_dir``.

    With ``diagnostics`` a GAIL run also logs :mod:`sb3_gasil.adversarial.diagnostics`' ``diag/*`` every 2000 env steps
    (it draws no random numbers, so the run is the same as without). With ``validation_demos`` = n, n fresh
    expert episodes per instance are recorded on the held-out and on the training instances (seeds apart from
    the training demos'), and the policy's action error on each is logged 20 times over the run
    (``eval/heldout_demos_action_mse``, ``eval/train_demos_action_mse``: a validation loss, see
    :class:`~sb3_gasil.experiments.callbacks.DemoActionErrorCallback`); recorded before the model is built, they leave the
    run as it would be without them. With ``demo_cache`` (a directory) the training demos are read from a
    :class:`~sb3_gasil.data.cache.DemoCache` there when an earlier run recorded the same ones (every method of
    a seed records the same), and stored there otherwise; the run is the same either way. The process keeps
    its heap (:func:`sb3_gasil.keep_heap`, as ``sb3-gasil`` does): faster on the CPU, the same numbers.
    """
    import torch as th
    from stable_baselines3.common.logger import configure

    import sb3_gasil  # noqa: F401  (registers the envs)
    from sb3_gasil.experiments.callbacks import DemoActionErrorCallback, SuccessEvalCallback
    from sb3_gasil.experiments.evaluation import evaluate_success, model_policy

    th.set_num_threads(1)
    sb3_gasil.keep_heap()
    out = Path(run_dir)
    out.mkdir(parents=True, exist_ok=True)
    exp = run_settings(config, method, reward_form, overrides, bc_updates)
    # BC's budget is gradient updates (it never steps the env); the others' env steps.
    total = int(steps or exp.budget) if method != "BC" else exp.budget
    t0 = time.time()
    demos = exp.record_demos(seed=1_000_000 + 10_000 * seed, episodes_per_instance=demos_per_instance, cache=demo_cache)
    demo_seconds = time.time() - t0
    validation: dict[str, Any] = {}
    if validation_demos:  # before the model: building it seeds the global generators afresh
        from sb3_gasil.data.demos import record_expert_demos

        for split, offset in (("heldout", 3_000_000), ("train", 4_000_000)):
            validation[split] = record_expert_demos(exp.make_env(split), int(validation_demos), split=split,
                                                    seed=offset + 10_000 * seed)
    model = exp.build_model(seed, demos, verbose=0)
    model.set_logger(configure(str(out), ["csv"]))
    heldout_env = exp.make_env("heldout")
    # Held-out success during training (deterministic, one episode per instance) for the curves.
    curve = SuccessEvalCallback(heldout_env, heldout_env.unwrapped.instance_ids("heldout"),  # type: ignore[attr-defined]
                                eval_freq=max(1, total // 10), episodes_per_instance=1)
    callbacks: list[Any] = [curve]
    callbacks += [DemoActionErrorCallback(fresh, eval_freq=max(1, total // 20), name=f"{split}_demos")
                  for split, fresh in validation.items()]
    if diagnostics and method not in BASELINES:
        from sb3_gasil.adversarial.diagnostics import AdversarialDiagnosticsCallback

        callbacks.append(AdversarialDiagnosticsCallback(freq=2000, info_keys=("open_fraction",)))
    t0 = time.time()
    model.learn(total, callback=callbacks, log_interval=500 if method == "BC" else exp.log_interval)
    train_seconds = time.time() - t0 - sum(curve.seconds)
    # Kept beside result.json for later looks at the trained policy (not committed: *.zip is ignored).
    model.save(out / "model.zip")

    episodes = int(eval_episodes or exp.eval.get("episodes_per_instance", 10))
    result: dict[str, Any] = {
        "method": method, "reward_form": reward_form, "seed": seed, "steps": total, "config": recorded_config(config),
        "overrides": overrides or {},
        # the settings the run was built from (config and overrides resolved): a rerun that finds the config
        # file changed since can be pinned back to these
        "settings": exp.to_dict()[exp.env_id],
        "diagnostics": diagnostics, "demos": len(demos), "demo_transitions": demos.n_transitions,
        "demo_file": shown_path(demos.cache_path, "demo-cache") if getattr(demos, "cache_path", None) else None,
        "validation_demos": {split: len(d) for split, d in validation.items()},
        "demo_seconds": demo_seconds, "train_seconds": train_seconds,
        "env_steps": 0 if method == "BC" else total, "gradient_updates": int(model._n_updates),
        "heldout_det_curve": curve.curve,
    }
    t0 = time.time()
    for split in SPLITS:
        env = exp.make_env(split)
        ids = env.unwrapped.instance_ids(split)  # type: ignore[attr-defined]
        for policy in POLICIES:
            rates = evaluate_success(model_policy(model, deterministic=policy == "det"), env, ids, episodes,
                                     seed=500_000 + 1000 * seed)
            result[f"{split}_{policy}"] = float(np.mean(list(rates.values())))
            result[f"{split}_{policy}_per_instance"] = {str(k): v for k, v in rates.items()}
    result["eval_seconds"] = time.time() - t0
    from benchmarks.summary import machine

    # The float rounding of CPU kernels differs between processor families: a run reproduces bit for bit
    # with the same seed and thread count on the same kind of processor.
    result["machine"] = {k: v for k, v in machine().items() if k in ("cpu", "torch_threads", "git_commit", "versions", "heap")}
    cb = getattr(model, "self_imitation_callback", None)
    if cb is not None:
        result["pushed_episodes"] = cb.pushed_episodes
        result["training_success_rates"] = {str(k): v for k, v in cb.success_rates().items()}
    if method not in BASELINES:
        result["disc_updates"] = model.adversary.disc_updates_done
        result["tsne"] = _tsne_features(model)
    return write_result(out, result)


def write_result(run_dir: Path, result: dict[str, Any]) -> dict[str, Any]:
    """``result.json``, with D's t-SNE input moved to ``tsne.npz`` beside it (it is most of the bytes)."""
    tsne = result.pop("tsne", None)
    if isinstance(tsne, dict):
        np.savez_compressed(run_dir / "tsne.npz", **{f"{name}_{part}": np.asarray(tsne[name][part])
                                                    for name in ("demo", "self") for part in ("features", "instance")})
    (run_dir / "result.json").write_text(json.dumps(result, indent=1))
    return result


def compact_runs(runs_dir: Path) -> int:
    """Rewrite the ``result.json`` files that still hold their t-SNE input inline; returns how many."""
    done = 0
    for path in sorted(runs_dir.glob("*/result.json")):
        result = json.loads(path.read_text())
        if "tsne" in result:
            write_result(path.parent, result)
            done += 1
    return done


def _tsne_features(model: Any, per_source: int = 300) -> Optional[dict[str, Any]]:
    """D's global feature on demo and pushed samples of B_E at the end of a run (the paper's Fig. 4 input)."""
    import torch as th

    from sb3_gasil.buffers.expert import InstanceBalancedExpertBuffer
    from sb3_gasil.buffers.storage import DEMO_SOURCE, SELF_SOURCE
    from sb3_gasil.common.obs import concat_obs, to_torch_obs

    buffer = model.expert_buffer
    storages = (list(buffer.slots.items()) if isinstance(buffer, InstanceBalancedExpertBuffer)
                else [(None, buffer.storage)])
    rng = np.random.default_rng(0)
    picked: dict[int, list[tuple[np.ndarray, Optional[int]]]] = {DEMO_SOURCE: [], SELF_SOURCE: []}
    for iid, storage in storages:
        order = storage.order()
        for source in picked:
            idx = order[storage.source[order] == source]
            ids = buffer.instance[idx] if iid is None else np.full(len(idx), iid)
            picked[source] += list(zip(idx, ids, [storage] * len(idx)))  # type: ignore[arg-type]
    if not picked[SELF_SOURCE]:
        return None
    out: dict[str, Any] = {}
    for source, name in ((DEMO_SOURCE, "demo"), (SELF_SOURCE, "self")):
        items = picked[source]
        chosen = rng.choice(len(items), size=min(per_source, len(items)), replace=False)
        obs, acts = zip(*[items[i][2].get(np.array([items[i][0]])) for i in chosen])
        obs_b = concat_obs(list(obs))  # arrays, or dicts of arrays for point clouds
        acts_b = np.concatenate(acts)
        with th.no_grad():
            feats = model.discriminator.features(to_torch_obs(obs_b, model.device), th.as_tensor(acts_b, device=model.device))
        out[name] = {"features": feats.cpu().numpy().round(4).tolist(),
                     "instance": [int(items[i][1]) for i in chosen]}
    return out


# --- study ----------------------------------------------------------------------------
def _job(args: tuple) -> dict[str, Any]:
    kwargs = args[-1]
    try:
        return run_one(*args[:-1], **kwargs)
    except BaseException as err:  # noqa: B036  (a SystemExit in a pool worker would hang the pool)
        return {"error": f"{type(err).__name__}: {err}", "method": args[0], "reward_form": args[1], "seed": args[2]}


def run_study(methods: Sequence[str], seeds: Sequence[int], reward_forms: Sequence[str], out: Path, tag: str = "main",
              workers: int = 2, **kwargs: Any) -> list[dict[str, Any]]:
    runs_dir = out / "runs" / tag
    jobs = []
    for form in reward_forms:
        for seed in seeds:
            for method in methods:
                run_dir = runs_dir / run_name(method, form, seed)
                if not (run_dir / "result.json").is_file():
                    jobs.append((method, form, seed, str(run_dir), kwargs))
    print(f"{len(jobs)} runs to do in {runs_dir} ({workers} workers)", flush=True)
    if jobs:
        t0 = time.time()
        with mp.get_context("spawn").Pool(workers) as pool:
            for done, res in enumerate(pool.imap_unordered(_job, jobs), 1):
                if "error" in res:
                    print(f"[{done}/{len(jobs)}] {res['method']} {res['reward_form']} s{res['seed']} FAILED: {res['error']}",
                          flush=True)
                    continue
                print(f"[{done}/{len(jobs)} {time.time() - t0:.0f} s] {res['method']} {res['reward_form']} s{res['seed']}: "
                      f"held-out det {res['heldout_det']:.2f} stoch {res['heldout_stoch']:.2f}, "
                      f"train det {res['train_det']:.2f} stoch {res['train_stoch']:.2f} "
                      f"({res['train_seconds']:.0f} s training)", flush=True)
    return load_runs(runs_dir)


def _demo_cache_dir(value: Optional[str], out: Path) -> Optional[str]:
    if value is None:
        return str(out / "demo_cache")
    return None if value.lower() == "none" else value


def _exit_on_signal(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


def load_runs(runs_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted(runs_dir.glob("*/result.json"))]


def run_config(result: dict[str, Any], source: str = "result.json") -> Any:
    """The config a finished run was built from: its recorded ``settings`` (config and overrides resolved), or for a
    run that has none, its config file with its ``overrides`` (an env override, ``env_kwargs.point_origin``, changes
    what the policy sees, so an evaluation must use it)."""
    from sb3_gasil.experiments.zoo import ExperimentConfig

    base = ExperimentConfig.from_yaml(config_file(result["config"]))
    if "settings" in result:
        return ExperimentConfig.from_mapping(base.env_id, result["settings"], source=f"{source} (settings)")
    return base.with_overrides(**result.get("overrides", {}))


def load_trained(run_dir: Path) -> tuple[Any, Any, dict[str, Any]]:
    """A finished run's trained model (``model.zip``, of the method's class), its config (:func:`run_config`) and its
    ``result.json``."""
    from sb3_gasil.algorithms.bc import BC
    from sb3_gasil.algorithms.gail_sac import GAILSAC
    from sb3_gasil.algorithms.sacfd import SACfD

    result_path, model_path = run_dir / "result.json", run_dir / "model.zip"
    for path in (result_path, model_path):
        if not path.is_file():
            raise SystemExit(f"{path}: no such file (a finished benchmarks.studies.paper_regime run keeps both)")
    result = json.loads(result_path.read_text())
    classes = {"BC": BC, "SACfD": SACfD}
    model = classes.get(result["method"], GAILSAC).load(model_path, device="cpu")
    return model, run_config(result, str(result_path)), result


def borrow_runs(runs: list[dict[str, Any]], source: Path, methods: Sequence[str], seeds: Sequence[int],
                reward_forms: Sequence[str]) -> tuple[list[dict[str, Any]], list[str]]:
    """``runs`` with the finished runs in ``source`` of each method in ``methods`` that has none in ``runs``
    (those seeds and reward forms), and the methods so borrowed, in the study's order."""
    if not source.is_dir():
        raise SystemExit(f"--runs-from: no runs directory {source}")
    own = {r["method"] for r in runs}
    extra = [r for r in load_runs(source) if r["method"] in methods and r["method"] not in own
             and r["seed"] in seeds and r["reward_form"] in reward_forms]
    borrowed = [m for m in METHOD_ORDER if any(r["method"] == m for r in extra)]
    return runs + extra, borrowed


def bootstrap_difference(a: Sequence[float], b: Sequence[float], n: int = 10_000, seed: int = 0,
                         paired: bool = False) -> tuple[float, float]:
    """95% percentile interval of mean(a) - mean(b).

    ``paired``: ``a[i]`` and ``b[i]`` come from the same seed (the same demos, env seeds and evaluation
    episodes), so the seeds are resampled once for both sides and what varies is the per-seed difference;
    otherwise the seeds of each side are resampled on their own.
    """
    rng = np.random.default_rng(seed)
    a_arr, b_arr = np.asarray(a, float), np.asarray(b, float)
    if paired:
        if a_arr.shape != b_arr.shape:
            raise ValueError(f"a paired interval needs one value per seed on each side, got {len(a_arr)} and {len(b_arr)}")
        diffs = (a_arr - b_arr)[rng.integers(len(a_arr), size=(n, len(a_arr)))].mean(1)
    else:
        diffs = (a_arr[rng.integers(len(a_arr), size=(n, len(a_arr)))].mean(1)
                 - b_arr[rng.integers(len(b_arr), size=(n, len(b_arr)))].mean(1))
    lo, hi = np.percentile(diffs, [2.5, 97.5])
    return float(lo), float(hi)


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per reward form and method: mean, std and per-seed values of every split x policy, and the
    bootstrap interval of the difference from Method I (paired by seed where both rows have the same
    seeds: ``..._ci95_paired``)."""
    table: dict[str, Any] = {}
    for form in sorted({r["reward_form"] for r in runs}):
        rows: dict[str, Any] = {}
        methods = [m for m in METHOD_ORDER if any(r["method"] == m and r["reward_form"] == form for r in runs)]
        for m in methods:
            rs = sorted((r for r in runs if r["method"] == m and r["reward_form"] == form), key=lambda r: r["seed"])
            row: dict[str, Any] = {"seeds": [r["seed"] for r in rs],
                                   "train_seconds": float(np.mean([r["train_seconds"] for r in rs])),
                                   "env_steps": int(np.mean([r.get("env_steps", r["steps"]) for r in rs])),
                                   # (runs recorded before the field existed have no count)
                                   "gradient_updates": int(np.mean([r["gradient_updates"] for r in rs if "gradient_updates" in r]
                                                                   or [0]))}
            for split in SPLITS:
                for policy in POLICIES:
                    key = f"{split}_{policy}"
                    vals = [r[key] for r in rs]
                    row[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "per_seed": vals}
            rows[m] = row
        if "I" in rows:
            for m, row in rows.items():
                if m == "I":
                    continue
                paired = row["seeds"] == rows["I"]["seeds"]
                for policy in POLICIES:
                    key = f"heldout_{policy}"
                    row[f"{key}_minus_I_ci95"] = bootstrap_difference(row[key]["per_seed"], rows["I"][key]["per_seed"],
                                                                      paired=paired)
                    row[f"{key}_minus_I_ci95_paired"] = paired
        table[form] = rows
    return table


EVIDENCE_KEYS = ("clib/demo_share", "disc/acc_expert_demo", "disc/acc_expert_self", "disc/acc_generated",
                 "clib/action_std_demo", "clib/action_std_self", "train/ent_coef", "rollout/ep_rew_mean")


def buffer_evidence(runs: list[dict[str, Any]], runs_dir: Path, last: float = 0.2) -> dict[str, dict[str, float]]:
    """Per (reward form, method): the mean over seeds of each :data:`EVIDENCE_KEYS` column over the
    last ``last`` of training (what B_E holds, how well D tells its demos and the pushed successes
    from the policy, and how noisy the pushed actions are)."""
    from sb3_gasil.experiments.plotting import read_progress

    per: dict[str, dict[str, list[float]]] = {}
    for r in runs:
        path = runs_dir / run_name(r["method"], r["reward_form"], r["seed"]) / "progress.csv"
        if not path.is_file():
            continue
        cols = read_progress(path)
        steps = np.asarray(cols.get("time/total_timesteps", []), float)
        if len(steps) == 0:
            continue
        late = steps >= (1 - last) * np.nanmax(steps)
        row = per.setdefault(f"{r['reward_form']} {r['method']}", {})
        for key in EVIDENCE_KEYS:
            vals = np.asarray(cols.get(key, []), float)
            vals = vals[late[: len(vals)]] if len(vals) else vals
            if np.isfinite(vals).any():
                row.setdefault(key, []).append(float(np.nanmean(vals)))
        if "pushed_episodes" in r:
            row.setdefault("pushed_episodes", []).append(float(r["pushed_episodes"]))
    return {name: {k: float(np.mean(v)) for k, v in row.items()} for name, row in per.items()}


#: the no-collapse criterion: rollout success over the last 20% of training >= HOLD_RATIO x its best 10k-step window
HOLD_RATIO = 0.8


def rollout_windows(progress_csv: Path, window: int = 10_000, last: float = 0.2) -> Optional[dict[str, float]]:
    """Rollout success (``rollout/ep_rew_mean``: the success rate of the last 100 episodes, the reward being
    sparse) as its best ``window``-step window and its mean over the last ``last`` of training, and whether the
    run holds its peak (``last_20 >= HOLD_RATIO * best_10k``); ``None`` without a progress file."""
    from sb3_gasil.experiments.plotting import read_progress

    if not progress_csv.is_file():
        return None
    cols = read_progress(progress_csv)
    steps = np.asarray(cols.get("time/total_timesteps", []), float)
    success = np.asarray(cols.get("rollout/ep_rew_mean", []), float)[: len(steps)]
    keep = np.isfinite(steps[: len(success)]) & np.isfinite(success)
    steps, success = steps[: len(success)][keep], success[keep]
    if len(steps) == 0:
        return None
    best = max(float(success[(steps >= start) & (steps < start + window)].mean()) for start in steps)
    late = float(success[steps >= (1 - last) * steps.max()].mean())
    return {"best_10k": best, "last_20": late, "holds": bool(late >= HOLD_RATIO * best)}


def write_report(runs: list[dict[str, Any]], out: Path, tag: str = "main", title: str = "") -> dict[str, Any]:
    table = summarise(runs)
    evidence = buffer_evidence(runs, out / "runs" / tag)
    stem = "paper_regime" if tag == "main" else f"paper_regime_{tag}"
    (out / f"{stem}.json").write_text(json.dumps({"table": table, "evidence": evidence, "runs": [
        {k: v for k, v in r.items() if k != "tsne" and not k.endswith("_per_instance")} for r in runs]}, indent=1))
    with open(out / f"{stem}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["reward_form", "method", "seed", *[f"{s}_{p}" for s in SPLITS for p in POLICIES], "train_seconds"])
        for r in sorted(runs, key=lambda r: (r["reward_form"], METHOD_ORDER.index(r["method"]), r["seed"])):
            w.writerow([r["reward_form"], r["method"], r["seed"], *[r[f"{s}_{p}"] for s in SPLITS for p in POLICIES],
                        round(r["train_seconds"], 1)])
    lines = [f"# {title or 'Methods I-V in the paper regime'}", ""]
    for form, rows in table.items():
        n_seeds = max(len(row["seeds"]) for row in rows.values())
        lines += [f"## reward `{form}` ({n_seeds} seed{'s' if n_seeds > 1 else ''}; success, mean +/- std over seeds)", "",
                  "| method | train det | held-out det | train stoch | held-out stoch | held-out det - I (95% CI) "
                  "| held-out stoch - I (95% CI) | held-out det per seed | held-out stoch per seed "
                  "| env steps | SAC / BC updates | training s |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for m, row in rows.items():
            def cell(key: str, row: dict[str, Any] = row) -> str:
                return f"{row[key]['mean']:.2f} +/- {row[key]['std']:.2f}"

            def ci(key: str, row: dict[str, Any] = row, rows: dict[str, Any] = rows) -> str:
                if f"{key}_minus_I_ci95" not in row:
                    return ""
                lo, hi = row[f"{key}_minus_I_ci95"]
                d = row[key]["mean"] - rows["I"][key]["mean"]
                unpaired = "" if row.get(f"{key}_minus_I_ci95_paired", False) else " (unpaired)"
                return f"{d:+.2f} [{lo:+.2f}, {hi:+.2f}]{unpaired}"

            lines.append(
                f"| {m} | {cell('train_det')} | {cell('heldout_det')} | {cell('train_stoch')} | {cell('heldout_stoch')} "
                f"| {ci('heldout_det')} | {ci('heldout_stoch')} "
                f"| {', '.join(f'{v:.2f}' for v in row['heldout_det']['per_seed'])} "
                f"| {', '.join(f'{v:.2f}' for v in row['heldout_stoch']['per_seed'])} "
                f"| {row['env_steps']} | {row['gradient_updates'] or ''} | {row['train_seconds']:.0f} |")
        if n_seeds == 1:
            few = " With one seed the bracket is that seed's difference, no interval at all."
        else:
            few = (f" With {n_seeds} seeds a resample can take only a handful of values (with 2, paired: the two per-seed "
                   "differences and their mean), so read the bracket as the spread of the seeds, not as 95% confidence."
                   if n_seeds < 5 else "")
        lines += ["", "The intervals resample the seeds, paired by seed where a row has Method I's seeds (the same demos, "
                  "env seeds and evaluation episodes), each side on its own where it has not (marked unpaired)." + few, ""]
    holds = []
    for form, rows in table.items():
        for m in rows:
            per_seed = []
            for r in sorted((r for r in runs if r["method"] == m and r["reward_form"] == form), key=lambda r: r["seed"]):
                w = rollout_windows(out / "runs" / tag / run_name(m, form, r["seed"]) / "progress.csv")
                if w is not None:
                    per_seed.append((r["seed"], w))
            if per_seed:
                cells = ", ".join(f"s{seed}: {w['best_10k']:.2f} -> {w['last_20']:.2f}{'' if w['holds'] else ' (falls)'}"
                                  for seed, w in per_seed)
                holds.append(f"| {form} | {m} | {sum(w['holds'] for _, w in per_seed)} of {len(per_seed)} | {cells} |")
    if holds:
        lines += [f"## Rollout success: best 10k-step window -> last 20% of training (holds: last >= {HOLD_RATIO} x best)",
                  "", "| reward | method | seeds that hold | per seed |", "| --- | --- | --- | --- |", *holds, ""]
    if evidence:
        short = ["demo share", "D acc demos", "D acc pushed", "D acc policy", "action std demos", "action std pushed",
                 "ent coef", "rollout success", "pushed episodes"]
        lines += ["## Over the last 20% of training (mean over seeds)", "",
                  "| run | " + " | ".join(short) + " |", "| --- |" + " --- |" * len(short)]
        for name, row in sorted(evidence.items()):
            cells = [row.get(k) for k in (*EVIDENCE_KEYS, "pushed_episodes")]
            lines.append(f"| {name} | " + " | ".join("" if c is None else f"{c:.3g}" for c in cells) + " |")
        lines.append("")
    (out / f"{stem}.md").write_text("\n".join(lines))
    from benchmarks.studies.plot_paper_regime import plot_all

    plot_all(runs, out / "runs" / tag, out, stem)
    return table


def _parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, _, value = item.partition("=")
        if not value:
            raise SystemExit(f"--set: expected key=value, got {item!r}")
        out[key] = yaml.safe_load(value)
    return out


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", default=list(METHOD_ORDER))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--reward-forms", nargs="+", default=["logit", "neg_log_d"])
    parser.add_argument("--config", default=str(CONFIG))
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (default: the config's)")
    parser.add_argument("--eval-episodes", type=int, default=None, help="episodes per instance and policy")
    parser.add_argument("--demos-per-instance", type=int, default=None)
    parser.add_argument("--bc-updates", type=int, default=None, help="BC's gradient updates (default: the config's)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tag", default="main", help="a name for a variant (runs go to runs/<tag>/)")
    parser.add_argument("--compare-with", default="noise05", metavar="TAG",
                        help="whose Method I a variant without its own is compared with (runs/noise05: the "
                             "regime of the shipped config; runs/main: the full-noise study)")
    parser.add_argument("--runs-from", default=None, metavar="TAG",
                        help="read the methods of --methods that have no finished run in --tag from runs/TAG (e.g. "
                             "BC, which a GAIL-only --set does not change); the report says which")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="GAILSAC argument overrides")
    parser.add_argument("--out", default="benchmarks/results")
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--validation-demos", type=int, default=0, metavar="N",
                        help="N fresh expert episodes per held-out and per training instance, and the policy's "
                             "action error on them over the run (a validation loss)")
    parser.add_argument("--demo-cache", default=None, metavar="DIR",
                        help="keep recorded demos in DIR and read them there when a run records the same ones "
                             "(default: <out>/demo_cache; 'none' records every run's afresh)")
    parser.add_argument("--diagnostics", action="store_true",
                        help="log sb3_gasil.adversarial.diagnostics' diag/* (Q and D's reward on demos and policy, ...) in each run")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # `kill` (SIGTERM) ends the study as Ctrl-C does: the pool's exit stops its workers, which would
    # otherwise go on training runs whose results nobody collects.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    if args.report_only:
        compact_runs(out / "runs" / args.tag)
        runs = load_runs(out / "runs" / args.tag)
    else:
        runs = run_study(args.methods, args.seeds, args.reward_forms, out, args.tag, args.workers, config=args.config,
                         steps=args.steps, eval_episodes=args.eval_episodes, overrides=_parse_overrides(args.set),
                         demos_per_instance=args.demos_per_instance, diagnostics=args.diagnostics,
                         validation_demos=args.validation_demos, bc_updates=args.bc_updates,
                         demo_cache=_demo_cache_dir(args.demo_cache, out))
    runs = [r for r in runs if r["method"] in args.methods and r["reward_form"] in args.reward_forms]
    if not runs and not args.runs_from:
        raise SystemExit(f"no finished runs in {out / 'runs' / args.tag}")
    if args.tag != "main" and "I" not in args.methods:
        # A variant's differences are taken from its own Method I runs when it has them (a variant of the
        # regime), else from --compare-with's (a variant of a method in that regime), same seeds.
        own = [r for r in load_runs(out / "runs" / args.tag) if r["method"] == "I"]
        runs += [r for r in (own or load_runs(out / "runs" / args.compare_with))
                 if r["method"] == "I" and r["reward_form"] in args.reward_forms and r["seed"] in args.seeds]
    title = f"Methods I-V in the paper regime ({args.tag})"
    if args.runs_from:
        runs, borrowed = borrow_runs(runs, out / "runs" / args.runs_from, args.methods, args.seeds, args.reward_forms)
        if borrowed:
            title += f"; {', '.join(borrowed)} from runs/{args.runs_from}"
    if not any(r["method"] in args.methods for r in runs):  # with --runs-from: neither tag has one of --methods
        raise SystemExit(f"no finished runs of {' '.join(args.methods)} in {out / 'runs' / args.tag} "
                         f"or {out / 'runs' / args.runs_from}")
    write_report(runs, out, args.tag, title)
    print((out / ("paper_regime.md" if args.tag == "main" else f"paper_regime_{args.tag}.md")).read_text())


if __name__ == "__main__":
    main()
