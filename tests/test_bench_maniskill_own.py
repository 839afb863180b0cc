"""The ManiSkill-own-tasks benchmark end to end at a tiny size: ManiSkill's motion planner -> replay_trajectory ->
load -> train (BC, GAILSAC Method I, RLPD) -> evaluate -> report."""

import json

import pytest

from benchmarks.studies import maniskill_own

pytestmark = pytest.mark.maniskill

TINY = ("learning_starts=64", "batch_size=32", "disc_batch_size=32", "bc.n_updates=40", "eval.freq=150",
        "policy_kwargs.net_arch=[32]")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("maniskill_own")
    demos = maniskill_own.make_demos("PushCube-v1", 2, root / "demos")
    runs = {row: maniskill_own.run_one("PushCube-v1", row, 0, root / "out", demos, steps=300, extra=TINY, episodes=1,
                                       check_episodes=1, diagnostics=True)
            for row in ("BC", "I", "RLPD")}
    return root, demos, runs


def test_the_planner_and_the_replay_make_a_file_the_runs_read(study):
    root, demos, _ = study
    assert demos == maniskill_own.demo_path("PushCube-v1", root / "demos")
    log = json.loads(demos.with_suffix(".log.json").read_text())
    assert log["control_mode"] == "pd_ee_delta_pos" and "Replayed 2 episodes" in log["replay_tail"]
    again = maniskill_own.make_demos("PushCube-v1", 2, root / "demos")  # kept: no second planner run
    assert again == demos and json.loads(demos.with_suffix(".log.json").read_text()) == log


def test_each_row_trains_with_its_settings_and_is_evaluated(study):
    root, _, runs = study
    assert {row: s["algo"] for row, s in runs.items()} == {"BC": "bc", "I": "gailsac", "RLPD": "sacfd"}
    assert runs["BC"]["env_steps"] == 0 and runs["BC"]["updates"] == 40
    for row in ("I", "RLPD"):
        assert runs[row]["env_steps"] == 300 and runs[row]["updates"] > 0
        assert runs[row]["final_episodes"] == 1 and runs[row]["curve"] and "best_det" in runs[row]
        assert "ent_coef" in runs[row] and "critic_loss" in runs[row] and "rollout" in runs[row]
    assert runs["I"]["diagnostics"] and not runs["RLPD"]["diagnostics"]  # diag/* is GAILSAC's
    assert set(runs["I"]["entropy_squash"]) == {"0", "1", "2", "3"}
    for s in runs.values():
        assert 0.0 <= s["final_det"] <= 1.0 and 0.0 <= s["final_stoch"] <= 1.0
    from sb3_gasil.algorithms.sacfd import SACfD

    model = SACfD.load(maniskill_own.run_dir("PushCube-v1", "RLPD", 0, root / "out") / "model.zip", device="cpu")
    assert model.gamma == 0.9 and model.replay_buffer.demo_ratio == 0.5
    assert len(model.critic.q_networks) == 10 and model.policy.target_q_subset == 2
    assert model.gradient_steps == maniskill_own.RLPD_UTD


def test_a_finished_run_is_not_run_again_and_the_report_has_every_row(study):
    root, demos, runs = study
    again = maniskill_own.run_one("PushCube-v1", "I", 0, root / "out", demos, steps=300, extra=TINY, episodes=1)
    assert again == runs["I"]
    cells = maniskill_own.report(root / "out")
    assert set(cells["PushCube-v1"]) == {"BC", "I", "RLPD"}
    text = (root / "out" / "maniskill_own.md").read_text()
    assert all(f"| PushCube-v1 | {row} | [0] |" in text for row in ("BC", "I", "RLPD"))
    assert (root / "out" / "maniskill_own.png").is_file()
    learners = text.split("The learners, run by run:")[1]
    assert "| PushCube-v1 | I | 0 |" in learners and "| PushCube-v1 | RLPD | 0 |" in learners
    assert "| PushCube-v1 | BC |" not in learners  # no SAC learner to show


def test_fifths_are_the_means_of_each_fifth_of_the_logged_rows(tmp_path):
    csv = tmp_path / "progress.csv"
    csv.write_text("train/ent_coef,time/total_timesteps\n" + "".join(f"{v},{i}\n" for i, v in enumerate(range(10)))
                   + ",10\n")  # a row where it was not logged
    assert maniskill_own.fifths(csv, "train/ent_coef") == [0.5, 2.5, 4.5, 6.5, 8.5]
    assert maniskill_own.fifths(csv, "train/critic_loss") is None


def test_variants_are_reported_apart_from_the_rows_with_their_overrides(tmp_path):
    def study(task_dir, row, seed, variant, final):
        d = tmp_path / "runs" / task_dir / f"{row}_s{seed}"
        d.mkdir(parents=True)
        s = {"task": "PushCube-v1", "row": row, "seed": seed, "algo": "gailsac", "variant": variant,
             "overrides": ["disc_reward_scale=rms"] if variant else [], "final_det": final, "final_stoch": 0.1,
             "best_det": 0.9, "best_step": 20000, "env_steps": 50000, "updates": 100, "train_seconds": 5.0,
             "curve": [[5000, 0.5]], "curve_seconds": [1.0], "ent_coef": [1.0, 0.5], "critic_loss": [2.0, 1.0],
             "rollout": {"best_10k": 0.5, "last_20": 0.45, "holds": True}}
        (d / "study.json").write_text(json.dumps(s))

    study("maniskill_own_pushcube", "I", 0, "", 0.7)
    study("maniskill_own_pushcube_rms", "I", 0, "_rms", 0.4)
    assert [s["final_det"] for s in maniskill_own.finished(tmp_path)] == [0.7]
    assert [s["variant"] for s in maniskill_own.finished(tmp_path, variants=True)] == ["_rms"]
    cells = maniskill_own.report(tmp_path)
    assert cells["PushCube-v1"]["I"]["final_det"] == 0.7  # the variant is not averaged into the row
    text = (tmp_path / "maniskill_own.md").read_text().split("The variants")[1]
    assert "| PushCube-v1 | I | _rms | disc_reward_scale=rms | 0 | 0.40 / 0.10 | 0.90 (20000) | 1, 0.5 | 2, 1 " \
           "| 0.50 / 0.45 (yes) |" in text
