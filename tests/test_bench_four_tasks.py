"""benchmarks.studies.four_tasks: the runs it asks paper_regime for, and its Table III from finished runs."""

import json

import pytest

from benchmarks.studies import four_tasks, paper_regime


def test_run_asks_for_bc_without_the_term_and_the_gail_rows_with_it(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(paper_regime, "main", lambda argv: calls.append(list(argv)))
    four_tasks.run(["drawer", "chair"], ["BC", "I", "V"], [0, 1], 5000, 2, tmp_path, "cache")
    assert len(calls) == 4
    for argv, task in zip(calls, ["drawer", "drawer", "chair", "chair"]):
        assert argv[argv.index("--config") + 1] == four_tasks.TASKS[task]
        assert argv[argv.index("--tag") + 1] == f"four_tasks_{task}" and argv[argv.index("--demo-cache") + 1] == "cache"
        assert argv[argv.index("--seeds") + 1: argv.index("--seeds") + 3] == ["0", "1"]
    assert calls[0][calls[0].index("--methods") + 1:] == ["BC"] and "--set" not in calls[0]
    assert calls[1][calls[1].index("--methods") + 1: calls[1].index("--set")] == ["I", "V"]
    assert calls[1][calls[1].index("--set") + 1:] == list(four_tasks.TERM)


def _fake_run(out, task, method, seed, det, evaluated=None):
    d = four_tasks.runs_dir(task, out) / f"{method}_logit_s{seed}"
    d.mkdir(parents=True)
    result = {"method": method, "seed": seed, "train_det": det + 0.1, "train_stoch": det, "heldout_det": det,
              "heldout_stoch": det / 2, "env_steps": 0 if method == "BC" else 1000, "gradient_updates": 50,
              "train_seconds": 10.0, "heldout_det_curve": [[500, det / 2], [1000, det]],
              "heldout_det_per_instance": {str(i): det for i in range(10)}, "settings": {"eval": {"episodes_per_instance": 2}}}
    (d / "result.json").write_text(json.dumps(result))
    if evaluated is not None:
        (d / "evaluation_heldout_e10.json").write_text(json.dumps({"det": evaluated, "stoch": 0.1, "episodes": 100}))


def test_the_report_takes_the_larger_evaluation_and_means_only_over_all_four_tasks(tmp_path):
    for task in four_tasks.TASKS:
        _fake_run(tmp_path, task, "BC", 0, 0.4, evaluated=0.3)
        _fake_run(tmp_path, task, "BC", 1, 0.2, evaluated=0.5)
    _fake_run(tmp_path, "drawer", "I", 0, 0.6)  # no larger evaluation: its own 20 episodes
    summary = four_tasks.report(tmp_path)
    bc = summary["cells"]["BC"]["drawer"]
    assert bc["heldout_det"] == pytest.approx(0.4) and bc["train_det"] == pytest.approx(0.4) and bc["seeds"] == [0, 1]
    assert summary["mean"]["BC"]["heldout_det"] == pytest.approx(0.4) and "I" not in summary["mean"]
    i = summary["cells"]["I"]["drawer"]
    assert i["heldout_det"] == pytest.approx(0.6) and i["heldout_episodes"] == 20 and i["env_steps"] == 1000
    md = (tmp_path / "four_tasks.md").read_text()
    assert "| BC | 0.40 / 0.10, train 0.40; 2 seed(s) |" in md and "0.60 / 0.30 (20 ep.), train 0.70" in md
    assert "| I + BC term |" in md and "not every task" in md and "| paper's V (train / held-out) | 0.61 / 0.65 |" in md
    assert json.loads((tmp_path / "four_tasks.json").read_text())["mean"]["BC"]["heldout_stoch"] == pytest.approx(0.1)
    assert (tmp_path / "four_tasks.png").stat().st_size > 1000
