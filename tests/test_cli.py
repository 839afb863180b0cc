import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sb3_gasil.data.demos import load_demos
from sb3_gasil.experiments.cli import main
from sb3_gasil.experiments.zoo import read_settings
from tests.helpers import SHIPPED_CONFIGS, config_path

ROOT = Path(__file__).resolve().parent.parent


def test_demos_subcommand_writes_maniskill_pair(tmp_path, capsys):
    out = tmp_path / "demos" / "fastdrawer.h5"
    rc = main(["demos", "--env", "GASIL-FastDrawer-v0", "--episodes-per-instance", "2", "--out", str(out),
               "--env-kwargs", "n_points=64", "n_train=3", "n_heldout=1"])
    assert rc == 0
    assert out.is_file() and out.with_suffix(".json").is_file()
    ds = load_demos(out)
    assert len(ds) == 6 and ds.instance_ids == [0, 1, 2]
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["env_info"]["env_kwargs"] == {"n_points": 64, "n_train": 3, "n_heldout": 1}
    assert "wrote 6 successful episodes" in capsys.readouterr().out


def test_train_subcommand_on_a_tiny_config(tmp_path):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(
        "GASIL-FastDrawer-v0:\n"
        "  env_kwargs: {obs_mode: state, n_train: 3, n_heldout: 1}\n"
        "  n_envs: 2\n  n_timesteps: 120\n  policy: MlpPolicy\n"
        "  demos: {episodes_per_instance: 1}\n"
        "  hyperparams: {learning_starts: 60, batch_size: 16, disc_batch_size: 16, buffer_size: 1000}\n"
        "  eval: {episodes_per_instance: 1}\n"
    )
    rc = main(["train", "--config", str(cfg), "--method", "IV", "--out", str(tmp_path / "run")])
    assert rc == 0
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert results["method"] == "IV" and 0.0 <= results["success_heldout"] <= 1.0
    assert 0.0 <= results["success_heldout_stoch"] <= 1.0 and len(results["heldout_curve"]) == 10
    assert (tmp_path / "run" / "model.zip").is_file()
    assert (tmp_path / "run" / "progress.csv").is_file()
    # One held-out instance: each evaluation during training runs eval.min_episodes (10) episodes of it.
    assert json.loads((tmp_path / "run" / "best_model.json").read_text())["episodes_per_instance"] == 10
    # TensorBoard: the event file holds the discriminator's, CLIB's and the evaluations' scalars.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = list((tmp_path / "run").glob("events.out.tfevents.*"))
    assert len(events) == 1
    acc = EventAccumulator(str(events[0]))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("disc/loss", "disc/acc_expert", "clib/demo_share", "eval/heldout_success", "eval/train_success",
                "eval/heldout_success/3"):
        assert tag in tags, (tag, sorted(tags))
    assert [e.step for e in acc.Scalars("eval/heldout_success")] == [s for s, _ in results["heldout_curve"]]


def test_train_demo_cache_records_once_for_two_runs_of_a_seed(tmp_path, monkeypatch):
    import sb3_gasil.data.demos as demos_module

    calls, record = [], demos_module.record_expert_demos
    monkeypatch.setattr(demos_module, "record_expert_demos", lambda *a, **k: calls.append(1) or record(*a, **k))
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(
        "GASIL-FastDrawer-v0:\n"
        "  env_kwargs: {obs_mode: state, n_train: 3, n_heldout: 1}\n"
        "  n_envs: 2\n  n_timesteps: 80\n  policy: MlpPolicy\n"
        "  demos: {episodes_per_instance: 1}\n"
        "  hyperparams: {learning_starts: 40, batch_size: 16, disc_batch_size: 16, buffer_size: 1000}\n"
        "  eval: {episodes_per_instance: 1, min_episodes: 1}\n"
    )
    cache = tmp_path / "cache"
    for method in ("I", "IV"):
        assert main(["train", "--config", str(cfg), "--method", method, "--out", str(tmp_path / method),
                     "--demo-cache", str(cache), "--eval-freq", "80"]) == 0
    entries = sorted(cache.glob("*.h5"))
    assert len(entries) == 1 and len(calls) == 1, "both methods of seed 0 read one recording"
    first, second = load_demos(tmp_path / "I" / "demos.h5"), load_demos(entries[0])
    assert [t.extra["episode_seed"] for t in first] == [t.extra["episode_seed"] for t in second]


def test_train_set_overrides_the_configs_hyperparameters_and_the_run_keeps_them(tmp_path):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(
        "GASIL-FastDrawer-v0:\n"
        "  env_kwargs: {obs_mode: state, n_train: 2, n_heldout: 1}\n"
        "  n_envs: 2\n  n_timesteps: 120\n  method: I\n  policy: MlpPolicy\n"
        "  demos: {episodes_per_instance: 1}\n"
        "  hyperparams: {learning_starts: 60, batch_size: 16, disc_batch_size: 16, buffer_size: 1000, bc_term: {coef: 300}}\n"
        "  eval: {episodes_per_instance: 1}\n"
    )
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--set", "bc_term.coef=50", "bc_term.loss=mse"]) == 0
    kept = yaml.safe_load((out / "config.yml").read_text())
    assert kept["GASIL-FastDrawer-v0"]["hyperparams"]["bc_term"] == {"coef": 50, "loss": "mse"}
    header = (out / "progress.csv").read_text().splitlines()[0].split(",")
    assert "train/bc_weight" in header
    with pytest.raises(SystemExit, match="--set: .*no_such_argument"):
        main(["train", "--config", str(cfg), "--out", str(tmp_path / "bad"), "--set", "no_such_argument=1"])
    with pytest.raises(SystemExit, match="--set: expected key=value, got 'bc_term.coef'"):
        main(["train", "--config", str(cfg), "--out", str(tmp_path / "bad"), "--set", "bc_term.coef"])


def test_a_demo_file_with_a_bad_episode_is_refused_or_skipped_on_the_users_word(tmp_path, capsys):
    import h5py
    import numpy as np

    cfg = tmp_path / "tiny.yml"
    cfg.write_text(
        "GASIL-FastDrawer-v0:\n"
        "  env_kwargs: {obs_mode: state, n_train: 2, n_heldout: 1}\n"
        "  n_envs: 2\n  n_timesteps: 100\n  method: I\n  policy: MlpPolicy\n"
        "  hyperparams: {learning_starts: 50, batch_size: 16, disc_batch_size: 16, buffer_size: 1000}\n"
        "  eval: {episodes_per_instance: 1}\n"
    )
    demos = tmp_path / "demos.h5"
    assert main(["demos", "--env", "GASIL-FastDrawer-v0", "--episodes-per-instance", "2", "--out", str(demos),
                 "--env-kwargs", "obs_mode=state", "n_train=2", "n_heldout=1"]) == 0
    with h5py.File(demos, "r+") as f:  # episode 1: NaN in its actions
        actions = f["traj_1/actions"][()]
        actions[0, 0] = np.nan
        del f["traj_1/actions"]
        f["traj_1/actions"] = actions
    capsys.readouterr()
    assert main(["train", "--config", str(cfg), "--demos", str(demos), "--out", str(tmp_path / "no")]) == 2
    err = capsys.readouterr().err
    assert "expected finite values" in err and "episode 1" in err and "--on-bad-episode skip" in err, err
    assert not (tmp_path / "no" / "model.zip").exists()
    with pytest.warns(UserWarning, match=r"skipped 1 of 4 episodes .*episode 1 \(actions\)"):
        assert main(["train", "--config", str(cfg), "--demos", str(demos), "--on-bad-episode", "skip",
                     "--out", str(tmp_path / "yes")]) == 0
    assert (tmp_path / "yes" / "results.json").is_file()
    kept = yaml.safe_load((tmp_path / "yes" / "config.yml").read_text())
    assert kept["GASIL-FastDrawer-v0"]["demos"]["on_bad_episode"] == "skip"


def test_bad_config_is_refused_with_exit_status_2(tmp_path, capsys):
    cfg = tmp_path / "bad.yml"
    cfg.write_text("GASIL-FastDrawer-v0:\n  n_envz: 2\n")
    assert main(["train", "--config", str(cfg)]) == 2
    assert f"sb3-gasil train: {cfg}: unknown keys ['n_envz']" in capsys.readouterr().err


def test_console_script_help():
    exe = Path(sys.executable).parent / "sb3-gasil"
    res = subprocess.run([str(exe), "--help"], capture_output=True, text=True, check=True)
    assert "demos" in res.stdout and "train" in res.stdout


def _category_configs() -> list[Path]:
    """The shipped configs of the project's categories (their experts record the demos); the single-task
    pushcube.yml has none, and tests/test_maniskill_pushcube.py builds and trains it from ManiSkill's demos."""
    from sb3_gasil.envs.ids import FAST_DRAWER_ID, MANISKILL_TASK_IDS

    paths = SHIPPED_CONFIGS
    return [p for p in paths if next(iter(yaml.safe_load(p.read_text()))) in (FAST_DRAWER_ID, *MANISKILL_TASK_IDS)]


_SHIPPED_DEMOS: dict = {}  # config -> its two demos, recorded once for both methods (the method leaves the env as it is)


@pytest.mark.parametrize("method", ["I", "V"])
@pytest.mark.parametrize("config", _category_configs(), ids=lambda p: p.name)
def test_shipped_configs_build_every_method(config, method):
    from sb3_gasil.data.demos import record_expert_demos
    from sb3_gasil.experiments.zoo import ExperimentConfig

    shipped = ExperimentConfig.from_yaml(config)
    # Every setting as shipped, but two envs in this process (the paper profile asks for 8 in subprocesses).
    exp = shipped.with_method(method).replace(n_envs=min(2, shipped.n_envs), vec_env="dummy")
    assert exp.env_kwargs == shipped.env_kwargs
    if config not in _SHIPPED_DEMOS:
        _SHIPPED_DEMOS[config] = record_expert_demos(exp.make_env(), 1, instance_ids=[0, 1])
    demos = _SHIPPED_DEMOS[config]
    model = exp.build_model(0, demos, verbose=0)
    if exp.algo == "gailsac":
        assert model.progressive_discriminator == (method == "V")
    else:  # the baselines' configs: BC or SACfD whatever the method (the GAIL switches do not apply)
        assert type(model).__name__ == {"bc": "BC", "sacfd": "SACfD"}[exp.algo]


# the mobile robots' configs: an instance the expert solves with the CLI's first seeds, and the robot's action size
MOBILE_CONFIGS = {"opencabinetdrawer_mobile.yml": (3, 12), "pushchair_mobile.yml": (0, 11)}


@pytest.mark.slow
@pytest.mark.maniskill
@pytest.mark.parametrize("name", list(MOBILE_CONFIGS))
def test_mobile_configs_train_method_i_a_few_steps_through_the_cli(tmp_path, name):
    """The shipped config with its robot, observations, networks and cadence, at a test's size: one demo, 2 envs,
    200 env steps, and evaluation episodes cut at 2 steps. About 45 s each, most of it the final evaluation's
    scene rebuilds (every instance of both splits, twice: about 0.37 s a reset), hence slow; test_zoo runs the
    same configs' training in the default run."""
    env_id, settings = read_settings(config_path(name))
    assert settings["env_kwargs"]["robot"] == "mobile"
    iid, action_dim = MOBILE_CONFIGS[name]
    demos = tmp_path / "demos.h5"
    env_kwargs = [f"{k}={v}" for k, v in settings["env_kwargs"].items()]
    assert main(["demos", "--env", env_id, "--episodes-per-instance", "1", "--instances", str(iid), "--out", str(demos),
                 "--env-kwargs", *env_kwargs]) == 0
    settings.update(n_envs=2, eval_env_kwargs={"max_episode_steps": 2}, eval={"episodes_per_instance": 1})
    settings["hyperparams"].update(learning_starts=100, batch_size=32, disc_batch_size=32, buffer_size=2000,
                                   disc_train_freq=[1, "episode"])
    cfg = tmp_path / name
    cfg.write_text(yaml.safe_dump({env_id: settings}))
    run = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--method", "I", "--demos", str(demos), "--total-timesteps", "200",
                 "--eval-freq", "100000", "--out", str(run)]) == 0
    results = json.loads((run / "results.json").read_text())
    assert results["method"] == "I" and results["timesteps"] == 200 and results["gradient_updates"] > 0
    assert 0.0 <= results["success_heldout"] <= 1.0 and 0.0 <= results["success_train"] <= 1.0
    from sb3_gasil import GAILSAC

    model = GAILSAC.load(run / "model.zip", device="cpu")
    assert model.action_space.shape == (action_dim,)


@pytest.mark.parametrize("algo", ["bc", "sacfd"])
def test_baseline_configs_train_through_the_cli(tmp_path, algo):
    cfg = tmp_path / f"{algo}.yml"
    cfg.write_text(
        "GASIL-FastDrawer-v0:\n"
        f"  algo: {algo}\n"
        "  env_kwargs: {obs_mode: state, n_train: 3, n_heldout: 1}\n"
        "  n_envs: 2\n  n_timesteps: 120\n  policy: MlpPolicy\n"
        "  demos: {episodes_per_instance: 1}\n"
        "  hyperparams: {learning_starts: 60, batch_size: 16, disc_batch_size: 16, buffer_size: 1000,\n"
        "                disc_train_freq: [2, episode], slot_capacity: auto}\n"
        "  sacfd: {demo_ratio: 0.5}\n"
        "  bc: {n_updates: 50}\n"
        "  eval: {episodes_per_instance: 1}\n"
    )
    rc = main(["train", "--config", str(cfg), "--out", str(tmp_path / "run")])
    assert rc == 0
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert results["algo"] == algo and results["timesteps"] == (50 if algo == "bc" else 120)
    assert 0.0 <= results["success_heldout"] <= 1.0
    assert (tmp_path / "run" / "model.zip").is_file()


def test_unknown_algo_is_refused(tmp_path, capsys):
    cfg = tmp_path / "bad.yml"
    cfg.write_text("GASIL-FastDrawer-v0:\n  algo: ppo\n")
    assert main(["train", "--config", str(cfg)]) == 2
    assert "GASIL-FastDrawer-v0.algo: expected one of" in capsys.readouterr().err


TINY_LONG = (
    "GASIL-FastDrawer-v0:\n"
    "  env_kwargs: {obs_mode: state, n_train: 3, n_heldout: 1}\n"
    "  n_envs: 2\n  n_timesteps: 800\n  policy: MlpPolicy\n"
    "  demos: {episodes_per_instance: 1}\n"
    "  hyperparams: {learning_starts: 60, batch_size: 16, disc_batch_size: 16, buffer_size: 3000,\n"
    "                slot_capacity: 300, policy_kwargs: {net_arch: [32]},\n"
    "                disc_kwargs: {flat_tokens: 3, width: 16, flat_hidden: [16], mlp_hidden: [16]}}\n"
    "  eval: {episodes_per_instance: 1}\n"
)


def test_ctrl_c_writes_a_checkpoint_and_resume_finishes_the_run(tmp_path):
    import signal
    import time

    from sb3_gasil.experiments.checkpoints import latest_checkpoint, read_manifest

    cfg = tmp_path / "tiny.yml"
    cfg.write_text(TINY_LONG)
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "sb3_gasil.experiments.cli", "train", "--config", str(cfg), "--method", "V", "--out", str(run),
           "--checkpoint-freq", "200"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.time() + 240
    while latest_checkpoint(run / "checkpoints") is None and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before its first checkpoint"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted at" in err and "--resume" in err
    last = latest_checkpoint(run / "checkpoints")
    manifest = read_manifest(last)
    assert 200 <= manifest["num_timesteps"] < 800 and not manifest["envs_saved"]
    assert not (run / "results.json").exists()
    res = subprocess.run([sys.executable, "-m", "sb3_gasil.experiments.cli", "train", "--resume", str(run)], capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"resuming from {last} at {manifest['num_timesteps']} of 800 steps" in res.stdout
    results = json.loads((run / "results.json").read_text())
    assert results["method"] == "V" and results["timesteps"] == 800
    run_info = json.loads((run / "run.json").read_text())
    assert run_info["method"] == "V" and run_info["seed"] == 0


def test_resume_refuses_a_directory_that_is_not_a_run(tmp_path):
    with pytest.raises(SystemExit, match="no run.json"):
        main(["train", "--resume", str(tmp_path)])


def test_evaluate_reports_mean_and_std_over_models(tmp_path, capsys):
    from sb3_gasil.experiments.ablation import run_ablation

    from .test_ablation import TINY

    cfg = tmp_path / "tiny.yml"
    cfg.write_text(TINY)
    run_ablation([cfg], ["IV", "BC"], [0, 1], tmp_path / "abl")
    capsys.readouterr()
    runs = tmp_path / "abl" / "GASIL-FastDrawer-v0"
    models = [str(runs / f"IV_s{s}" / "model.zip") for s in (0, 1)] + [str(runs / "BC_s0" / "model.zip")]
    assert main(["evaluate", "--model", *models, "--env", "GASIL-FastDrawer-v0", "--episodes", "1",
                 "--env-kwargs", "obs_mode=state", "n_train=2", "n_heldout=1"]) == 0
    out = capsys.readouterr().out
    assert "| 3 | " in out
    report = json.loads(out[out.index("{"):])
    assert report["models"] == 3 and 0.0 <= report["det_mean"] <= 1.0 and set(report["per_model"]) == set(models)
    with pytest.raises(SystemExit, match="no such model file"):
        main(["evaluate", "--model", str(tmp_path / "nope.zip"), "--env", "GASIL-FastDrawer-v0"])
