"""ManiSkill's own PushCube-v1 as a new user meets it (docs/maniskill_tasks.md): demos from ManiSkill's motion
planner, replayed by ManiSkill's replay_trajectory into state observations and the pd_ee_delta_pos control mode,
loaded, and zoo_configs/pushcube.yml trained on them through ``sb3-gasil train`` for a few hundred steps."""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from sb3_gasil.data.demos import load_demos
from sb3_gasil.experiments.cli import main

pytestmark = pytest.mark.maniskill

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "zoo_configs" / "pushcube.yml"


def _run(args, cwd):
    # `import sb3_gasil` has pointed VK_ICD_FILENAMES at the project's CPU driver; the tools inherit it
    res = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert res.returncode == 0, res.stderr[-3000:]
    return res.stdout


@pytest.fixture(scope="module")
def pushcube_files(tmp_path_factory):
    """The recipe's first two commands, at 2 episodes: the planner's file (env states, pd_joint_pos) and its replay."""
    out = tmp_path_factory.mktemp("pushcube")
    _run(["mani_skill.examples.motionplanning.panda.run", "-e", "PushCube-v1", "-n", "2", "--only-count-success",
          "--traj-name", "pushcube", "--record-dir", "demos"], out)
    planned = out / "demos" / "PushCube-v1" / "motionplanning" / "pushcube.h5"
    printed = _run(["mani_skill.trajectory.replay_trajectory", "--traj-path", str(planned), "-o", "state",
                    "-c", "pd_ee_delta_pos", "--save-traj", "-b", "physx_cpu"], out)
    assert "Replayed 2 episodes, 2/2" in printed
    replayed = planned.with_name("pushcube.state.pd_ee_delta_pos.physx_cpu.h5")
    assert replayed.is_file()
    return planned, replayed


def test_replayed_state_file_loads_as_instance_0_and_warns_about_the_time_limit(pushcube_files):
    _, replayed = pushcube_files
    meta = json.loads(replayed.with_suffix(".json").read_text())
    assert meta["env_info"]["max_episode_steps"] == 50
    assert not any("instance_id" in ep or (ep["reset_kwargs"].get("options") or {}).get("instance_id") is not None
                   for ep in meta["episodes"])
    with pytest.warns(UserWarning, match=r"longer than the env's time limit of 50 steps") as caught:
        demos = load_demos(replayed)  # no default_instance_id: PushCube-v1 has no category of instances
    assert demos.instance_ids == [0] and len(demos) == 2 and all(t.is_success for t in demos)
    lengths = [len(t) for t in demos]
    assert all(n > 50 for n in lengths), lengths  # the planner's episodes reach success after the task's limit
    (message,) = [str(w.message) for w in caught if "time limit" in str(w.message)]  # not a stray ResourceWarning
    for traj in demos:
        assert f"episode {traj.episode_id}: {len(traj)}" in message
    assert demos.action_dim == 4 and demos.trajectories[0].obs.shape[1:] == (35,)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*time limit", category=UserWarning)  # the config's 100 steps fit
        load_demos(replayed, max_episode_steps=100)


def test_convert_demos_replays_states_and_says_it_keeps_the_control_mode(pushcube_files, tmp_path, capsys):
    planned, _ = pushcube_files
    out = tmp_path / "converted.h5"
    assert main(["convert-demos", str(planned), "--out", str(out), "--env-kwargs", "obs_mode=state"]) == 0
    printed = capsys.readouterr().out
    assert "control mode 'pd_joint_pos'" in printed and "replay_trajectory" in printed and "-c <mode>" in printed
    with pytest.warns(UserWarning, match="time limit of 50"):
        converted = load_demos(out, max_episode_steps=50)
    assert converted.instance_ids == [0] and converted.action_dim == 8  # the planner's joint positions
    from sb3_gasil.data.maniskill import convert_demos

    with pytest.raises(ValueError, match=r"replay_trajectory --traj-path .* -c pd_ee_delta_pos"):
        convert_demos(planned, tmp_path / "other.h5", obs_mode="state", control_mode="pd_ee_delta_pos")


def test_pushcube_config_trains_a_few_hundred_steps_through_the_cli(pushcube_files, tmp_path):
    _, replayed = pushcube_files
    (env_id, settings), = yaml.safe_load(CONFIG.read_text()).items()
    assert env_id == "PushCube-v1" and settings["env_kwargs"]["max_episode_steps"] == 100
    # As shipped, but updates start within the few hundred steps, and one evaluation episode per split.
    settings["hyperparams"].update(learning_starts=100, batch_size=64, disc_batch_size=64)
    settings["eval"] = {"episodes_per_instance": 1, "min_episodes": 1}
    tiny = tmp_path / "pushcube.yml"
    tiny.write_text(yaml.safe_dump({env_id: settings}))
    run = tmp_path / "run"
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*time limit", category=UserWarning)  # 100 steps fit the demos
        assert main(["train", "--config", str(tiny), "--demos", str(replayed), "--total-timesteps", "300",
                     "--eval-freq", "300", "--out", str(run)]) == 0
    results = json.loads((run / "results.json").read_text())
    assert results["env_id"] == "PushCube-v1" and results["method"] == "I" and results["timesteps"] == 300
    assert results["gradient_updates"] > 0 and results["disc_updates"] > 0
    assert set(results["success_heldout_per_instance"]) == {"0"} and 0.0 <= results["success_heldout"] <= 1.0
    from sb3_gasil import GAILSAC

    model = GAILSAC.load(run / "model.zip", device="cpu")
    assert model.action_space.shape == (4,) and model.observation_space.shape == (35,)
    assert np.isfinite(model.actor.mu.weight.detach().numpy()).all()
