"""Learning checks. The full ones are slow (make test-slow); a miniature runs by default."""

import numpy as np
import pytest

from benchmarks.learning import run, run_one


def test_learning_pipeline_in_miniature():
    out = run_one("I", seed=0, steps=600, profile="state", demos_per_instance=1, eval_episodes=1, n_envs=2,
                  extra=dict(learning_starts=300, batch_size=32, disc_batch_size=32))
    assert 0.0 <= out["success_heldout"] <= 1.0
    assert out["random_heldout"] <= 0.2
    assert out["expert_reward_curve"] or out["steps"] < 1000
    assert len(out["per_instance_heldout"]) == 10


@pytest.mark.parametrize("baseline", ["BC", "SACfD"])
def test_the_baselines_rows_in_miniature(baseline):
    out = run_one(baseline, seed=0, steps=600, profile="state", demos_per_instance=1, eval_episodes=1, n_envs=2,
                  extra=dict(learning_starts=300, batch_size=32), bc_updates=50, eval_freq=300)
    assert out["method"] == baseline and 0.0 <= out["success_heldout"] <= 1.0
    assert 0.0 <= out["success_heldout_stoch"] <= 1.0 and 0.0 <= out["success_train_stoch"] <= 1.0
    assert out["gradient_updates"] > 0 and len(out["per_instance_heldout"]) == 10
    assert out["steps"] == (0 if baseline == "BC" else 600)
    assert [s for s, _ in out["heldout_curve"]] == ([] if baseline == "BC" else [300, 600])


def test_the_learning_table_and_its_curves_in_miniature(tmp_path):
    summary = run(["BC", "SACfD"], [0], 400, "state", workers=1, out=tmp_path, name="mini", demos_per_instance=1,
                  eval_episodes=1, n_envs=2, extra=dict(learning_starts=200, batch_size=32), bc_updates=20,
                  eval_freq=200)
    assert set(summary["table"]) == {"BC", "SACfD"}
    assert summary["table"]["SACfD"]["gradient_updates"][0] > 0
    for suffix in (".json", "_heldout.png", "_heldout_curves.png"):
        assert (tmp_path / f"mini{suffix}").stat().st_size > 0


@pytest.mark.slow
def test_gailsac_beats_random_on_heldout_instances_over_three_seeds():
    results = [run_one("I", seed=s, steps=40_000, profile="state") for s in (0, 1, 2)]
    heldout = np.array([r["success_heldout"] for r in results])
    random = np.array([r["random_heldout"] for r in results])
    assert heldout.mean() >= random.mean() + 0.15, (heldout, random)
    assert np.all(heldout > random), (heldout, random)


@pytest.mark.slow
def test_sacfd_beats_random_on_heldout_instances():
    out = run_one("SACfD", seed=0, steps=40_000, profile="state")
    assert out["success_heldout"] >= out["random_heldout"] + 0.15, out
