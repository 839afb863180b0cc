"""The paper-regime study's harness in miniature (the study itself: make bench-paper)."""

import json

import numpy as np
import pytest
import yaml

from benchmarks.studies import paper_regime


def _write_tiny_config(tmp_path):
    raw = yaml.safe_load(paper_regime.CONFIG.read_text())
    cfg = raw["GASIL-FastDrawer-v0"]
    cfg["env_kwargs"].update(n_train=4, n_heldout=2)
    cfg["n_envs"] = 2
    cfg["n_timesteps"] = 900
    cfg["demos"]["episodes_per_instance"] = 3
    cfg["eval"]["episodes_per_instance"] = 1
    cfg["log_interval"] = 2
    cfg["bc"]["n_updates"] = 200
    cfg["hyperparams"].update(learning_starts=200, batch_size=32, disc_batch_size=32, buffer_size=5000,
                              disc_train_freq=[2, "episode"],
                              progressive_schedule=dict(unit="env_steps", stable_steps=300, growth_steps=300))
    path = tmp_path / "tiny.yml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.fixture()
def tiny_config(tmp_path):
    return _write_tiny_config(tmp_path)


@pytest.fixture(scope="module")
def finished_runs(tmp_path_factory):
    """A BC and a Method I run of the tiny config, trained once for the tests that read finished runs."""
    tmp_path = tmp_path_factory.mktemp("finished")
    config = _write_tiny_config(tmp_path)
    runs = tmp_path / "runs" / "tiny"
    results = {m: paper_regime.run_one(m, "logit", 0, str(runs / f"{m}_logit_s0"), config=str(config),
                                       demo_cache=str(tmp_path / "demo_cache")) for m in ("BC", "I")}
    return runs, results


def test_study_runs_resumes_and_reports(tiny_config, tmp_path):
    out = tmp_path / "results"
    kwargs = dict(config=str(tiny_config), demo_cache=str(tmp_path / "demo_cache"))
    runs = paper_regime.run_study(["I", "IV", "BC", "SACfD"], [0], ["logit"], out, "tiny", workers=1, **kwargs)
    assert {(r["method"], r["seed"]) for r in runs} == {("I", 0), ("IV", 0), ("BC", 0), ("SACfD", 0)}
    # The four methods of seed 0 train on one recording, kept in the cache.
    assert [p.name for p in (tmp_path / "demo_cache").glob("*.h5")] == [runs[0]["demo_file"].rsplit("/", 1)[-1]]
    assert len({r["demo_file"] for r in runs}) == 1 and len({r["demo_transitions"] for r in runs}) == 1
    for r in runs:
        for key in ("train_det", "train_stoch", "heldout_det", "heldout_stoch"):
            assert 0.0 <= r[key] <= 1.0
        assert len(r["heldout_det_per_instance"]) == 2 and len(r["train_stoch_per_instance"]) == 4
        assert r["gradient_updates"] > 0
        assert ("disc_updates" in r) == (r["method"] in ("I", "IV"))
    bc = next(r for r in runs if r["method"] == "BC")
    assert bc["env_steps"] == 0 and bc["gradient_updates"] == 200
    iv = next(r for r in runs if r["method"] == "IV")
    assert "pushed_episodes" in iv and "tsne" not in iv
    iv_dir = out / "runs" / "tiny" / "IV_logit_s0"
    from sb3_gasil import GAILSAC

    assert GAILSAC.load(iv_dir / "model.zip").num_timesteps >= 900, "the final model is kept beside result.json"
    if iv["pushed_episodes"]:
        assert (iv_dir / "tsne.npz").is_file(), "D's t-SNE input sits beside result.json"
    # A second call finds every result on disk and runs nothing.
    before = {p: p.stat().st_mtime for p in (out / "runs" / "tiny").glob("*/result.json")}
    again = paper_regime.run_study(["I", "IV", "BC", "SACfD"], [0], ["logit"], out, "tiny", workers=1, **kwargs)
    assert len(again) == 4 and before == {p: p.stat().st_mtime for p in before}

    table = paper_regime.write_report(runs, out, "tiny")
    assert list(table["logit"]) == ["BC", "SACfD", "I", "IV"]
    assert "heldout_det_minus_I_ci95" in table["logit"]["IV"]
    md = (out / "paper_regime_tiny.md").read_text()
    assert "| IV |" in md and "held-out stoch" in md
    assert json.loads((out / "paper_regime_tiny.json").read_text())["table"]["logit"]["I"]["seeds"] == [0]
    assert len((out / "paper_regime_tiny.csv").read_text().splitlines()) == 5
    for name in ("success", "expert_reward", "buffer", "heldout_curves"):
        assert (out / f"paper_regime_tiny_{name}.png").stat().st_size > 1000


def test_bootstrap_interval_covers_the_difference_and_excludes_zero_when_clear():
    lo, hi = paper_regime.bootstrap_difference([0.8, 0.9, 0.85, 0.9, 0.8], [0.1, 0.2, 0.15, 0.1, 0.2])
    assert 0.6 < lo < 0.7 < hi < 0.8
    lo, hi = paper_regime.bootstrap_difference([0.1, 0.9, 0.5], [0.2, 0.8, 0.5])
    assert lo < 0 < hi
    assert paper_regime.bootstrap_difference([0.5] * 3, [0.5] * 3) == (0.0, 0.0)


def test_a_paired_interval_takes_the_per_seed_differences():
    # Seeds differ a lot, but each seed's difference is the same: paired, the interval is that difference.
    a, b = [0.9, 0.5, 0.2], [0.8, 0.4, 0.1]
    assert paper_regime.bootstrap_difference(a, b, paired=True) == pytest.approx((0.1, 0.1))
    lo, hi = paper_regime.bootstrap_difference(a, b)
    assert lo < 0 < hi, "unpaired, the seeds' spread hides the difference"
    with pytest.raises(ValueError, match="one value per seed on each side, got 3 and 2"):
        paper_regime.bootstrap_difference(a, b[:2], paired=True)
    # In the study's summary: paired where a method has Method I's seeds, unpaired (and said so) where not.
    runs = [dict(method=m, reward_form="logit", seed=s, steps=10, train_seconds=1.0,
                 **{f"{sp}_{p}": v + 0.1 * s for sp in ("train", "heldout") for p in ("det", "stoch")})
            for m, v, seeds in (("I", 0.2, (0, 1, 2)), ("V", 0.6, (0, 1, 2)), ("BC", 0.5, (0, 1))) for s in seeds]
    table = paper_regime.summarise(runs)["logit"]
    assert table["V"]["heldout_det_minus_I_ci95_paired"] and not table["BC"]["heldout_det_minus_I_ci95_paired"]
    assert table["V"]["heldout_det_minus_I_ci95"] == pytest.approx((0.4, 0.4))


def test_summary_orders_methods_and_reports_every_split_and_policy():
    runs = [dict(method=m, reward_form="logit", seed=s, steps=10, train_seconds=1.0,
                 **{f"{sp}_{p}": v for sp in ("train", "heldout") for p in ("det", "stoch")})
            for m, v in (("V", 0.6), ("I", 0.2)) for s in (0, 1)]
    table = paper_regime.summarise(runs)
    assert list(table["logit"]) == ["I", "V"]
    row = table["logit"]["V"]
    assert row["heldout_stoch"]["mean"] == pytest.approx(0.6) and row["heldout_det"]["per_seed"] == [0.6, 0.6]
    assert np.allclose(row["heldout_det_minus_I_ci95"], (0.4, 0.4))


def test_bc_term_study_keeps_reward_forms_apart_and_compares_the_chosen_learner_with_i_bc_and_no_term(tmp_path):

    from benchmarks.studies import bc_term_study

    def run(method, form, seed, det):
        return {"method": method, "reward_form": form, "seed": seed, "steps": 100, "env_steps": 100,
                "gradient_updates": 7, "train_seconds": 1.0, "heldout_det": det, "heldout_stoch": det,
                "train_det": det, "train_stoch": det, "heldout_det_curve": [[50, det / 2], [100, det]]}

    committed = [run(m, "logit", s, v) for s in (0, 1, 2) for m, v in (("BC", 0.5), ("I", 0.2), ("V", 0.1))]
    (tmp_path / "paper_regime_noise05.json").write_text(json.dumps({"runs": committed}))
    runs = [run(m, form, s, v + 0.01 * s) for s in (0, 1, 2)
            for m, form, v in (("I", "logit", 0.8), ("V", "logit", 0.6), ("I", "neg_log_d", 0.3))]
    for r in runs:
        d = tmp_path / "runs" / "bc_mse300" / f"{r['method']}_{r['reward_form']}_s{r['seed']}"
        d.mkdir(parents=True)
        (d / "result.json").write_text(json.dumps(r))
    study = bc_term_study.build(tmp_path, seeds=(0, 1, 2))
    rows = {row["label"]: row for row in study["rows"]}
    i_logit, v_logit = rows["BC term, MSE, coef 300"], rows["V + BC term (coef 300)"]
    i_neg = rows["I + BC term (coef 300), -log D reward"]
    # the tag holds both reward forms: each row takes its own
    assert i_logit["heldout_det"]["mean"] == pytest.approx(0.81) and i_neg["heldout_det"]["mean"] == pytest.approx(0.31)
    assert v_logit["heldout_det_minus_I"] == pytest.approx(-0.2)
    assert v_logit["heldout_det_minus_without"] == pytest.approx(0.51)
    assert i_logit["heldout_det_minus_BC"] == pytest.approx(0.31)
    # paired by seed: every seed's difference is -0.2, so the interval is that point
    assert v_logit["heldout_det_minus_I_ci95"] == pytest.approx((-0.2, -0.2))
    assert study["chosen"] == {"logit": ["BC term, MSE, coef 300", "V + BC term (coef 300)"],
                               "neg_log_d": ["I + BC term (coef 300), -log D reward"]}
    text = bc_term_study.write(study, tmp_path).read_text()
    assert "## Methods I-V on the chosen learner (BC term, MSE, coef 300), logit reward" in text
    # a BC rerun on the tag runs' processor becomes their bar; the committed rows keep the committed BC
    for s in (0, 1, 2):
        d = tmp_path / "runs" / "amd_baselines" / f"BC_logit_s{s}"
        d.mkdir(parents=True)
        (d / "result.json").write_text(json.dumps({**run("BC", "logit", s, 0.7), "machine": {"cpu": "AMD EPYC"}}))
    rows = {row["label"]: row for row in bc_term_study.build(tmp_path, seeds=(0, 1, 2))["rows"]}
    assert rows["BC term, MSE, coef 300"]["bc_label"] == "BC (rerun, amd_baselines)"
    assert rows["BC term, MSE, coef 300"]["heldout_det_minus_BC"] == pytest.approx(0.11)
    assert rows["I without the term (committed study)"]["bc_label"] == "BC (committed study)"
    assert (tmp_path / "bc_term_study_heldout_curves.png").stat().st_size > 0


def test_sacfd_takes_the_bc_term_from_set_and_ignores_gailsacs(tiny_config, tmp_path):
    """--set bc_term.coef=... gives SACfD the term (SAC + BC, the control of GAILSAC + BC); the config's
    hyperparams.bc_term (GAILSAC's) does not."""
    import csv

    def columns(run_dir):
        with open(run_dir / "progress.csv") as f:
            return set(next(csv.reader(f)))

    plain = paper_regime.run_one("SACfD", "logit", 0, str(tmp_path / "plain"), config=str(tiny_config), steps=400)
    with_term = paper_regime.run_one("SACfD", "logit", 0, str(tmp_path / "term"), config=str(tiny_config), steps=400,
                                     overrides={"bc_term.coef": 5.0})
    assert with_term["overrides"] == {"bc_term.coef": 5.0} and plain["gradient_updates"] == with_term["gradient_updates"] > 0
    # The resolved settings are recorded: they rebuild the run's config without the file.
    from sb3_gasil.experiments.zoo import ExperimentConfig

    rebuilt = ExperimentConfig.from_mapping("GASIL-FastDrawer-v0", with_term["settings"])
    assert rebuilt.algo == "sacfd" and rebuilt.sacfd["bc_term"] == {"coef": 5.0} and rebuilt.n_timesteps == 900
    assert json.loads((tmp_path / "term" / "result.json").read_text())["settings"] == with_term["settings"]
    assert "train/bc_loss" in columns(tmp_path / "term") and "train/bc_loss" not in columns(tmp_path / "plain")


def test_validation_demos_give_a_validation_loss_and_its_plot(tiny_config, tmp_path):
    from benchmarks.studies.plot_paper_regime import plot_validation

    runs_dir = tmp_path / "runs" / "val"
    r = paper_regime.run_one("BC", "logit", 0, str(runs_dir / "BC_logit_s0"), config=str(tiny_config),
                             validation_demos=1)
    assert r["validation_demos"] == {"heldout": 2, "train": 4}
    header = (runs_dir / "BC_logit_s0" / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"eval/heldout_demos_action_mse", "eval/train_demos_action_mse"} <= set(header), header
    assert plot_validation([r], runs_dir, tmp_path / "v.png") and (tmp_path / "v.png").stat().st_size > 1000


def test_expert_gap_reruns_a_runs_evaluation_and_asks_the_expert_on_both_drives(tiny_config, tmp_path):
    from benchmarks.studies import expert_gap

    run_dir = tmp_path / "runs" / "gap" / "BC_logit_s0"
    r = paper_regime.run_one("BC", "logit", 0, str(run_dir), config=str(tiny_config))
    out = tmp_path / "gap"
    expert_gap.main(["--run-dir", str(run_dir), "--episodes", "1", "--out", str(out)])
    rows = json.loads(out.with_suffix(".json").read_text())
    assert [row["drive"] for row in rows] == ["policy", "expert"]
    own, shown = rows
    assert own["matches_run_evaluation"], "the policy's episodes are the run's own evaluation"
    assert own["success"] == r["train_det"] and own["episodes"] == 4
    assert shown["success"] == 1.0 and "matches_run_evaluation" not in shown
    for row in rows:
        assert sum(b["steps"] for b in row["by_phase"].values()) == row["steps"] > 0
        assert row["closing"] is None, "FastDrawer has no handle probe"
    assert out.with_suffix(".png").stat().st_size > 1000 and "| policy | train |" in out.with_suffix(".md").read_text()


def test_runs_from_fills_the_methods_a_tag_has_no_runs_of(tmp_path, capsys):
    """--runs-from reads a method the tag lacks (BC) from another tag, and the report says so."""

    def write(tag, method, seed, det):
        d = tmp_path / "runs" / tag / f"{method}_logit_s{seed}"
        d.mkdir(parents=True)
        (d / "result.json").write_text(json.dumps({
            "method": method, "reward_form": "logit", "seed": seed, "steps": 100, "env_steps": 100 if method != "BC" else 0,
            "gradient_updates": 7, "train_seconds": 1.0, "heldout_det": det, "heldout_stoch": det, "train_det": det,
            "train_stoch": det, "heldout_det_curve": [[50, det / 2], [100, det]]}))

    for seed in (0, 1):
        write("variant", "I", seed, 0.4)
        write("baseline", "BC", seed, 0.6)
        write("baseline", "I", seed, 0.9)  # the variant has its own I: this one is not read
    argv = ["--report-only", "--out", str(tmp_path), "--tag", "variant", "--methods", "BC", "I", "--seeds", "0", "1",
            "--reward-forms", "logit"]
    paper_regime.main([*argv, "--runs-from", "baseline"])
    report = json.loads((tmp_path / "paper_regime_variant.json").read_text())
    assert report["table"]["logit"]["BC"]["heldout_det"]["mean"] == pytest.approx(0.6)
    assert report["table"]["logit"]["I"]["heldout_det"]["mean"] == pytest.approx(0.4)
    assert "BC from runs/baseline" in (tmp_path / "paper_regime_variant.md").read_text().splitlines()[0]
    with pytest.raises(SystemExit, match="no runs directory"):
        paper_regime.main([*argv, "--runs-from", "missing"])
    with pytest.raises(SystemExit, match=r"no finished runs of V in .*variant or .*baseline"):
        paper_regime.main(["--report-only", "--out", str(tmp_path), "--tag", "variant", "--methods", "V", "--seeds",
                           "0", "--reward-forms", "logit", "--runs-from", "baseline"])


@pytest.mark.parametrize("obs_mode", ["state", "pointcloud"])
def test_tsne_input_takes_demo_and_pushed_samples_of_either_observation_kind(obs_mode, state_demos, cloud_demos):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_gasil import GAILSAC, METHODS
    from sb3_gasil.buffers.storage import SELF_SOURCE

    from .conftest import SMALL_CLOUD, SMALL_STATE, TINY_DISC, TINY_EXTRACTOR, make_env

    cloud = obs_mode == "pointcloud"
    demos = cloud_demos if cloud else state_demos
    venv = DummyVecEnv([lambda: make_env(**(SMALL_CLOUD if cloud else SMALL_STATE))])
    kwargs = dict(policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32]), disc_kwargs=TINY_DISC)
    model = GAILSAC("PointCloudPolicy" if cloud else "MlpPolicy", venv, expert_demos=demos, seed=0,
                    **METHODS["V" if cloud else "IV"], buffer_size=500, expert_buffer_size=2000, **(kwargs if cloud else {}))
    assert paper_regime._tsne_features(model) is None, "no pushed episode yet: nothing to compare the demos with"
    pushed = demos.trajectories[0]
    model.expert_buffer.add_trajectory(pushed, source=SELF_SOURCE)
    tsne = paper_regime._tsne_features(model, per_source=20)
    assert len(tsne["demo"]["features"]) == 20 and len(tsne["demo"]["instance"]) == 20
    assert len(tsne["self"]["features"]) == min(20, len(pushed.actions))
    assert set(tsne["self"]["instance"]) == {pushed.instance_id}
    assert np.isfinite(np.asarray(tsne["demo"]["features"] + tsne["self"]["features"])).all()


def test_a_finished_runs_config_is_the_one_it_was_built_from(tiny_config):
    """What the later looks at a run (reevaluate, expert_gap) rebuild: its overrides too, env ones included."""
    result = {"config": str(tiny_config), "overrides": {"env_kwargs.n_heldout": 1, "gamma": 0.9}}
    exp = paper_regime.run_config(result)
    assert exp.env_kwargs["n_heldout"] == 1 and exp.hyperparams["gamma"] == 0.9
    # A recorded resolution wins over the file, which may have changed since.
    recorded = {"config": str(tiny_config), "overrides": {}, "settings": exp.to_dict()[exp.env_id]}
    assert paper_regime.run_config(recorded) == exp != paper_regime.run_config({"config": str(tiny_config)})


def test_reevaluate_runs_each_model_again_on_seeds_apart_and_resumes(finished_runs, tmp_path):
    from benchmarks.studies import reevaluate

    runs, own = finished_runs
    # On the run's own seeds and count it gives the run's own evaluation: the same model, env and episodes.
    again = reevaluate.evaluate_run(runs / "I_logit_s0", "heldout", episodes=1, seed_base=500_000)
    assert again["det_per_instance"] == own["I"]["heldout_det_per_instance"]
    assert again["stoch_per_instance"] == reevaluate.evaluate_run(runs / "I_logit_s0", "heldout", episodes=1,
                                                                   seed_base=500_000)["stoch_per_instance"]

    out = tmp_path / "out"
    argv = ["--runs", str(runs / "BC_logit_s0"), str(runs / "I_logit_s0"), "--episodes", "3", "--out", str(out),
            "--name", "re"]
    reevaluate.main(argv)
    report = json.loads((out / "re.json").read_text())
    for row in report["runs"]:
        assert row["episodes"] == 6 and row["episode_seed"] == reevaluate.SEED_BASE and row["instances"] == 2
        assert row["own_det"] == own[row["method"]]["heldout_det"] and 0.0 <= row["det"] <= 1.0
        assert row["own_episodes_per_instance"] == 1
    assert list(report["table"]) == ["BC", "I"]
    bc = report["table"]["BC"]["det"]
    assert bc["minus_I"] == pytest.approx(bc["mean"] - report["table"]["I"]["det"]["mean"]) and bc["minus_I_paired"]
    assert "| BC | 0 | 6 |" in (out / "re.md").read_text() and (out / "re.png").stat().st_size > 1000
    # A second call reads each run's file and evaluates nothing.
    files = sorted(runs.glob("*/evaluation_heldout_e3.json"))
    before = [p.stat().st_mtime_ns for p in files]
    reevaluate.main(argv)
    assert len(files) == 2 and [p.stat().st_mtime_ns for p in files] == before
    bare = tmp_path / "runs" / "bare" / "BC_logit_s0"  # a result without its model
    bare.mkdir(parents=True)
    (bare / "result.json").write_text((runs / "BC_logit_s0" / "result.json").read_text())
    with pytest.raises(SystemExit, match=r"bare/BC_logit_s0/model.zip: no such file"):
        reevaluate.main(["--runs", str(runs / "I_logit_s0"), str(bare), *argv[3:]])


def test_policy_spread_reads_the_actors_std_on_demo_states(finished_runs, tmp_path):
    from benchmarks.studies import policy_spread

    runs, results = finished_runs
    out = tmp_path / "spread"
    assert results["I"]["demo_file"].startswith("<demo-cache>/")  # no directory of this machine in the record
    with pytest.raises(SystemExit, match="pass --demo-cache DIR"):
        policy_spread.main(["--run-dir", str(runs / "I_logit_s0"), "--out", str(out)])
    policy_spread.main(["--run-dir", str(runs / "BC_logit_s0"), str(runs / "I_logit_s0"), "--episodes", "2",
                        "--demo-cache", str(runs.parent.parent / "demo_cache"), "--out", str(out)])
    rows = json.loads(out.with_suffix(".json").read_text())
    from sb3_gasil.data.demos import load_demos

    demos = load_demos(rows[0]["demos"])
    assert [r["method"] for r in rows] == ["BC", "I"]
    for r in rows:
        assert r["states"] == sum(len(t) for t in demos.trajectories[:2])
        assert len(r["std_per_dim"]) == demos.trajectories[0].actions.shape[1] and min(r["std_per_dim"]) > 0
        assert r["std_mean"] == pytest.approx(np.mean(r["std_per_dim"]))
        assert all(0.0 <= v <= 1.0 for v in r["edge_share_per_dim"])
    assert rows[0]["std_per_dim"] != rows[1]["std_per_dim"], "each run's own actor"
    assert "| std, mean |" in out.with_suffix(".md").read_text()
